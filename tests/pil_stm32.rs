//! The STM32F405 image (QEMU netduinoplus2, RTIC, TIM2 at 500 Hz): the paper's coordinated
//! run's run.csv byte-identical to in-process in lockstep (at the board's 10 V / 1 N full
//! scale); the timer task 500 times per virtual second against TIM5; instructions per step
//! identical run to run; a panic or a HardFault leaves both outputs at zero, and so does a host
//! that stops sending (read through the QEMU monitor, not from the firmware); limits above the
//! board's full scale are refused, on the host before the run and on the board over the link.

use fip_host_sim::cli::common::{PlantArg, ScenarioArgs};
use fip_host_sim::firmware_image::{self, STM32_PACKAGE, STM32_PIL_FEATURES};
use fip_host_sim::pil::qemu::{Machine, Qemu};
use fip_host_sim::pil::{default_settings, settings_of, LimitPolicy, PilOptions, PilSession};
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_host_sim::sim::link::{ControllerLink, InProcess};
use fip_shared::frame::{ControllerSettings, LinkMode};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use fip_tests::pil::{bits, samples, scratch, Recording};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The PIL image and the one with defmt over RTT (copied aside), built once, the defmt one
/// first: the two builds share one output path, and the PIL image must be the one left there.
fn images() -> &'static (PathBuf, PathBuf) {
    static ELFS: OnceLock<Result<(PathBuf, PathBuf), String>> = OnceLock::new();
    ELFS.get_or_init(|| {
        let err = |e: anyhow::Error| format!("{e:#}");
        let defmt = firmware_image::build_copy(
            STM32_PACKAGE,
            firmware_image::STM32_BIN,
            "qemu,semihosting,defmt",
            "fip-stm32f405-defmt",
        )
        .map_err(err)?;
        let pil = firmware_image::locate_for(Machine::Stm32f405, None).map_err(err)?;
        Ok((pil, defmt))
    })
    .as_ref()
    .unwrap_or_else(|e| panic!("building the STM32 images: {e}"))
}

fn stm32_elf() -> PathBuf {
    images().0.clone()
}

/// The board's output full scale (its Hello says so; checked in `hello_names_the_full_scale`).
const U1_FULL_SCALE_V: f32 = 10.0;
const U2_FULL_SCALE_N: f32 = 1.0;

/// The params file of the rig the board drives (limits at the board's full scale).
fn board_params() -> PathBuf {
    fip_host_sim::firmware_image::workspace_root().join("host-sim/params/stm32f405.toml")
}

/// The controller's defaults at the board's full scale.
fn board_config() -> fip_firmware::Config {
    fip_firmware::Config {
        u1_max_v: U1_FULL_SCALE_V,
        u2_max_n: U2_FULL_SCALE_N,
        ..Default::default()
    }
}

fn on_target(
    name: &str,
    mode: ControllerMode,
    samples: &[SensorSample],
) -> (Vec<ActuatorCommand>, fip_host_sim::pil::PilReport) {
    let mut pil = PilSession::start_with(
        &PilOptions::lockstep(Machine::Stm32f405),
        &stm32_elf(),
        &scratch(name),
        mode,
        settings_of(&board_config()),
        samples.len(),
    )
    .unwrap();
    let commands = samples
        .iter()
        .map(|s| pil.link.exchange(s).unwrap())
        .collect();
    (commands, pil.finish().unwrap())
}

