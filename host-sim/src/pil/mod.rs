//! Processor-in-the-loop: the Cortex-M4F image under QEMU closes the loop over its UART.
//!
//! [`qemu`] starts the emulator, [`link`] speaks the frame protocol as a `ControllerLink`,
//! [`defmt_log`] decodes the firmware's log; [`PilSession`] ties them together for one run;
//! [`run`] is a scenario's link over a session (real-time pacing, the summary's figures);
//! [`calibrate`] measures the byte path, [`bridge`] serves the HIL services with the firmware;
//! [`rig`] logs a board that reads its own sensors (the STM32F405's `rig` build).

pub mod bridge;
pub mod calibrate;
pub mod defmt_log;
pub mod link;
pub mod qemu;
pub mod rig;
pub mod run;

use anyhow::{bail, Context};
use fip_shared::frame::{ControllerSettings, FirmwareStats, Hello, LinkMode, OutputFullScale};
use fip_shared::ControllerMode;
use link::{LinkCounters, PilLink};
use qemu::{Clock, Machine, Qemu};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::Duration;

/// How long QEMU may take to start and connect the link.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(20);
/// How long one answer may take (wall clock) before the sample is sent again.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(5);
/// How long QEMU may take to exit after `Stop`.
pub const EXIT_TIMEOUT: Duration = Duration::from_secs(10);

/// The command latency the coordinated loop tolerates (`tests/delay_margin.rs`): with the
/// command for sample k reaching the plant this long after t_k (u_{k-1} held until then), the
/// 10 s paper run's cart and angle rms errors stay within 10 % of the zero-latency run's; one
/// sub-step more and they do not (measured on the default 10 sub-steps of 0.2 ms: worse ratio
/// 1.014 at 1.0 ms, 1.013 at 1.4 ms, 1.39 at 1.6 ms, a limit cycle from 1.8 ms). A real-time
/// rig must deliver each command within it.
pub const COMMAND_LATENCY_BUDGET_S: f64 = 0.0014;

/// The link's form of the controller's runtime configuration.
pub use fip_firmware::settings::settings_of;

/// The settings of a default-configured controller (as `Controller::new` makes it).
pub fn default_settings() -> ControllerSettings {
    settings_of(&fip_firmware::Config::default())
}

/// What a PIL session does with output limits above the board's full scale (its `Hello`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LimitPolicy {
    /// Send the limits as they are: one above the full scale fails before the run, naming the
    /// board's figure (the board would refuse it too).
    #[default]
    Exactly,
    /// Lower each limit above the full scale to it (the run's limits were not asked for
    /// explicitly: the params' "does not bind" 1000 V cannot be delivered by a board).
    AtMostFullScale,
}

/// `settings` with each output limit no higher than `fs`.
pub fn fit_to_full_scale(settings: ControllerSettings, fs: &OutputFullScale) -> ControllerSettings {
    ControllerSettings {
        u1_max_v: settings.u1_max_v.min(fs.u1_v),
        u2_max_n: settings.u2_max_n.min(fs.u2_n),
        ..settings
    }
}

/// One PIL run in progress: QEMU and the link to its firmware.
pub struct PilSession {
    /// The emulator (killed on drop).
    pub qemu: Qemu,
    /// The link, usable as a `ControllerLink`.
    pub link: PilLink<TcpStream>,
    /// The image.
    pub elf: PathBuf,
    /// The target's instruction budget per step.
    pub budget_instructions: u32,
    /// The board.
    pub machine: Machine,
    /// What the board said at start.
    pub hello: Hello,
    /// The settings the target was configured with (after [`PilOptions::limits`]).
    pub settings: ControllerSettings,
}

