//! The Cortex-M4F image: finding a cross toolchain, building (or reusing) the image, its sizes.
//!
//! Two toolchains work: rustup with the `thumbv7em-none-eabihf` target installed, or Debian's
//! `rustc-web`/`cargo-web`/`rust-web-src` (`RUSTC_BOOTSTRAP=1`, `-Zbuild-std=core`). Either links
//! with flip-link over lld (set in `.cargo/config.toml`) into its own target directory `target-thumb`,
//! and builds `fip-firmware` alone (`-p`) so that no host feature of a shared dependency leaks in.

use anyhow::{bail, Context};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The target triple of the image.
pub const TARGET: &str = "thumbv7em-none-eabihf";
/// The Cargo profile of the image (root Cargo.toml).
pub const PROFILE: &str = "firmware";
/// The target directory of the cross build, below the workspace root.
pub const TARGET_DIR: &str = "target-thumb";
/// Features the PIL image is built with.
pub const FEATURES: &str = "defmt";
/// Environment variable naming a prebuilt image to use instead of building one.
pub const ELF_ENV: &str = "FIP_FIRMWARE_ELF";

const DEBIAN_RUSTC: &str = "/usr/bin/rustc";
const DEBIAN_CARGO: &str = "/usr/bin/cargo";
const DEBIAN_CORE_SRC: &str = "/usr/lib/rustlib/src/rust/library/core";

/// How to run the cross build.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Toolchain {
    /// rustup's `cargo` with the target's prebuilt `core`.
    Rustup,
    /// Debian's rustc-web: `core` built from source with `RUSTC_BOOTSTRAP=1`.
    Debian,
}

/// The workspace root (this crate's parent directory).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("host-sim lives inside the workspace")
        .to_path_buf()
}

fn rustup_has_target() -> bool {
    Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map(|o| {
            o.status.success()
                && String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .any(|l| l == TARGET)
        })
        .unwrap_or(false)
}

fn on_path(program: &str) -> bool {
    Command::new(program).arg("--version").output().is_ok()
}

impl Toolchain {
    /// The toolchain to use here, or what is missing.
    pub fn detect() -> anyhow::Result<Self> {
        let tc = if rustup_has_target() {
            Toolchain::Rustup
        } else if Path::new(DEBIAN_RUSTC).exists() && Path::new(DEBIAN_CORE_SRC).exists() {
            Toolchain::Debian
        } else {
            bail!(
                "no cross toolchain for {TARGET}: install rustup's target (`rustup target add \
                 {TARGET}`) or Debian's packages rustc-web cargo-web rust-web-src"
            );
        };
        for (tool, how) in [
            ("flip-link", "`cargo install flip-link` (as .ci/run does)"),
            (
                "rust-lld",
                "flip-link calls lld by this name: link it to lld-16 (`ln -s /usr/bin/lld-16 \
                 /usr/local/bin/rust-lld`, as .ci/run does; Debian package lld-16)",
            ),
        ] {
            if !on_path(tool) {
                bail!("the target linker {tool} is missing: {how}");
            }
        }
        Ok(tc)
    }

    /// A `cargo` command for the target, with everything an outer cargo (a test run, clippy)
    /// may have set removed from its environment.
    pub fn cargo(&self, subcommand: &str) -> Command {
        let mut cmd = match self {
            Toolchain::Rustup => Command::new("cargo"),
            Toolchain::Debian => {
                let mut c = Command::new(DEBIAN_CARGO);
                c.env("RUSTC", DEBIAN_RUSTC).env("RUSTC_BOOTSTRAP", "1");
                c
            }
        };
        for var in [
            "RUSTC_WRAPPER",
            "RUSTC_WORKSPACE_WRAPPER",
            "RUSTFLAGS",
            "CARGO_ENCODED_RUSTFLAGS",
            "CARGO_TARGET_DIR",
            "CARGO_BUILD_TARGET",
            "CARGO_MAKEFLAGS",
        ] {
            cmd.env_remove(var);
        }
        if *self == Toolchain::Rustup {
            cmd.env_remove("RUSTC");
        }
        cmd.current_dir(workspace_root()).arg(subcommand);
        if *self == Toolchain::Debian {
            cmd.arg("-Zbuild-std=core");
        }
        cmd.args([
            "--target",
            TARGET,
            "--profile",
            PROFILE,
            "--target-dir",
            TARGET_DIR,
        ]);
        cmd
    }
}

/// Path of a binary of the cross build.
pub fn elf_path(bin: &str) -> PathBuf {
    workspace_root()
        .join(TARGET_DIR)
        .join(TARGET)
        .join(PROFILE)
        .join(bin)
}

/// Builds the mps2-an386 firmware's binaries (up to date: about a second) and returns the path
/// of `bin`.
pub fn build(bin: &str) -> anyhow::Result<PathBuf> {
    build_package("fip-firmware", bin, FEATURES)
}