#[test]
fn the_coordinated_4s_run_on_the_stm32_matches_in_process_byte_for_byte() {
    let args = ScenarioArgs {
        plant: PlantArg::Flexible,
        params: Some(board_params()),
        theta0_deg: 10.0,
        duration: 4.0,
        seed: None,
        out: scratch("stm32-unused"),
        ..Default::default()
    };
    let scn = Scenario::from_args(ControllerMode::Coordinated, &args).unwrap();
    let mut host_link = scn.in_process_link();
    let mut host = Recording {
        inner: &mut host_link,
        commands: Vec::new(),
    };
    let host_run = closed_loop::run(&scn, &mut host).unwrap();
    let mut pil = PilSession::start_with(
        &PilOptions::lockstep(Machine::Stm32f405),
        &stm32_elf(),
        &scratch("stm32-paper"),
        scn.mode,
        settings_of(&scn.controller_config()),
        scn.periods() as usize + 1,
    )
    .unwrap();
    let mut target = Recording {
        inner: &mut pil.link,
        commands: Vec::new(),
    };
    let target_run = closed_loop::run(&scn, &mut target).unwrap();
    let target_commands = target.commands;
    let report = pil.finish().unwrap();
    assert!(host_run.link_error.is_none() && target_run.link_error.is_none());
    assert_eq!(host.commands.len(), 2001);
    assert_eq!(host.commands.len(), target_commands.len());
    for (h, t) in host.commands.iter().zip(&target_commands) {
        assert_eq!(bits(h), bits(t), "seq {}", h.seq);
    }
    let extra = serde_json::Map::new();
    let (a, b) = (scratch("stm32-paper-A"), scratch("stm32-paper-B"));
    target_run.write(&a, &scn, &extra).unwrap();
    host_run.write(&b, &scn, &extra).unwrap();
    assert!(
        std::fs::read(a.join("run.csv")).unwrap() == std::fs::read(b.join("run.csv")).unwrap(),
        "run.csv differs"
    );
    let (mean, max) = report.instructions_mean_max();
    let (bytes_mean, bytes_max) = report.period_bytes_mean_max();
    println!(
        "stm32 coordinated 4 s: {mean:.1} mean / {max} max instructions, stack {} B, \
         {bytes_mean:.1} mean / {bytes_max} max B per period at {} baud",
        report.firmware.stack_peak_bytes, report.uart_baud
    );
    assert_eq!(report.firmware.steps, 2001);
    assert_eq!(report.firmware.overruns, 0);
    // The stack: measured (the painted window not reached), and with the static RAM below the
    // 16 KiB target whether or not the receive interrupt nested over the control task.
    let stack = report.firmware.stack_peak_bytes;
    assert!(
        stack > 0 && stack < report.firmware.stack_painted_bytes,
        "{stack} B"
    );
    let static_ram = fip_host_sim::firmware_image::Sizes::of(&stm32_elf())
        .unwrap()
        .static_ram_bytes();
    assert!(
        static_ram + u64::from(stack) < 16 * 1024,
        "{static_ram} + {stack} B"
    );
    // A real line: the worst period's bytes in half a period at the stated baud.
    assert_eq!(report.uart_baud, 2_000_000);
    assert!(
        bytes_max as f64 * 10.0 / report.uart_baud as f64 <= 0.001,
        "{bytes_max} B"
    );
}

#[test]
fn instructions_per_step_repeat_run_to_run_and_commands_are_bit_identical() {
    let samples = samples(800);
    let mode = ControllerMode::Coordinated;
    let mut host = InProcess::with_config(mode, board_config());
    let expect: Vec<ActuatorCommand> = samples.iter().map(|s| host.exchange(s).unwrap()).collect();
    let (first, a) = on_target("stm32-ident-a", mode, &samples);
    let (second, b) = on_target("stm32-ident-b", mode, &samples);
    for (h, t) in expect.iter().zip(first.iter().chain(second.iter())) {
        assert_eq!(bits(h), bits(t), "seq {}", h.seq);
    }
    assert_eq!(first.len(), 800);
    assert_eq!(a.instructions.len(), 800);
    assert_eq!(
        a.instructions, b.instructions,
        "instruction counts differ between runs"
    );
    let (mean, max) = a.instructions_mean_max();
    println!("stm32 instructions per step: mean {mean:.1} max {max}");
    assert!(max > 1000 && max < 20_000, "{max}");
}