/// How to start a PIL session.
#[derive(Clone, Debug)]
pub struct PilOptions {
    /// The emulated board.
    pub machine: Machine,
    /// Who sets the pace on the target.
    pub link_mode: LinkMode,
    /// QEMU's virtual time.
    pub clock: Clock,
    /// Instruction budget of a step (0: the target's own).
    pub budget_instructions: u32,
    /// Extra QEMU arguments (e.g. a monitor socket).
    pub qemu_args: Vec<String>,
    /// Output limits above the board's full scale: refused, or lowered to it.
    pub limits: LimitPolicy,
    /// A rig board (its own sensors, [`rig`]) is expected: a session refuses a board that is
    /// not what it expects, either way.
    pub rig: bool,
}

impl PilOptions {
    /// Lockstep on `machine` under icount, the target's own budget, limits sent as they are.
    /// A board with a control timer runs with `sleep=on` ([`Clock::IcountSleep`]): its idle
    /// time follows the host's clock, so the host-silence rule counts the host's real pauses
    /// (with `sleep=off` every idle moment would skip whole periods ahead).
    pub fn lockstep(machine: Machine) -> Self {
        Self {
            machine,
            link_mode: LinkMode::Lockstep,
            clock: match machine {
                Machine::Mps2An386 => Clock::Icount,
                Machine::Stm32f405 => Clock::IcountSleep,
            },
            budget_instructions: 0,
            qemu_args: Vec::new(),
            limits: LimitPolicy::Exactly,
            rig: false,
        }
    }

    /// A rig board under QEMU: free-running on its own tick, under icount without sleep (the
    /// board's time does not wait for the host, whose reading applies back-pressure through
    /// the UART).
    pub fn rig() -> Self {
        Self {
            link_mode: LinkMode::FreeRunning,
            clock: Clock::Icount,
            rig: true,
            ..Self::lockstep(Machine::Stm32f405)
        }
    }
}

/// What a finished PIL run reports.
#[derive(Debug)]
pub struct PilReport {
    /// The target's whole-run figures.
    pub firmware: FirmwareStats,
    /// The host side's counters.
    pub counters: LinkCounters,
    /// Instructions of each step.
    pub instructions: Vec<u32>,
    /// The target's instruction budget per step.
    pub budget_instructions: u32,
    /// QEMU's exit status.
    pub exit: ExitStatus,
    /// Semihosting output.
    pub console: String,
    /// The decoded defmt log.
    pub log: Vec<defmt_log::LogLine>,
    /// defmt frames that did not decode.
    pub log_malformed: usize,
    /// Bytes on the line in each exchange (both directions, framing included).
    pub period_bytes: Vec<u32>,
    /// The target's line rate (baud, from its `Hello`).
    pub uart_baud: u32,
    /// The board.
    pub machine: Machine,
    /// What the board said at start (full scale, reset cause, clock).
    pub hello: Hello,
    /// The settings the target ran with.
    pub settings: ControllerSettings,
}

/// Mean and largest of `v` (0 when empty).
fn mean_max(v: &[u32]) -> (f64, u32) {
    if v.is_empty() {
        return (0.0, 0);
    }
    let sum: u64 = v.iter().map(|&x| x as u64).sum();
    (
        sum as f64 / v.len() as f64,
        v.iter().copied().max().unwrap_or(0),
    )
}

impl PilReport {
    /// Mean and largest instructions per step (0 without steps).
    pub fn instructions_mean_max(&self) -> (f64, u32) {
        mean_max(&self.instructions)
    }

    /// Mean and largest bytes per exchange (0 without exchanges).
    pub fn period_bytes_mean_max(&self) -> (f64, u32) {
        mean_max(&self.period_bytes)
    }
}

impl PilSession {
    /// Starts `elf` under QEMU (files in `files`), connects and configures `mode` with
    /// `settings` and the target's own step budget.
    pub fn start(
        elf: &Path,
        files: &Path,
        mode: ControllerMode,
        settings: ControllerSettings,
        expected_steps: usize,
    ) -> anyhow::Result<Self> {
        Self::start_with_budget(elf, files, mode, settings, expected_steps, 0)
    }

