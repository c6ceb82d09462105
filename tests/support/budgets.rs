//! The target images' budgets: the recorded figures in `tests/budgets/target.toml` (flash and
//! static RAM of each image, the stack peak and the instructions per step of the paper's runs
//! under QEMU), their measurement, the check (instructions within +3 %, the rest within +5 %)
//! and the markdown table of docs/budgets.md generated from the file.
//!
//! The figures are deterministic: sizes come from the ELF files, instructions from QEMU's
//! `-icount` (1 instruction = 1 ns of virtual time), the stack from the painted stack, all on
//! the paper's 10 s lockstep runs (flexible plant, 10 degrees). `cargo run -p fip-tests --bin
//! budgets -- update --reason "..."` rewrites the file and the table from a fresh measurement and
//! prints the old and new figures.

use fip_host_sim::cli::common::{PlantArg, ScenarioArgs};
use fip_host_sim::firmware_image::{self, Sizes, STM32_BIN, STM32_PACKAGE, STM32_PIL_FEATURES};
use fip_host_sim::pil::qemu::Machine;
use fip_host_sim::pil::{settings_of, PilOptions, PilSession};
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_shared::ControllerMode;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Allowed growth of an instruction count over its budget (fraction).
pub const INSTRUCTIONS_MARGIN: f64 = 0.03;
/// Allowed growth of a flash, static RAM or stack figure over its budget (fraction).
pub const MEMORY_MARGIN: f64 = 0.05;
/// How far below its budget a figure may fall before the budget (and the table generated from
/// it) counts as stale: an improvement that large is recorded with `update` too (fraction).
pub const STALE_MARGIN: f64 = 0.10;

/// The budget file, below the workspace root.
pub const BUDGET_FILE: &str = "tests/budgets/target.toml";
/// The generated table, below the workspace root.
pub const DOCS_FILE: &str = "docs/budgets.md";

/// One figure: board, name (`flash_pil_bytes`, `instructions_coordinated_mean`, ...), value.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// `mps2-an386` or `stm32f405`.
    pub board: String,
    /// The figure's name; `instructions_*` get [`INSTRUCTIONS_MARGIN`], others [`MEMORY_MARGIN`].
    pub name: String,
    /// Bytes or instructions.
    pub value: f64,
}

impl Figure {
    fn new(board: &str, name: &str, value: f64) -> Self {
        Self {
            board: board.into(),
            name: name.into(),
            value,
        }
    }

    /// The allowed growth over the budget (fraction).
    pub fn margin(&self) -> f64 {
        if self.name.starts_with("instructions_") {
            INSTRUCTIONS_MARGIN
        } else {
            MEMORY_MARGIN
        }
    }
}

/// The recorded budgets: the figures, when and on what they were measured, and why they changed.
#[derive(Clone, Debug, PartialEq)]
pub struct Budgets {
    /// When, at which commit, with which toolchain.
    pub measured: String,
    /// Why the figures are what they are (the reason of the last deliberate change).
    pub reason: String,
    /// The figures, in the file's order.
    pub figures: Vec<Figure>,
}

/// The workspace root.
pub fn root() -> PathBuf {
    firmware_image::workspace_root()
}