/// Free-running under `-icount shift=0,sleep=off` with no samples: every tick is idle time for
/// QEMU, which skips ahead, so many virtual seconds pass in little host time. The firmware
/// counts its TIM2 ticks and the time between the first and the last on TIM5 (a separate
/// free-running timer): the tick must come every 2 ms exactly.
#[test]
fn the_timer_task_runs_500_times_per_virtual_second() {
    let mut opts = PilOptions::lockstep(Machine::Stm32f405);
    opts.link_mode = LinkMode::FreeRunning;
    // sleep=off: idle time skips to the next tick, so seconds of virtual time pass quickly.
    opts.clock = fip_host_sim::pil::qemu::Clock::Icount;
    opts.limits = LimitPolicy::AtMostFullScale;
    let mut pil = PilSession::start_with(
        &opts,
        &stm32_elf(),
        &scratch("stm32-rate"),
        ControllerMode::Lqg,
        default_settings(),
        0,
    )
    .unwrap();
    // Waits on the target's own count: asks for its figures until more than 1,000 ticks (2 s of
    // virtual time) have passed. The deadline only catches a target that stopped ticking.
    let hang = Instant::now() + Duration::from_secs(120);
    while pil.link.stats().unwrap().ticks <= 1001 {
        assert!(
            Instant::now() < hang,
            "the timer stopped: {}",
            pil.qemu.console()
        );
    }
    let r = pil.finish().unwrap();
    let (ticks, span_ns) = (r.firmware.ticks as u64, r.firmware.tick_span_ns);
    println!("{ticks} ticks over {span_ns} ns of TIM5 time");
    assert!(span_ns > 2_000_000_000, "only {span_ns} ns of virtual time");
    // ticks - 1 periods of exactly 2 ms between the first tick and the last, give or take the
    // few instructions of interrupt entry before TIM5 is read (no drift: one period in 1000
    // would be 2 ms per 2 s).
    let expect = (ticks - 1) * 2_000_000;
    let diff = span_ns.abs_diff(expect);
    assert!(
        diff < 20_000,
        "{ticks} ticks, {span_ns} ns: off by {diff} ns"
    );
    assert_eq!(r.firmware.steps, 0, "no sample, no step");
}

/// Starts the fault image with a monitor socket; returns QEMU, the link and the monitor.
fn fault_image(name: &str) -> (Qemu, std::net::TcpStream, BufReader<UnixStream>, PathBuf) {
    let elf =
        firmware_image::build_package(STM32_PACKAGE, "fip-stm32f405-fault", STM32_PIL_FEATURES)
            .unwrap();
    let dir = scratch(name);
    let mon = dir.join("monitor.sock");
    let args = vec![
        "-monitor".to_string(),
        format!("unix:{},server,nowait", mon.display()),
    ];
    let (qemu, mut link) = Qemu::start_on(
        Machine::Stm32f405,
        fip_host_sim::pil::qemu::Clock::Icount,
        &elf,
        &dir,
        Duration::from_secs(20),
        &args,
    )
    .unwrap();
    link.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut ready = [0u8; 6];
    link.read_exact(&mut ready).unwrap();
    assert_eq!(&ready, b"ready\n");
    (qemu, link, connect_monitor(&mon), elf)
}

/// The QEMU monitor on its unix socket (QEMU creates it at start).
fn connect_monitor(path: &std::path::Path) -> BufReader<UnixStream> {
    let deadline = Instant::now() + Duration::from_secs(10);
    let sock = loop {
        match UnixStream::connect(path) {
            Ok(s) => break s,
            // A poll: the deadline around it only catches a hang.
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("monitor: {e}"),
        }
    };
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    BufReader::new(sock)
}