/// Builds `bin` of `package` alone (`-p`, `--bin`) with `features` and returns its path. Each
/// image of the STM32 board is its own feature set, so each build names one binary: their
/// outputs share a file name only within one feature set.
pub fn build_package(package: &str, bin: &str, features: &str) -> anyhow::Result<PathBuf> {
    let tc = Toolchain::detect()?;
    let mut cmd = tc.cargo("build");
    cmd.args(["-p", package]);
    if package == "fip-firmware" {
        cmd.arg("--bins");
    } else {
        cmd.args(["--bin", bin]);
    }
    if !features.is_empty() {
        cmd.args(["--features", features]);
    }
    let out = cmd.output().context("running cargo for the cross build")?;
    if !out.status.success() {
        bail!(
            "cross build of {package} ({tc:?} toolchain) failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let elf = elf_path(bin);
    if !elf.exists() {
        bail!("the cross build did not produce {}", elf.display());
    }
    Ok(elf)
}

/// The STM32F405 board package (firmware/boards/stm32f405).
pub const STM32_PACKAGE: &str = "fip-board-stm32f405";
/// The STM32F405 application binary.
pub const STM32_BIN: &str = "fip-stm32f405";
/// Features of the STM32 PIL image: QEMU's clocks (no RCC set-up, 1 GHz timer clock, TIM5 as
/// the instruction meter) and semihosting for the end of the run (a test feature).
pub const STM32_PIL_FEATURES: &str = "qemu,semihosting";
/// Environment variable naming a prebuilt STM32 PIL image.
pub const STM32_ELF_ENV: &str = "FIP_STM32_ELF";
/// Features of the STM32 rig image under QEMU: the PIL image's, and the board's own sensors.
pub const STM32_RIG_FEATURES: &str = "qemu,semihosting,rig";

/// `package`'s `bin` built with `features`, then copied aside as `target-thumb/NAME.elf`: the
/// builds of one package share an output path, so an image used beside another build is a copy.
pub fn build_copy(package: &str, bin: &str, features: &str, name: &str) -> anyhow::Result<PathBuf> {
    let built = build_package(package, bin, features)?;
    let copy = workspace_root()
        .join(TARGET_DIR)
        .join(format!("{name}.elf"));
    std::fs::copy(&built, &copy).with_context(|| format!("copying {}", built.display()))?;
    Ok(copy)
}

/// The STM32 rig image under QEMU: `explicit` if given, else freshly built and copied aside
/// (`target-thumb/fip-stm32f405-rig.elf`, [`build_copy`]).
pub fn locate_rig(explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(p) = explicit {
        if !p.is_file() {
            bail!("firmware image {} does not exist", p.display());
        }
        return Ok(p.to_path_buf());
    }
    build_copy(
        STM32_PACKAGE,
        STM32_BIN,
        STM32_RIG_FEATURES,
        &format!("{STM32_BIN}-rig"),
    )
}

/// The PIL image: `explicit` if given, else `$FIP_FIRMWARE_ELF`, else freshly built.
pub fn locate(explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    locate_for(crate::pil::qemu::Machine::Mps2An386, explicit)
}

/// The PIL image of `machine`: `explicit` if given, else the board's environment variable
/// (`$FIP_FIRMWARE_ELF`, `$FIP_STM32_ELF`), else freshly built.
pub fn locate_for(
    machine: crate::pil::qemu::Machine,
    explicit: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    use crate::pil::qemu::Machine;
    let env = match machine {
        Machine::Mps2An386 => ELF_ENV,
        Machine::Stm32f405 => STM32_ELF_ENV,
    };
    let given = explicit
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os(env).map(PathBuf::from));
    match given {
        Some(p) if p.is_file() => Ok(p),
        Some(p) => bail!("firmware image {} does not exist", p.display()),
        None => match machine {
            Machine::Mps2An386 => build("fip-firmware"),
            Machine::Stm32f405 => build_package(STM32_PACKAGE, STM32_BIN, STM32_PIL_FEATURES),
        },
    }
}

/// Section sizes of an image, as `size` (Berkeley format) reports them (bytes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sizes {
    /// Code and read-only data (flash).
    pub text: u64,
    /// Initialised data (flash for the initial values, and RAM).
    pub data: u64,
    /// Zeroed data (RAM).
    pub bss: u64,
}

impl Sizes {
    /// Flash used: text + data.
    pub fn flash_bytes(&self) -> u64 {
        self.text + self.data
    }

    /// Static RAM used: data + bss (the stack comes on top).
    pub fn static_ram_bytes(&self) -> u64 {
        self.data + self.bss
    }

    /// Reads the allocated sections of an ELF file.
    pub fn of(elf: &Path) -> anyhow::Result<Self> {
        use object::{Object, ObjectSection, SectionFlags, SectionKind};
        let bytes = std::fs::read(elf).with_context(|| format!("reading {}", elf.display()))?;
        let file = object::File::parse(&*bytes)
            .with_context(|| format!("parsing {} as ELF", elf.display()))?;
        let mut s = Sizes::default();
        for sec in file.sections() {
            let SectionFlags::Elf { sh_flags } = sec.flags() else {
                continue;
            };
            const SHF_WRITE: u64 = 0x1;
            const SHF_ALLOC: u64 = 0x2;
            if sh_flags & SHF_ALLOC == 0 {
                continue;
            }
            match sec.kind() {
                SectionKind::UninitializedData | SectionKind::UninitializedTls => {
                    s.bss += sec.size()
                }
                _ if sh_flags & SHF_WRITE != 0 => s.data += sec.size(),
                _ => s.text += sec.size(),
            }
        }
        Ok(s)
    }
}

impl std::fmt::Display for Sizes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "text {} B, data {} B, bss {} B (flash {} B, static RAM {} B)",
            self.text,
            self.data,
            self.bss,
            self.flash_bytes(),
            self.static_ram_bytes()
        )
    }
}