impl Budgets {
    /// Reads [`BUDGET_FILE`].
    pub fn load() -> Self {
        let path = root().join(BUDGET_FILE);
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
        Self::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// Parses the file's text.
    pub fn parse(text: &str) -> Result<Self, String> {
        let t: toml::Table = text.parse().map_err(|e| format!("{e}"))?;
        let string = |k: &str| {
            t.get(k)
                .and_then(|v| v.as_str())
                .map(String::from)
                .ok_or(format!("no {k}"))
        };
        let mut figures = Vec::new();
        for board in ["mps2-an386", "stm32f405"] {
            let table = t
                .get(board)
                .and_then(|v| v.as_table())
                .ok_or(format!("no [{board}]"))?;
            for (name, v) in table {
                let value = v
                    .as_float()
                    .or_else(|| v.as_integer().map(|i| i as f64))
                    .ok_or(format!("{board}.{name} is not a number"))?;
                figures.push(Figure::new(board, name, value));
            }
        }
        Ok(Self {
            measured: string("measured")?,
            reason: string("reason")?,
            figures,
        })
    }

    /// The file's text.
    pub fn to_toml(&self) -> String {
        let mut s = String::from(
            "# Budgets of the target images (docs/testing.md, \"Budgets\"). tests/target_budgets.rs\n\
             # measures the figures again and fails when an instruction count is more than 3 %, or a\n\
             # flash, static RAM or stack figure more than 5 %, above its budget here, or any figure\n\
             # more than 10 % below it. A deliberate change rewrites this file (and docs/budgets.md)\n\
             # in the same commit, with the reason:\n\
             #   cargo run -p fip-tests --bin budgets -- update --reason \"...\"\n\
             # Paper runs: flexible plant, 10 degrees, 10 s, lockstep under QEMU -icount (mean and max\n\
             # over its steps: 5,001, or up to the divergence of the LQG alone); stack peak: the\n\
             # deepest of the mps2-an386 runs (the STM32F405's depends on when the receive interrupt\n\
             # nests, not budgeted: docs/firmware.md, \"Stack\"); sizes: arm-none-eabi-size's\n\
             # text + data (flash) and data + bss (static RAM).\n",
        );
        let q = |v: &str| toml::Value::String(v.into()).to_string();
        let _ = writeln!(s, "measured = {}", q(&self.measured));
        let _ = writeln!(s, "reason = {}", q(&self.reason));
        for board in ["mps2-an386", "stm32f405"] {
            let _ = writeln!(s, "\n[{board}]");
            // By name, as the parsed file holds them.
            let mut figures: Vec<_> = self.figures.iter().filter(|f| f.board == board).collect();
            figures.sort_by(|a, b| a.name.cmp(&b.name));
            for f in figures {
                let _ = writeln!(s, "{} = {}", f.name, number(f.value));
            }
        }
        s
    }

    /// The figure `board.name`.
    pub fn get(&self, board: &str, name: &str) -> Option<f64> {
        self.figures
            .iter()
            .find(|f| f.board == board && f.name == name)
            .map(|f| f.value)
    }

    /// The most `board.name` may reach: its budget plus the margin (panics naming the figure
    /// when the file has none).
    pub fn limit(&self, board: &str, name: &str) -> f64 {
        let f = self
            .figures
            .iter()
            .find(|f| f.board == board && f.name == name)
            .unwrap_or_else(|| panic!("{BUDGET_FILE} has no {board}.{name}"));
        f.value * (1.0 + f.margin())
    }

    /// Each measured figure against its budget: (figure, budget, within the margin above and
    /// [`STALE_MARGIN`] below); a figure the file lacks, or one it has that was not measured,
    /// fails.
    pub fn check(&self, measured: &[Figure]) -> Vec<(Figure, Option<f64>, bool)> {
        let mut out: Vec<_> = measured
            .iter()
            .map(|m| {
                let budget = self.get(&m.board, &m.name);
                let ok = budget.is_some_and(|b| {
                    m.value <= b * (1.0 + m.margin()) && m.value >= b * (1.0 - STALE_MARGIN)
                });
                (m.clone(), budget, ok)
            })
            .collect();
        for f in &self.figures {
            if !measured
                .iter()
                .any(|m| m.board == f.board && m.name == f.name)
            {
                out.push((
                    Figure::new(&f.board, &format!("{} (not measured)", f.name), f64::NAN),
                    Some(f.value),
                    false,
                ));
            }
        }
        out
    }

    /// docs/budgets.md: the table the README's target table is taken from.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from(
            "# Budgets of the target images\n\n\
             Generated from `tests/budgets/target.toml` by `cargo run -p fip-tests --bin budgets -- \
             update` (do not edit by hand: `tests/target_budgets.rs` fails when this page differs \
             from the file). The gate (`cargo test -p fip-tests --test target_budgets`) measures \
             every figure again and fails when an instruction count is more than 3 %, or a flash, \
             static RAM or stack figure more than 5 %, above its budget, or any figure more than \
             10 % below it (the table would be stale). See docs/testing.md, \"Budgets\".\n\n",
        );
        let _ = writeln!(s, "Measured {}.\n", self.measured);
        let _ = writeln!(s, "Reason of the last change: {}\n", self.reason);
        let get = |b: &str, n: &str| self.get(b, n).map_or("-".to_string(), group);
        let row = |s: &mut String, what: &str, a: String, b: String| {
            let _ = writeln!(s, "| {what} | {a} | {b} |");
        };
        s.push_str("| figure | mps2-an386 (metering) | stm32f405 (the board) |\n|---|---|---|\n");
        let (m, st) = ("mps2-an386", "stm32f405");
        row(
            &mut s,
            "flash (text + data)",
            format!(
                "{} B plain / {} B PIL image with defmt",
                get(m, "flash_plain_bytes"),
                get(m, "flash_pil_bytes")
            ),
            format!(
                "{} B silicon / {} B QEMU / {} B QEMU + semihosting (PIL) / {} B rig (silicon)",
                get(st, "flash_silicon_bytes"),
                get(st, "flash_qemu_bytes"),
                get(st, "flash_pil_bytes"),
                get(st, "flash_rig_bytes")
            ),
        );
        row(
            &mut s,
            "static RAM (data + bss)",
            format!(
                "{} B plain / {} B PIL",
                get(m, "static_ram_plain_bytes"),
                get(m, "static_ram_pil_bytes")
            ),
            format!(
                "{} B silicon / {} B QEMU / {} B PIL / {} B rig",
                get(st, "static_ram_silicon_bytes"),
                get(st, "static_ram_qemu_bytes"),
                get(st, "static_ram_pil_bytes"),
                get(st, "static_ram_rig_bytes")
            ),
        );
        row(
            &mut s,
            "stack peak (paper runs)",
            format!("{} B", get(m, "stack_peak_bytes")),
            "not budgeted ([firmware.md](firmware.md#stack))".into(),
        );
        row(
            &mut s,
            "instructions per step, coordinated (mean / max)",
            format!(
                "{} / {}",
                get(m, "instructions_coordinated_mean"),
                get(m, "instructions_coordinated_max")
            ),
            format!(
                "{} / {}",
                get(st, "instructions_coordinated_mean"),
                get(st, "instructions_coordinated_max")
            ),
        );
        for mode in ["lqg", "decentralized", "integral"] {
            row(
                &mut s,
                &format!("instructions per step, {mode} (mean / max)"),
                format!(
                    "{} / {}",
                    get(m, &format!("instructions_{mode}_mean")),
                    get(m, &format!("instructions_{mode}_max"))
                ),
                "-".into(),
            );
        }
        s
    }
}