/// One word of physical memory through the monitor (`xp /1wx ADDR`).
fn read_word(mon: &mut BufReader<UnixStream>, addr: u32) -> u32 {
    writeln!(mon.get_mut(), "xp /1wx {addr:#x}").unwrap();
    let mut line = String::new();
    loop {
        line.clear();
        mon.read_line(&mut line).unwrap();
        // e.g. "0000000040000434: 0x00000834"
        if let Some(rest) = line.trim().strip_prefix(&format!("{addr:016x}:")) {
            return u32::from_str_radix(rest.trim().trim_start_matches("0x"), 16).unwrap();
        }
    }
}

/// Sends `trigger` to the fault image and waits for `what` on its console: both outputs must
/// go from driven to zero; `check` then reads what else it needs through the monitor. Returns
/// the console.
fn outputs_are_zeroed_by(
    trigger: u8,
    name: &str,
    what: &str,
    check: impl FnOnce(&mut BufReader<UnixStream>, &std::path::Path),
) -> String {
    use fip_board_stm32f405_addrs::*;
    let (mut qemu, mut link, mut mon, elf) = fault_image(name);
    let before = (read_word(&mut mon, U1_CCR), read_word(&mut mon, U2_CCR));
    // u1 = 5 V of 10 V full scale, u2 = 0.5 N of 1 N: half of each PWM period (full duty is
    // a compare value of ARR, 4200 counts).
    let half = (
        read_word(&mut mon, U1_ARR) / 2,
        read_word(&mut mon, U2_ARR) / 2,
    );
    assert!(half.0 > 100, "PWM period {half:?}");
    assert_eq!(before, half, "outputs before the {what}");
    link.write_all(&[trigger]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !qemu.console().contains(what) {
        assert!(Instant::now() < deadline, "no {what}: {}", qemu.console());
        // A poll: the deadline around it only catches a hang.
        std::thread::sleep(Duration::from_millis(20));
    }
    let after = (read_word(&mut mon, U1_CCR), read_word(&mut mon, U2_CCR));
    println!(
        "{what}: TIM3.CCR1 / TIM4.CCR3 {before:?} -> {after:?}; {}",
        qemu.console().trim()
    );
    assert_eq!(after, (0, 0), "outputs after the {what}");
    check(&mut mon, &elf);
    let console = qemu.console();
    qemu.kill();
    console
}

/// The output registers (fip_board_stm32f405::outputs, which builds only for the target): the
/// compare registers TIM3.CCR1 (u1) and TIM4.CCR3 (u2), and their timers' reload registers
/// (RM0090: TIM3 at 0x4000_0400, TIM4 at 0x4000_0800; CCR1 at 0x34, CCR3 at 0x3C, ARR at 0x2C).
mod fip_board_stm32f405_addrs {
    pub const U1_CCR: u32 = 0x4000_0434;
    pub const U2_CCR: u32 = 0x4000_083C;
    pub const U1_ARR: u32 = 0x4000_042C;
    pub const U2_ARR: u32 = 0x4000_082C;
}

#[test]
fn a_panic_leaves_both_outputs_at_zero() {
    outputs_are_zeroed_by(b'p', "stm32-panic", "panic", |_, _| {});
}

#[test]
fn a_hardfault_leaves_both_outputs_at_zero() {
    outputs_are_zeroed_by(b'f', "stm32-fault", "HardFault at pc=", |_, _| {});
}

/// The images are linked with flip-link: the stack sits at the bottom of RAM, below the
/// statics, so an overflow runs off RAM into a HardFault (whose entry needs no stack) instead
/// of writing over them. Both outputs end at zero, the fault saw the stack pointer below RAM,
/// and a word of .data (`FAULT_CANARY`, read through the monitor) is untouched: without
/// flip-link the stack grows down from the top of RAM through .bss and .data first.
#[test]
fn a_stack_overflow_faults_and_leaves_both_outputs_and_the_statics_alone() {
    let what = "off RAM (a stack overflow)";
    let console = outputs_are_zeroed_by(b's', "stm32-overflow", what, |mon, elf| {
        let canary = symbol(elf, "FAULT_CANARY");
        assert!((0x2000_0000..0x2002_0000).contains(&canary), "{canary:#x}");
        assert_eq!(
            read_word(mon, canary),
            0x5AFE_C0DE,
            "FAULT_CANARY after the overflow"
        );
    });
    let sp = console
        .split("stack pointer at 0x")
        .nth(1)
        .and_then(|r| u32::from_str_radix(&r[..8], 16).ok())
        .unwrap_or_else(|| panic!("no stack pointer in {console}"));
    assert!(sp < 0x2000_0000, "the overflow left SP at {sp:#x}");
}

/// The address of `name` in `elf` (arm-none-eabi-nm).
fn symbol(elf: &std::path::Path, name: &str) -> u32 {
    let out = std::process::Command::new("arm-none-eabi-nm")
        .arg(elf)
        .output()
        .expect("arm-none-eabi-nm");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.ends_with(&format!(" {name}")))
        .unwrap_or_else(|| panic!("no symbol {name} in {}", elf.display()));
    u32::from_str_radix(&line[..8], 16).unwrap()
}