    /// As [`PilSession::start`], with an instruction budget per step (0: the target's own).
    pub fn start_with_budget(
        elf: &Path,
        files: &Path,
        mode: ControllerMode,
        settings: ControllerSettings,
        expected_steps: usize,
        budget_instructions: u32,
    ) -> anyhow::Result<Self> {
        let opts = PilOptions {
            budget_instructions,
            ..PilOptions::lockstep(Machine::Mps2An386)
        };
        Self::start_with(&opts, elf, files, mode, settings, expected_steps)
    }

    /// Starts `elf` on the board and with the pace of `opts`.
    pub fn start_with(
        opts: &PilOptions,
        elf: &Path,
        files: &Path,
        mode: ControllerMode,
        settings: ControllerSettings,
        expected_steps: usize,
    ) -> anyhow::Result<Self> {
        let (qemu, stream) = Qemu::start_on(
            opts.machine,
            opts.clock,
            elf,
            files,
            CONNECT_TIMEOUT,
            &opts.qemu_args,
        )?;
        stream.set_read_timeout(Some(REPLY_TIMEOUT))?;
        let mut link = PilLink::new(stream, expected_steps);
        link.link_mode = opts.link_mode;
        let hello = link
            .wait_hello()
            .map_err(|e| anyhow::anyhow!("{e}; QEMU console:\n{}", qemu.console()))?;
        let is_rig = rig::is_rig(hello.board);
        if is_rig != opts.rig {
            let (what, how) = if is_rig {
                (
                    "a rig build (the board reads its own sensors and refuses samples)",
                    "log it with `host-sim rig`, or build the image without feature `rig` for PIL",
                )
            } else {
                (
                    "not a rig build (its samples come over the link)",
                    "build it with feature `rig` (firmware_image::STM32_RIG_FEATURES)",
                )
            };
            bail!("{} is {what}: {how}", elf.display());
        }
        let settings = match opts.limits {
            LimitPolicy::Exactly => settings,
            LimitPolicy::AtMostFullScale => fit_to_full_scale(settings, &hello.full_scale),
        };
        // A limit above the full scale is refused here, before QEMU's console matters.
        let budget_instructions = match link.configure(mode, settings, opts.budget_instructions) {
            Ok(b) => b,
            Err(e @ crate::sim::link::LinkError::Protocol(_)) => anyhow::bail!("{e}"),
            Err(e) => anyhow::bail!("{e}; QEMU console:\n{}", qemu.console()),
        };
        Ok(Self {
            qemu,
            link,
            elf: elf.to_path_buf(),
            budget_instructions,
            machine: opts.machine,
            hello,
            settings,
        })
    }

    /// Fetches the target's figures, stops it, waits for QEMU and decodes the log.
    pub fn finish(mut self) -> anyhow::Result<PilReport> {
        self.link.stream().set_read_timeout(Some(REPLY_TIMEOUT))?;
        let firmware = self
            .link
            .stats()
            .map_err(|e| anyhow::anyhow!("{e}; QEMU console:\n{}", self.qemu.console()))?;
        self.link.stop_and_drain()?;
        let exit = self.qemu.wait(EXIT_TIMEOUT)?;
        let console = self.qemu.console();
        if !exit.success() {
            bail!("QEMU ended with {exit}; console:\n{console}");
        }
        let bytes = self.qemu.defmt_bytes();
        // An image built without defmt (the STM32 board's) logs nothing.
        let (log, log_malformed) = if bytes.is_empty() && self.machine != Machine::Mps2An386 {
            (Vec::new(), 0)
        } else {
            defmt_log::decode(&self.elf, &bytes).context("decoding the defmt log")?
        };
        Ok(PilReport {
            firmware,
            counters: self.link.counters,
            instructions: std::mem::take(&mut self.link.instructions),
            budget_instructions: self.budget_instructions,
            exit,
            console,
            log,
            log_malformed,
            period_bytes: std::mem::take(&mut self.link.period_bytes),
            uart_baud: self.hello.uart_baud,
            machine: self.machine,
            hello: self.hello,
            settings: self.settings,
        })
    }
}