/// A figure as the file writes it: integers without a fraction, means to 0.1.
fn number(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

/// A figure with thousands separators (2,977.4).
fn group(v: f64) -> String {
    let text = number(v);
    let (int, frac) = text.split_once('.').map_or((text.as_str(), ""), |p| p);
    let mut out = String::new();
    for (i, c) in int.chars().enumerate() {
        if i > 0 && (int.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    if !frac.is_empty() {
        out.push('.');
        out.push_str(frac);
    }
    out
}

/// `package`'s `bin` built with `features`, copied aside as `target-thumb/budget-NAME.elf`
/// ([`firmware_image::build_copy`]: the builds of one board share an output path).
pub fn image(package: &str, bin: &str, features: &str, name: &str) -> PathBuf {
    firmware_image::build_copy(package, bin, features, &format!("budget-{name}"))
        .unwrap_or_else(|e| panic!("building {name}: {e:#}"))
}

/// Flash and static RAM of each image; the builds end with the PIL images (the ones the other
/// tests run), so the shared output paths are left as they found them.
pub fn measure_sizes() -> Vec<Figure> {
    let mut out = Vec::new();
    let mut sizes = |board: &str, what: &str, elf: &PathBuf| {
        let s = Sizes::of(elf).unwrap_or_else(|e| panic!("{}: {e:#}", elf.display()));
        out.push(Figure::new(
            board,
            &format!("flash_{what}_bytes"),
            s.flash_bytes() as f64,
        ));
        out.push(Figure::new(
            board,
            &format!("static_ram_{what}_bytes"),
            s.static_ram_bytes() as f64,
        ));
    };
    let m = "mps2-an386";
    let plain = image("fip-firmware", "fip-firmware", "", "mps2-plain");
    let pil = image(
        "fip-firmware",
        "fip-firmware",
        firmware_image::FEATURES,
        "mps2-pil",
    );
    sizes(m, "plain", &plain);
    sizes(m, "pil", &pil);
    let st = "stm32f405";
    let silicon = image(STM32_PACKAGE, STM32_BIN, "", "stm32-silicon");
    let qemu = image(STM32_PACKAGE, STM32_BIN, "qemu", "stm32-qemu");
    let rig = image(STM32_PACKAGE, STM32_BIN, "rig", "stm32-rig");
    let pil = image(STM32_PACKAGE, STM32_BIN, STM32_PIL_FEATURES, "stm32-pil");
    sizes(st, "silicon", &silicon);
    sizes(st, "qemu", &qemu);
    sizes(st, "rig", &rig);
    sizes(st, "pil", &pil);
    out
}

/// The paper's run (flexible plant, 10 degrees, 10 s) of `mode` on `machine`'s PIL image, in
/// lockstep: (mean, max) instructions per step and the stack peak (bytes).
pub fn paper_run(machine: Machine, mode: ControllerMode) -> (f64, u32, u32) {
    let dir =
        root()
            .join("target")
            .join("budgets")
            .join(format!("{}-{}", machine.name(), mode.name()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let args = ScenarioArgs {
        plant: PlantArg::Flexible,
        // The STM32F405 refuses limits above its output's full scale: its rig's file (10 V, 1 N).
        params: (machine == Machine::Stm32f405)
            .then(|| root().join("host-sim/params/stm32f405.toml")),
        theta0_deg: 10.0,
        duration: 10.0,
        seed: None,
        out: dir.join("unused"),
        ..Default::default()
    };
    let scn = Scenario::from_args(mode, &args).unwrap();
    let elf = firmware_image::locate_for(machine, None)
        .unwrap_or_else(|e| panic!("the {} PIL image: {e:#}", machine.name()));
    let mut pil = PilSession::start_with(
        &PilOptions::lockstep(machine),
        &elf,
        &dir,
        mode,
        settings_of(&scn.controller_config()),
        scn.periods() as usize + 1,
    )
    .unwrap();
    let run = closed_loop::run(&scn, &mut pil.link).unwrap();
    assert!(run.link_error.is_none(), "{:?}", run.link_error);
    let report = pil.finish().unwrap();
    let (mean, max) = report.instructions_mean_max();
    // The LQG alone diverges on the flexible plant (Fig. 3) and its run stops there.
    assert!(
        report.instructions.len() > 500,
        "{} steps",
        report.instructions.len()
    );
    (mean, max, report.firmware.stack_peak_bytes)
}

/// Instructions per step of the paper's runs, every mode on mps2-an386 and the coordinated one
/// on the STM32F405, and the stack peak of the mps2-an386 runs (a polled image without
/// interrupts: its peak is the same on every host).
pub fn measure_runs() -> Vec<Figure> {
    let mut out = Vec::new();
    let m = "mps2-an386";
    let mut stack = 0;
    for mode in [
        ControllerMode::Coordinated,
        ControllerMode::Lqg,
        ControllerMode::Decentralized,
        ControllerMode::Integral,
    ] {
        let (mean, max, peak) = paper_run(Machine::Mps2An386, mode);
        let name = mode.name();
        out.push(Figure::new(
            m,
            &format!("instructions_{name}_mean"),
            round1(mean),
        ));
        out.push(Figure::new(
            m,
            &format!("instructions_{name}_max"),
            f64::from(max),
        ));
        stack = stack.max(peak);
    }
    out.push(Figure::new(m, "stack_peak_bytes", f64::from(stack)));
    let st = "stm32f405";
    // Its stack peak is not a budget: the receive interrupt nests over the control task at a
    // host-timed instant, so the painted peak of one run depends on the host (docs/firmware.md,
    // "Stack").
    let (mean, max, _) = paper_run(Machine::Stm32f405, ControllerMode::Coordinated);
    out.push(Figure::new(
        st,
        "instructions_coordinated_mean",
        round1(mean),
    ));
    out.push(Figure::new(
        st,
        "instructions_coordinated_max",
        f64::from(max),
    ));
    out
}

fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

/// Every figure, in the file's order (sizes first, then the runs, board by board).
pub fn measure() -> Vec<Figure> {
    let mut all = measure_sizes();
    all.extend(measure_runs());
    let order = |f: &Figure| usize::from(f.board != "mps2-an386");
    all.sort_by_key(order);
    all
}

/// The comparison as a table for the test's output and the update command.
pub fn report(rows: &[(Figure, Option<f64>, bool)]) -> String {
    let mut s = String::new();
    for (m, budget, ok) in rows {
        let (b, change) = match budget {
            Some(b) => (number(*b), format!("{:+.2} %", (m.value / b - 1.0) * 100.0)),
            None => ("(none)".into(), String::new()),
        };
        let _ = writeln!(
            s,
            "{} {:<10} {:<34} budget {:>9}  measured {:>9}  {:>9}  (limit +{:.0} %, -{:.0} %)",
            match (ok, budget) {
                (true, _) => "ok   ",
                (false, Some(b)) if m.value < *b => "STALE",
                _ => "FAIL ",
            },
            m.board,
            m.name,
            b,
            number(m.value),
            change,
            m.margin() * 100.0,
            STALE_MARGIN * 100.0
        );
    }
    s
}