/// The commands as written: `host-sim pil --board stm32f405 ... --out A` and
/// `host-sim run ... --out B` write byte-identical run.csv files.
#[test]
fn an_interrupt_without_a_handler_leaves_both_outputs_at_zero() {
    outputs_are_zeroed_by(b'i', "stm32-fault-i", "unexpected exception", |_, _| {});
}

#[test]
fn the_cli_commands_as_written_give_byte_identical_run_csv() {
    let bin = fip_tests::host_sim_bin();
    let (a, b) = (scratch("stm32-cli-A"), scratch("stm32-cli-B"));
    let run = |args: &[&str]| {
        let out = std::process::Command::new(&bin)
            .args(args)
            .env(firmware_image::STM32_ELF_ENV, stm32_elf())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let params = board_params();
    let pil = run(&[
        "pil",
        "--board",
        "stm32f405",
        "--params",
        params.to_str().unwrap(),
        "--controller",
        "coordinated",
        "--duration",
        "4",
        "--out",
        a.to_str().unwrap(),
    ]);
    run(&[
        "run",
        "--params",
        params.to_str().unwrap(),
        "--controller",
        "coordinated",
        "--duration",
        "4",
        "--out",
        b.to_str().unwrap(),
    ]);
    println!("{pil}");
    assert!(std::fs::read(a.join("run.csv")).unwrap() == std::fs::read(b.join("run.csv")).unwrap());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    // The link's figures as the protocol fixes them: per period a sample frame (35 B on the
    // wire, as on the MPS2: tests/pil_cli.rs) and a command (59 B), plus the status frame
    // in the periods that carry one (91 B); 2 Mbaud (USART1 at 84 MHz, oversampling 16), 10 bits a byte.
    assert_eq!(s["uart_baud"], 2_000_000, "{s:#}");
    assert_eq!(s["uart_bytes_per_period"], 35 + 59 + 91, "{s:#}");
    let t = s["uart_time_per_period_s"].as_f64().unwrap();
    assert!((t - 185.0 * 10.0 / 2e6).abs() < 1e-12, "{t} s");
    assert_eq!(s["target_steps"], 2001, "{s:#}");
    // Within the STM32F405's budget of the paper run (tests/budgets/target.toml, +3 %).
    let b = fip_tests::budgets::Budgets::load();
    let mean = s["instructions_per_step"]["mean"].as_f64().unwrap();
    let max = s["instructions_per_step"]["max"].as_f64().unwrap();
    let (limit_mean, limit_max) = (
        b.limit("stm32f405", "instructions_coordinated_mean"),
        b.limit("stm32f405", "instructions_coordinated_max"),
    );
    assert!(
        mean > 1000.0 && mean <= limit_mean && max <= limit_max,
        "{mean:.1} mean / {max} max instructions per step, budget +3 %: \
         {limit_mean:.1} / {limit_max:.0}"
    );
    assert_eq!(s["stale_samples"], 0, "lockstep has no stale samples");
    assert_eq!(s["overruns"], 0);
}

/// Samples of a pendulum held at 0.1 rad, t = seq x 2 ms: the LQG asks for more than 10 V.
fn tilted(n: u32) -> Vec<SensorSample> {
    (0..n)
        .map(|k| SensorSample {
            seq: k,
            t_us: u64::from(k) * fip_shared::SAMPLE_PERIOD_US,
            y2_rad: 0.1,
            ..Default::default()
        })
        .collect()
}

/// The host-silence rule on the board, lockstep: the host answers every command up to the
/// sample at t = 1 s, then sends nothing. Both compare registers, read through the QEMU monitor
/// (the hardware's word, not the firmware's), go from driven to 0; the board counts one
/// `host_lost`, zeroed at the (hold limit + 1)-th control tick after the last step. The
/// controller's commands up to then are the host build's.
#[test]
fn a_host_that_stops_at_1_s_leaves_both_outputs_at_zero_within_the_hold() {
    use fip_board_stm32f405_addrs::*;
    let dir = scratch("stm32-silent");
    let mon_path = dir.join("monitor.sock");
    let mut opts = PilOptions::lockstep(Machine::Stm32f405);
    opts.qemu_args = vec![
        "-monitor".into(),
        format!("unix:{},server,nowait", mon_path.display()),
    ];
    // 100 periods (0.2 s): QEMU's idle time passes at the host's pace in lockstep
    // (icount sleep=on), so the monitor reads the driven outputs well inside the hold.
    let hold = 100;
    let mut config = board_config();
    config.guard.hold_limit = hold;
    let mode = ControllerMode::Coordinated;
    let samples = tilted(501);
    let mut pil = PilSession::start_with(
        &opts,
        &stm32_elf(),
        &dir,
        mode,
        settings_of(&config),
        samples.len(),
    )
    .unwrap();
    assert_eq!(pil.settings.hold_limit, hold);
    let mut mon = connect_monitor(&mon_path);
    let mut host = InProcess::with_config(mode, config);
    let mut last = ActuatorCommand::default();
    for s in &samples {
        last = pil.link.exchange(s).unwrap();
        assert_eq!(
            bits(&last),
            bits(&host.exchange(s).unwrap()),
            "seq {}",
            s.seq
        );
    }
    assert_eq!(last.t_us, 1_000_000);
    let driven = (read_word(&mut mon, U1_CCR), read_word(&mut mon, U2_CCR));
    // u1 = 10 V of 10 V full scale (saturated): full duty, a compare value of ARR.
    assert!(last.u1_v.abs() == U1_FULL_SCALE_V, "{last:?}");
    assert_eq!(
        driven.0,
        read_word(&mut mon, U1_ARR),
        "u1 driven at t = 1 s"
    );
    // The host is silent now; the board's ticks go on.
    let deadline = Instant::now() + Duration::from_secs(10);
    let zeroed = loop {
        let now = (read_word(&mut mon, U1_CCR), read_word(&mut mon, U2_CCR));
        if now == (0, 0) {
            break now;
        }
        assert!(
            Instant::now() < deadline,
            "outputs still {now:?} after 10 s"
        );
        // A poll: the deadline around it only catches a hang.
        std::thread::sleep(Duration::from_millis(5));
    };
    let st = pil.link.stats().unwrap();
    println!(
        "host silent after t = 1 s: TIM3.CCR1 / TIM4.CCR3 {driven:?} -> {zeroed:?}; host_lost {}, \
         zeroed {} ns after the last step (hold {hold} periods = {} ns)",
        st.host_lost,
        st.host_lost_after_ns,
        hold * 2_000_000
    );
    assert_eq!(st.host_lost, 1);
    // The rule counts control ticks: the (hold + 1)-th tick after the last step zeroes.
    assert_eq!(st.host_lost_after_ticks, hold + 1);
    // On the board's own clock (TIM5) that is at least hold periods of 2 ms. No upper bound is
    // asserted on it: under `icount sleep=on` the idle time between ticks is the host's, and
    // QEMU re-arms each tick when its event ran, late by the host's wake-up (measured: 2.05 ms
    // mean tick while samples flowed, 2.12 ms while idle, on a loaded 2-core VM). The tick
    // count above is the rule; the time is printed.
    let period_ns = st.tick_span_ns as f64 / f64::from(st.ticks - 1);
    println!(
        "mean tick period {period_ns:.0} ns on TIM5; zeroed {:.3} mean periods after",
        f64::from(st.host_lost_after_ns) / period_ns
    );
    assert!(st.host_lost_after_ns > hold * 2_000_000);
    assert_eq!(st.steps, 501);
    pil.finish().unwrap();
}

/// The board's Hello names its output full scale, and nothing under QEMU claims a reset cause
/// or a clock the emulator does not model.
#[test]
fn hello_names_the_full_scale_and_the_qemu_clock() {
    let pil = PilSession::start_with(
        &PilOptions::lockstep(Machine::Stm32f405),
        &stm32_elf(),
        &scratch("stm32-hello"),
        ControllerMode::Lqg,
        settings_of(&board_config()),
        0,
    )
    .unwrap();
    let h = pil.hello;
    assert_eq!(
        (h.full_scale.u1_v, h.full_scale.u2_n),
        (U1_FULL_SCALE_V, U2_FULL_SCALE_N)
    );
    assert_eq!(h.reset_cause, 0, "QEMU models no reset flags");
    assert_eq!(h.clock, fip_shared::frame::clock_source::RESET_CLOCK);
    pil.finish().unwrap();
}

/// A configuration above the board's full scale: the host refuses to send it, naming the
/// board's figure; sent anyway (bypassing the host's check), the board refuses it with the code
/// naming the limit, counts it, and keeps the limit in force: the next step saturates at 10 V.
#[test]
fn a_config_above_the_full_scale_is_refused_by_the_host_and_by_the_board() {
    let mut pil = PilSession::start_with(
        &PilOptions::lockstep(Machine::Stm32f405),
        &stm32_elf(),
        &scratch("stm32-limit"),
        ControllerMode::Coordinated,
        settings_of(&board_config()),
        4,
    )
    .unwrap();
    let too_much = ControllerSettings {
        u1_max_v: 1e30,
        ..settings_of(&board_config())
    };
    let host = pil
        .link
        .configure(ControllerMode::Coordinated, too_much, 0)
        .unwrap_err()
        .to_string();
    assert!(host.contains("full scale of 10 V"), "{host}");
    let board = pil
        .link
        .send_config(ControllerMode::Coordinated, too_much, 0)
        .unwrap_err()
        .to_string();
    assert!(
        board.contains("code 10") && board.contains("above the board's full scale"),
        "{board}"
    );
    let tilt = tilted(2);
    let c = pil.link.exchange(&tilt[0]).unwrap();
    assert_eq!(c.u1_v.abs(), U1_FULL_SCALE_V, "{c:?}");
    let st = pil.link.stats().unwrap();
    assert_eq!(st.config_refused, 1);
    // The exact full scale is accepted.
    let at = settings_of(&board_config());
    pil.link
        .send_config(ControllerMode::Coordinated, at, 0)
        .unwrap();
    pil.finish().unwrap();
}

/// `host-sim pil --board stm32f405 ARGS --out DIR`, which must fail before the run (exit 1,
/// no run.csv): its standard error.
fn pil_refused_before_the_run(name: &str, args: &[&str]) -> String {
    let d = scratch(name);
    let _ = std::fs::remove_dir_all(&d);
    let out = std::process::Command::new(fip_tests::host_sim_bin())
        .args(["pil", "--board", "stm32f405"])
        .args(args)
        .args(["--out", d.to_str().unwrap()])
        .env(firmware_image::STM32_ELF_ENV, stm32_elf())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    println!("{err}");
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!d.join("run.csv").exists(), "a run.csv was written");
    err
}

/// `host-sim pil --board stm32f405 --u1-max-v 1e30 ...` fails before the run, naming the
/// board's 10 V: no run.csv.
#[test]
fn the_cli_refuses_a_limit_above_the_full_scale_before_the_run() {
    let args = [
        "--u1-max-v",
        "1e30",
        "--controller",
        "coordinated",
        "--duration",
        "1",
    ];
    let err = pil_refused_before_the_run("stm32-cli-1e30", &args);
    assert!(err.contains("full scale of 10 V"), "{err}");
}

/// `host-sim pil --mode realtime --keep-cpus around-releases` is refused before QEMU starts:
/// the board's QEMU runs between the host's releases too, and a window keeper would starve it.
#[test]
fn realtime_pil_refuses_keepers_around_releases() {
    let args = [
        "--mode",
        "realtime",
        "--controller",
        "lqg",
        "--duration",
        "1",
    ];
    let args = [&args[..], &["--keep-cpus", "around-releases"]].concat();
    let err = pil_refused_before_the_run("stm32-cli-around-releases", &args);
    assert!(
        err.contains("--keep-cpus around-releases is HIL's"),
        "{err}"
    );
}

/// The board's defmt log over RTT (feature `defmt`, for a probe on silicon): under QEMU the
/// RTT up-buffer is a ring in RAM nobody drains, so the test reads it through the monitor
/// (`_SEGGER_RTT`'s control block: the buffer's address, size and write offset) and decodes it
/// with the image's own defmt table.
#[test]
fn the_board_logs_its_start_and_configuration_over_rtt() {
    let elf_copy = images().1.clone();
    let dir = scratch("stm32-rtt");
    let mon_path = dir.join("monitor.sock");
    let mut opts = PilOptions::lockstep(Machine::Stm32f405);
    opts.qemu_args = vec![
        "-monitor".into(),
        format!("unix:{},server,nowait", mon_path.display()),
    ];
    let samples = tilted(20);
    let mut pil = PilSession::start_with(
        &opts,
        &elf_copy,
        &dir,
        ControllerMode::Lqg,
        settings_of(&board_config()),
        samples.len(),
    )
    .unwrap();
    for s in &samples {
        pil.link.exchange(s).unwrap();
    }
    let mut mon = connect_monitor(&mon_path);
    // SEGGER RTT: 16 B id, max up and down buffer counts, then up[0] = name, buffer, size,
    // write offset, read offset, flags.
    let cb = symbol(&elf_copy, "_SEGGER_RTT");
    let (buf, size, write) = (
        read_word(&mut mon, cb + 28),
        read_word(&mut mon, cb + 32),
        read_word(&mut mon, cb + 36),
    );
    assert!(
        size >= 64 && write > 0 && write < size,
        "RTT buffer {buf:#x}, size {size}, write {write}"
    );
    let bytes: Vec<u8> = (0..write.div_ceil(4))
        .flat_map(|i| read_word(&mut mon, buf + 4 * i).to_le_bytes())
        .take(write as usize)
        .collect();
    let (lines, malformed) = fip_host_sim::pil::defmt_log::decode(&elf_copy, &bytes).unwrap();
    let text: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    println!("RTT ({write} B): {text:?}");
    assert_eq!(malformed, 0, "{text:?}");
    assert!(
        text.iter()
            .any(|l| l.starts_with("[INFO] fip-stm32f405: start; board 2")),
        "{text:?}"
    );
    assert!(
        text.iter().any(|l| l == "[INFO] run configured"),
        "{text:?}"
    );
    pil.finish().unwrap();
}
