//! The link service: frames in, controller steps, frames out. Board-independent and safe; each
//! board supplies only its I/O through [`Board`] (send a frame, measure a step, its stack and
//! its free-running clock) and calls [`Service::handle`] for every received frame and
//! [`Service::tick`] at every control timer tick (or [`Service::run_period`] at once after a
//! sample, on a board without a control timer).
//!
//! Host to target: `Config` (a fresh controller, the pace, the status rate, the step budget),
//! `Sample`, `StatsRequest`, `Stop`. Target to host: `Hello` (the board sends it at start),
//! `ConfigAck`, the compact `Command` every period, `Status` at a low rate, `Nack`.
//!
//! - **Lockstep**: a new sample is stepped on at once and answered (at the next tick on a board
//!   that does not call [`Service::on_frames`]). Command k is computed only after sample k
//!   arrived, whatever the timing: the run is deterministic and bit-identical to the host build.
//! - **Free-running**: every tick steps. It takes the newest sample (older unprocessed ones are
//!   dropped); a tick without a new one is counted stale and the controller holds
//!   (`Controller::missing_sample`: the last good output for `hold_limit` periods, then zero),
//!   so a silent host leaves the plant with a safe output.
//!
//! - **Target-paced**: the tick sets the sampling instant, as on a board that reads its sensors
//!   at the tick. Each tick sends a `SampleRequest`; the board calls [`Service::on_frames`]
//!   as soon as a frame arrived, which steps on the new sample at once and answers. A tick that
//!   finds its previous request unanswered is counted stale and steps on the last sample again
//!   (the guard holds, then zeroes), as free-running does.
//!
//! **The host-silence rule, in every mode**: a run of control ticks without a new sample, longer
//! than the hold limit, puts both outputs to zero and counts `host_lost` (once per silence; the
//! outputs stay at zero until a sample is stepped on again). In lockstep it does not touch the
//! controller, so the host's commands stay bit-identical whatever its pauses. A board that
//! starts, or takes a `Config`, starts with both outputs at zero.
//!
//! **Limits**: the board's output full scale comes with its `Hello`; a `Config` whose limit
//! exceeds it is refused (the code in `ConfigAck` names the limit, `config_refused` counts it)
//! and the configuration in force stays. The default configuration limits each output to the
//! full scale.
//!
//! **A board with its own sensors** (a rig build, [`Board::sensors`]): at each control tick of
//! a configured run the board's reading is the period's sample, numbered from 0 at the run's
//! first tick and timed on the board's clock. It goes to the host as a `Sample` frame (the host
//! logs it) before the period's command, and is stepped on as a received one would be; a
//! sample from the host is refused. The host configures such a board free-running. A `Config`
//! zeroes its encoders.
//!
//! In all, a sample whose seq equals the last one answered is answered again (status, then the
//! stored command) without a new step: the host resends when an answer was lost, so a step
//! never runs twice for one sample. An overrun is a step over the instruction budget, or (told
//! by the board) a tick that found the previous tick's work still running. The bulky figures
//! (fault counters, ticks, stale samples, overruns, stack) travel in a `Status` frame every
//! `status_every` periods, in the period where the fault counters changed (before the command,
//! so the host can rebuild each full command exactly), after a repeat and on request.

use crate::sensors::{LinkSamples, SensorSource};
use crate::settings;
use crate::{ActuatorCommand, Controller, ControllerMode, SensorSample};
use fip_shared::frame::{CommandFrame, FirmwareStats, FrameError, Hello, LinkMode, Message};
use fip_shared::{status, FaultCounters};

/// What a board gives the service.
pub trait Board {
    /// Runs `f` and returns what it cost (instructions under QEMU, cycles on silicon).
    fn measure(&mut self, f: &mut dyn FnMut()) -> u32;
    /// Sends one message to the host.
    fn send(&mut self, msg: &Message);
    /// Deepest stack use so far (bytes; 0 if the board does not measure it).
    fn stack_peak_bytes(&mut self) -> u32 {
        0
    }
    /// Frames the board could not send so far (0 if it drops none).
    fn tx_dropped(&self) -> u32 {
        0
    }
    /// The board's own sensors, if it reads them (a rig build): the service then takes every
    /// period's sample from them at the tick, and refuses samples from the host.
    fn sensors(&mut self) -> Option<&mut dyn SensorSource> {
        None
    }
}

/// What the board must do after [`Service::handle`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// Nothing.
    None,
    /// The host ended the run: outputs to zero, no more steps.
    Stop,
    /// A new run was configured: outputs to zero until its first command.
    Configured,
}

/// The link service of one board.
pub struct Service {
    hello: Hello,
    controller: Controller,
    link: LinkMode,
    status_every: u32,
    budget: u32,
    default_budget: u32,
    /// The samples from the host (or offered by the board from its own sensors).
    samples: LinkSamples,
    last_input: Option<SensorSample>,
    last: Option<CommandFrame>,
    status_faults: FaultCounters,
    since_status: u32,
    first_tick_ns: Option<u64>,
    stopped: bool,
    /// Target-paced: a request went out and its sample has not been stepped yet.
    requested: bool,
    /// A `Config` started a run.
    configured: bool,
    /// A step on a new sample since the last tick.
    fresh: bool,
    /// Ticks since the last step on a new sample.
    silent_ticks: u32,
    /// The host is lost (outputs at zero) until the next new sample.
    lost: bool,
    /// The board's clock at the last step on a new sample (ns).
    last_step_ns: u64,
    stats: FirmwareStats,
}

impl Service {
    /// A service for the board `hello` describes, with a controller in `mode` limited to the
    /// board's full scale until the host configures it ([`settings::default_for`]), lockstep,
    /// a step budget of `default_budget` instructions, and a stack window of
    /// `stack_painted_bytes`.
    pub fn new(
        mode: ControllerMode,
        hello: Hello,
        default_budget: u32,
        stack_painted_bytes: u32,
    ) -> Self {
        Self {
            hello,
            controller: Controller::with_config(mode, settings::default_for(&hello.full_scale)),
            link: LinkMode::Lockstep,
            status_every: 0,
            budget: default_budget,
            default_budget,
            samples: LinkSamples::default(),
            last_input: None,
            last: None,
            status_faults: FaultCounters::default(),
            since_status: 0,
            first_tick_ns: None,
            stopped: false,
            requested: false,
            configured: false,
            fresh: false,
            silent_ticks: 0,
            lost: false,
            last_step_ns: 0,
            stats: FirmwareStats {
                stack_painted_bytes,
                ..FirmwareStats::default()
            },
        }
    }

    /// Says `Hello` (the board, its line rate, full scale, reset cause and clock): once at
    /// start, before anything else.
    pub fn say_hello(&self, board: &mut dyn Board) {
        board.send(&Message::Hello(self.hello));
    }

    /// What the board said in its `Hello`.
    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    /// The figures so far.
    pub fn stats(&self) -> &FirmwareStats {
        &self.stats
    }

    /// The controller (for inspection).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The pace in force.
    pub fn link_mode(&self) -> LinkMode {
        self.link
    }

    /// A sample the board read from its own sensors ([`crate::sensors::HardwareSamples`]),
    /// in the place of one received: it is stepped on as a received one would be.
    pub fn offer(&mut self, sample: SensorSample) {
        self.samples.offer(sample);
    }

    /// Whether a sample waits for the next period.
    pub fn has_sample(&self) -> bool {
        self.samples.is_waiting()
    }

    /// Whether a `Config` started a run (a rig board reads its sensors only then).
    pub fn configured(&self) -> bool {
        self.configured
    }

    /// Whether the host ended the run.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// Counts frames lost outside the service (a full receive queue) as refused.
    pub fn count_lost_frames(&mut self, n: u32) {
        self.stats.bad_frames = self.stats.bad_frames.wrapping_add(n);
    }

    fn refuse(&mut self, board: &mut dyn Board) {
        self.stats.bad_frames = self.stats.bad_frames.wrapping_add(1);
        board.send(&Message::Nack {
            bad_frames: self.stats.bad_frames,
        });
    }

    fn send_status(&mut self, board: &mut dyn Board) {
        self.stats.stack_peak_bytes = board.stack_peak_bytes();
        self.stats.tx_dropped = board.tx_dropped();
        board.send(&Message::Status(self.stats));
        self.status_faults = self.stats.faults;
        self.since_status = 0;
    }

    /// Takes one received frame (or why it was refused).
    pub fn handle(&mut self, frame: Result<Message, FrameError>, board: &mut dyn Board) -> Event {
        let msg = match frame {
            Ok(m) => m,
            Err(_) => {
                self.refuse(board);
                return Event::None;
            }
        };
        match msg {
            Message::Config {
                mode,
                link,
                status_every,
                budget_instructions,
                settings,
            } => {
                // A fresh controller; settings that fail validation, or ask for more than the
                // output stage delivers, are refused (the code goes back in the ack, the
                // refusal is counted) and the configuration in force so far stays.
                let checked = settings::config_from_settings(&settings).and_then(|c| {
                    settings::within_full_scale(&c, &self.hello.full_scale).map(|()| c)
                });
                let (controller, refused) = match checked {
                    Ok(c) => (Controller::with_config(mode, c), 0),
                    Err(e) => (
                        Controller::with_config(mode, *self.controller.config()),
                        e.code(),
                    ),
                };
                self.controller = controller;
                self.link = link;
                self.status_every = status_every;
                self.budget = if budget_instructions == 0 {
                    self.default_budget
                } else {
                    budget_instructions
                };
                self.samples.clear();
                self.last_input = None;
                self.last = None;
                self.stopped = false;
                // A fresh run: its own figures (refused frames and configurations stay
                // whole-link counts).
                let config_refused = self
                    .stats
                    .config_refused
                    .wrapping_add(u32::from(refused != 0));
                self.stats = FirmwareStats {
                    bad_frames: self.stats.bad_frames,
                    config_refused,
                    stack_painted_bytes: self.stats.stack_painted_bytes,
                    ..FirmwareStats::default()
                };
                self.status_faults = FaultCounters::default();
                self.since_status = 0;
                self.first_tick_ns = None;
                self.requested = false;
                self.configured = true;
                self.fresh = false;
                self.silent_ticks = 0;
                self.lost = false;
                if let Some(sensors) = board.sensors() {
                    sensors.start();
                }
                board.send(&Message::ConfigAck {
                    mode,
                    link,
                    budget_instructions: self.budget,
                    refused,
                });
                return Event::Configured;
            }
            // A board that reads its own sensors takes no sample from the host.
            Message::Sample(_) | Message::SampleCompact(_) if board.sensors().is_some() => {
                self.refuse(board)
            }
            Message::Sample(s) | Message::SampleCompact(s) => self.samples.offer(s),
            Message::StatsRequest => self.send_status(board),
            Message::Stop => {
                self.stopped = true;
                self.stats.stack_peak_bytes = board.stack_peak_bytes();
                return Event::Stop;
            }
            // Target-to-host kinds are not expected here: refused.
            Message::Hello { .. }
            | Message::ConfigAck { .. }
            | Message::Command(_)
            | Message::Status(_)
            | Message::Nack { .. }
            | Message::SampleRequest { .. } => self.refuse(board),
        }
        Event::None
    }

    /// One tick of the board's control timer at `now_ns` on its free-running clock;
    /// `overran` when the previous tick's work was still running at this one. Returns the
    /// output to apply, if this period produced one.
    pub fn tick(
        &mut self,
        now_ns: u64,
        overran: bool,
        board: &mut dyn Board,
    ) -> Option<ActuatorCommand> {
        if self.stopped {
            return None;
        }
        self.stats.ticks = self.stats.ticks.wrapping_add(1);
        let first = *self.first_tick_ns.get_or_insert(now_ns);
        self.stats.tick_span_ns = now_ns.wrapping_sub(first);
        if overran {
            self.stats.overruns = self.stats.overruns.wrapping_add(1);
        }
        self.read_own_sensors(board);
        let out = match self.link {
            LinkMode::FreeRunning => self.run_period(board),
            LinkMode::Lockstep if self.samples.is_waiting() => self.run_period(board),
            LinkMode::Lockstep => None,
            LinkMode::TargetPaced => {
                // A sample that came since the last call is stepped now; the previous request
                // still unanswered is a stale period; then this tick's request.
                let out = if self.samples.is_waiting() || self.requested {
                    self.run_period(board)
                } else {
                    None
                };
                self.requested = true;
                board.send(&Message::SampleRequest {
                    tick: self.stats.ticks,
                });
                out
            }
        };
        if self.fresh {
            self.last_step_ns = now_ns;
        }
        self.watch_host(now_ns).or(out)
    }

    /// A board with its own sensors, in a configured run: this tick's sample, numbered from 0
    /// at the run's first tick and timed on the board's clock from it, goes to the host (for
    /// its log, before the command) and waits for this period's step.
    fn read_own_sensors(&mut self, board: &mut dyn Board) {
        if !self.configured {
            return;
        }
        let seq = self.stats.ticks.wrapping_sub(1);
        let t_us = self.stats.tick_span_ns / 1_000;
        if let Some(s) = board.sensors().and_then(|src| src.sample(seq, t_us)) {
            board.send(&Message::Sample(s));
            self.samples.offer(s);
        }
    }

    /// The host-silence rule (module comment), once per tick: after more than `hold_limit`
    /// ticks without a step on a new sample, the zero output (and `host_lost` counted once).
    fn watch_host(&mut self, now_ns: u64) -> Option<ActuatorCommand> {
        if core::mem::take(&mut self.fresh) {
            self.silent_ticks = 0;
            self.lost = false;
            return None;
        }
        // No sample since the start: the outputs are at zero already.
        self.last_input?;
        self.silent_ticks = self.silent_ticks.saturating_add(1);
        if self.silent_ticks <= self.controller.config().guard.hold_limit {
            return None;
        }
        if !self.lost {
            self.lost = true;
            self.stats.host_lost = self.stats.host_lost.wrapping_add(1);
            let after = now_ns.saturating_sub(self.last_step_ns);
            self.stats.host_lost_after_ns = u32::try_from(after).unwrap_or(u32::MAX);
            self.stats.host_lost_after_ticks = self.silent_ticks;
        }
        Some(ActuatorCommand {
            seq: self.stats.last_seq,
            status: status::SAFE_HOLD,
            ..ActuatorCommand::default()
        })
    }

    /// Lockstep and target-paced: after frames arrived outside a tick (at `now_ns` on the
    /// board's clock), steps on a new sample at once and answers it; returns the output to
    /// apply. Does nothing free-running (it steps at the tick) or without a new sample.
    pub fn on_frames(&mut self, now_ns: u64, board: &mut dyn Board) -> Option<ActuatorCommand> {
        if self.link == LinkMode::FreeRunning || !self.samples.is_waiting() {
            return None;
        }
        let out = self.run_period(board);
        if core::mem::take(&mut self.fresh) {
            // The host-silence count starts at the step: the next tick is the first without.
            self.last_step_ns = now_ns;
            self.silent_ticks = 0;
            self.lost = false;
        }
        out
    }

    /// One control period: steps on the new sample if there is one (or, free-running, on the
    /// last one again, counted stale), sends what the period owes the host, returns the output.
    pub fn run_period(&mut self, board: &mut dyn Board) -> Option<ActuatorCommand> {
        if self.stopped {
            return None;
        }
        let sample = match self.samples.sample(0, 0) {
            Some(s) => Some(s),
            None if self.link != LinkMode::Lockstep && self.last_input.is_some() => {
                self.stats.stale = self.stats.stale.wrapping_add(1);
                None
            }
            None => return None,
        };
        let fresh = sample.is_some();
        self.requested = false;
        self.fresh |= fresh;
        if let Some(s) = sample {
            if let Some(last) = self.last.filter(|c| c.seq == s.seq) {
                self.stats.repeats = self.stats.repeats.wrapping_add(1);
                self.send_status(board);
                board.send(&Message::Command(last));
                return None;
            }
        }
        let mut command = ActuatorCommand::default();
        let controller = &mut self.controller;
        let instructions = board.measure(&mut || {
            command = match &sample {
                Some(s) => controller.step(s),
                None => controller.missing_sample(),
            }
        });
        let seq = command.seq;
        if sample.is_some() {
            self.last_input = sample;
        }
        let st = &mut self.stats;
        st.steps = st.steps.wrapping_add(1);
        st.max_step_instructions = st.max_step_instructions.max(instructions);
        if instructions > self.budget {
            st.overruns = st.overruns.wrapping_add(1);
        }
        st.last_seq = seq;
        st.faults = command.telemetry.faults;
        self.since_status = self.since_status.saturating_add(1);
        let due = self.status_every != 0 && self.since_status >= self.status_every;
        if due || self.stats.faults != self.status_faults {
            self.send_status(board);
        }
        if fresh {
            let frame = CommandFrame::of(&command, instructions);
            self.last = Some(frame);
            board.send(&Message::Command(frame));
        }
        Some(command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;
    use fip_shared::frame::{board, ControllerSettings, OutputFullScale};
    use fip_shared::SAMPLE_PERIOD_US;

    /// A board like the STM32's: 10 V and 1 N full scale.
    fn hello() -> Hello {
        Hello {
            board: board::STM32F405,
            uart_baud: 2_000_000,
            full_scale: OutputFullScale {
                u1_v: 10.0,
                u2_n: 1.0,
            },
            reset_cause: 0,
            clock: 0,
        }
    }

    /// The settings of `config` on the STM32-like board: the controller's defaults within its
    /// full scale.
    fn board_settings() -> ControllerSettings {
        crate::settings::settings_of(&settings::default_for(&hello().full_scale))
    }

    fn board_controller() -> Controller {
        Controller::with_config(
            ControllerMode::Coordinated,
            settings::default_for(&hello().full_scale),
        )
    }

    #[derive(Default)]
    struct Mock {
        sent: Vec<Message>,
        tx_dropped: u32,
    }

    impl Board for Mock {
        fn measure(&mut self, f: &mut dyn FnMut()) -> u32 {
            f();
            100
        }
        fn send(&mut self, msg: &Message) {
            self.sent.push(*msg);
        }
        fn stack_peak_bytes(&mut self) -> u32 {
            42
        }
        fn tx_dropped(&self) -> u32 {
            self.tx_dropped
        }
    }

    fn sample(k: u32) -> SensorSample {
        SensorSample {
            seq: k,
            t_us: k as u64 * SAMPLE_PERIOD_US,
            y2_rad: 0.05,
            ..Default::default()
        }
    }

    /// The host's `Config` of a run (no instruction budget: the board's own).
    fn config(
        mode: ControllerMode,
        link: LinkMode,
        status_every: u32,
        settings: ControllerSettings,
    ) -> Message {
        Message::Config {
            mode,
            link,
            status_every,
            budget_instructions: 0,
            settings,
        }
    }

    fn configured(link: LinkMode, status_every: u32) -> (Service, Mock) {
        let mut svc = Service::new(ControllerMode::Coordinated, hello(), 336_000, 1024);
        let mut b = Mock::default();
        let settings = board_settings();
        let event = svc.handle(
            Ok(config(
                ControllerMode::Coordinated,
                link,
                status_every,
                settings,
            )),
            &mut b,
        );
        assert_eq!(event, Event::Configured);
        assert!(matches!(
            b.sent.pop(),
            Some(Message::ConfigAck {
                budget_instructions: 336_000,
                refused: 0,
                ..
            })
        ));
        (svc, b)
    }

    #[test]
    fn lockstep_answers_each_sample_once_and_as_the_host_build_computes_it() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        let mut host = board_controller();
        for k in 0..20 {
            // Idle ticks do nothing in lockstep.
            assert_eq!(svc.tick(k as u64 * 2_000_000, false, &mut b), None);
            svc.handle(Ok(Message::Sample(sample(k))), &mut b);
            let out = svc.tick(k as u64 * 2_000_000 + 1, false, &mut b).unwrap();
            let expect = host.step(&sample(k));
            assert_eq!(out, expect);
            match b.sent.as_slice() {
                [Message::Command(c)] => {
                    assert_eq!(c.to_command(expect.t_us, expect.telemetry.faults), expect)
                }
                other => panic!("{other:?}"),
            }
            b.sent.clear();
        }
        let st = svc.stats();
        assert_eq!((st.steps, st.ticks, st.stale, st.repeats), (20, 40, 0, 0));
    }

    #[test]
    fn a_repeated_sample_is_answered_again_without_a_step() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        svc.run_period(&mut b);
        let first = b.sent.pop();
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        assert_eq!(svc.run_period(&mut b), None);
        assert_eq!(b.sent.pop(), first);
        assert!(matches!(b.sent.pop(), Some(Message::Status(s)) if s.last_seq == 0));
        assert_eq!((svc.stats().steps, svc.stats().repeats), (1, 1));
    }

    #[test]
    fn a_status_precedes_the_command_whose_step_changed_the_fault_counters() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        let mut bad = sample(1);
        bad.y1_m = f32::NAN;
        for s in [sample(0), bad, sample(2)] {
            svc.handle(Ok(Message::Sample(s)), &mut b);
            svc.run_period(&mut b);
        }
        match b.sent.as_slice() {
            [Message::Command(c0), Message::Status(st), Message::Command(c1), Message::Command(c2)] =>
            {
                assert_eq!(
                    (c0.faults_total, c1.faults_total, c2.faults_total),
                    (0, 1, 1)
                );
                assert_eq!((st.last_seq, st.faults.non_finite), (1, 1));
            }
            other => panic!("{other:?}"),
        }
    }

    /// A rig board: its own sensors (a reading that moves every period and can be zeroed).
    struct Rig {
        sent: Vec<Message>,
        samples: crate::sensors::HardwareSamples<Moving>,
    }

    struct Moving {
        raw: crate::sensors::RawReading,
        zeroed: u32,
    }

    impl crate::sensors::ReadSensors for Moving {
        fn read(&mut self) -> crate::sensors::RawReading {
            self.raw.angle_counts += 3;
            self.raw.accel_raw += 7;
            self.raw
        }
        fn zero(&mut self) {
            self.zeroed += 1;
            self.raw.angle_counts = 0;
        }
    }

    impl Board for Rig {
        fn measure(&mut self, f: &mut dyn FnMut()) -> u32 {
            f();
            100
        }
        fn send(&mut self, msg: &Message) {
            self.sent.push(*msg);
        }
        fn sensors(&mut self) -> Option<&mut dyn SensorSource> {
            Some(&mut self.samples)
        }
    }

    #[test]
    fn a_rig_board_steps_on_its_own_reading_every_tick_and_refuses_host_samples() {
        let mut svc = Service::new(ControllerMode::Coordinated, hello(), 336_000, 1024);
        let mut b = Rig {
            sent: Vec::new(),
            samples: crate::sensors::HardwareSamples::new(Moving {
                raw: crate::sensors::RawReading {
                    cart_counts: -40,
                    angle_counts: 500,
                    accel_raw: 2048,
                },
                zeroed: 0,
            }),
        };
        // Before a run is configured the sensors are not read and nothing steps.
        assert_eq!(svc.tick(0, false, &mut b), None);
        assert!(b.sent.is_empty());
        let cfg = config(
            ControllerMode::Coordinated,
            LinkMode::FreeRunning,
            0,
            board_settings(),
        );
        assert_eq!(svc.handle(Ok(cfg), &mut b), Event::Configured);
        b.sent.clear();
        // A sample from the host is refused: the board reads its own.
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        assert!(matches!(
            b.sent.pop(),
            Some(Message::Nack { bad_frames: 1 })
        ));
        assert!(!svc.has_sample());
        let mut host = board_controller();
        for k in 0..20u32 {
            let now_ns = 5_000_000 + u64::from(k) * 2_000_000;
            let out = svc.tick(now_ns, false, &mut b).unwrap();
            // The reading went to the host first, numbered and timed from the run's start,
            // then the command stepped on it.
            let (s, c) = match b.sent.as_slice() {
                [Message::Sample(s), Message::Command(c)] => (*s, *c),
                other => panic!("tick {k}: {other:?}"),
            };
            b.sent.clear();
            assert_eq!((s.seq, s.t_us), (k, u64::from(k) * 2_000));
            // Zeroed at the Config: the angle counts from there, the cart was not moved.
            assert_eq!(s.y2_rad, crate::sensors::angle_rad(3 * (k as i32 + 1)));
            assert_eq!(s.y1_m, crate::sensors::cart_m(-40));
            assert_eq!(
                s.y3_m_s2,
                crate::sensors::accel_m_s2(2048 + 7 * (k as u16 + 1))
            );
            let expect = host.step(&s);
            assert_eq!(out.u1_v.to_bits(), expect.u1_v.to_bits(), "tick {k}");
            assert_eq!(c.u1_v.to_bits(), expect.u1_v.to_bits());
        }
        assert_eq!(b.samples.sensors().zeroed, 1);
        assert_eq!(svc.stats().stale, 0);
        assert_eq!(svc.stats().steps, 20);
        // Stopped: no more readings.
        svc.handle(Ok(Message::Stop), &mut b);
        assert_eq!(svc.tick(99_000_000, false, &mut b), None);
        assert!(b.sent.is_empty());
    }

    #[test]
    fn free_running_counts_stale_ticks_and_the_guard_zeroes_a_silent_link() {
        let (mut svc, mut b) = configured(LinkMode::FreeRunning, 50);
        let hold = svc.controller().config().guard.hold_limit;
        // Before the first sample there is nothing to hold: no step, nothing stale.
        assert_eq!(svc.tick(0, false, &mut b), None);
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        let first = svc.tick(1, false, &mut b).unwrap();
        assert!(first.u1_v != 0.0);
        // The host goes silent: every tick is stale; the output is held, then zero.
        let mut outs = Vec::new();
        for k in 0..2 * hold {
            outs.push(svc.tick(2 + k as u64, false, &mut b).unwrap());
        }
        assert_eq!(svc.stats().stale, 2 * hold);
        assert_eq!(outs[0].u1_v, first.u1_v, "held");
        let last = outs.last().unwrap();
        assert_eq!((last.u1_v, last.u2_n), (0.0, 0.0), "zeroed");
        // Only one command went to the host (stale periods answer no sample).
        let commands = b
            .sent
            .iter()
            .filter(|m| matches!(m, Message::Command(_)))
            .count();
        assert_eq!(commands, 1);
        // Two samples in one period: the newest is used.
        svc.handle(Ok(Message::Sample(sample(1))), &mut b);
        svc.handle(Ok(Message::Sample(sample(2))), &mut b);
        b.sent.clear();
        svc.tick(100, true, &mut b);
        assert!(matches!(b.sent.last(), Some(Message::Command(c)) if c.seq == 2));
        assert_eq!(svc.stats().overruns, 1);
        assert_eq!(svc.stats().tick_span_ns, 100);
    }

    #[test]
    fn target_paced_asks_at_each_tick_steps_on_arrival_and_counts_unanswered_ticks_stale() {
        let (mut svc, mut b) = configured(LinkMode::TargetPaced, 0);
        let mut host = board_controller();
        assert_eq!(svc.tick(0, false, &mut b), None);
        assert_eq!(b.sent.pop(), Some(Message::SampleRequest { tick: 1 }));
        assert_eq!(svc.on_frames(0, &mut b), None, "nothing arrived yet");
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        let out = svc.on_frames(0, &mut b).unwrap();
        assert_eq!(out, host.step(&sample(0)));
        assert!(matches!(b.sent.pop(), Some(Message::Command(c)) if c.seq == 0));
        // Answered in time: the next tick only asks.
        assert_eq!(svc.tick(1, false, &mut b), None);
        assert_eq!(b.sent.pop(), Some(Message::SampleRequest { tick: 2 }));
        assert_eq!(svc.stats().stale, 0);
        // Unanswered: the tick after holds the output, counted stale, and asks again.
        let held = svc.tick(2, false, &mut b).unwrap();
        assert_eq!(held.u1_v, out.u1_v);
        assert_eq!(b.sent.as_slice(), [Message::SampleRequest { tick: 3 }]);
        assert_eq!((svc.stats().stale, svc.stats().steps), (1, 2));
        // Other modes ignore on_frames (they step at the tick).
        let (mut svc, mut b) = configured(LinkMode::FreeRunning, 0);
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        assert_eq!(svc.on_frames(0, &mut b), None);
        assert!(b.sent.is_empty());
    }

    #[test]
    fn status_frames_come_every_n_periods() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 5);
        for k in 0..20 {
            svc.handle(Ok(Message::Sample(sample(k))), &mut b);
            svc.run_period(&mut b);
        }
        let status: Vec<u32> = b
            .sent
            .iter()
            .filter_map(|m| match m {
                Message::Status(s) => Some(s.last_seq),
                _ => None,
            })
            .collect();
        assert_eq!(status, [4, 9, 14, 19]);
    }

    #[test]
    fn refused_frames_and_wrong_kinds_are_counted_and_nacked() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        svc.handle(Err(FrameError::Crc), &mut b);
        svc.handle(Ok(Message::Nack { bad_frames: 0 }), &mut b);
        assert_eq!(
            b.sent,
            [
                Message::Nack { bad_frames: 1 },
                Message::Nack { bad_frames: 2 }
            ]
        );
        svc.handle(Ok(Message::StatsRequest), &mut b);
        assert!(
            matches!(b.sent.last(), Some(Message::Status(s)) if s.bad_frames == 2 && s.stack_peak_bytes == 42)
        );
        assert_eq!(svc.handle(Ok(Message::Stop), &mut b), Event::Stop);
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        assert_eq!(svc.tick(0, false, &mut b), None, "no steps after Stop");
    }

    #[test]
    fn the_board_s_dropped_frames_travel_in_the_status() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        svc.handle(Ok(Message::StatsRequest), &mut b);
        assert!(matches!(b.sent.last(), Some(Message::Status(s)) if s.tx_dropped == 0));
        b.tx_dropped = 3;
        svc.handle(Ok(Message::StatsRequest), &mut b);
        assert!(matches!(b.sent.last(), Some(Message::Status(s)) if s.tx_dropped == 3));
    }

    #[test]
    fn a_step_over_the_budget_is_an_overrun() {
        let mut svc = Service::new(ControllerMode::Lqg, hello(), 99, 0);
        let mut b = Mock::default();
        svc.handle(Ok(Message::Sample(sample(0))), &mut b);
        svc.run_period(&mut b);
        assert_eq!(svc.stats().overruns, 1);
    }

    fn step_on(svc: &mut Service, b: &mut Mock, k: u32, now_ns: u64) -> ActuatorCommand {
        svc.handle(Ok(Message::Sample(sample(k))), b);
        svc.on_frames(now_ns, b).unwrap()
    }

    #[test]
    fn lockstep_steps_on_arrival_and_a_silent_host_zeroes_the_outputs_after_the_hold() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        let hold = svc.controller().config().guard.hold_limit;
        // Before the first sample: nothing to lose, the outputs are at zero from the start.
        for t in 0..2 * hold {
            assert_eq!(svc.tick(u64::from(t), false, &mut b), None);
        }
        let first = step_on(&mut svc, &mut b, 0, 1_000);
        assert!(first.u1_v != 0.0);
        // The host goes silent: the tick after the hold puts both outputs to zero, once counted.
        let mut zeroed_at = None;
        for t in 1..=3 * hold {
            let now = 1_000 + u64::from(t) * 2_000_000;
            match svc.tick(now, false, &mut b) {
                None => assert!(t <= hold, "tick {t}: outputs still driven"),
                Some(c) => {
                    assert_eq!((c.u1_v, c.u2_n), (0.0, 0.0));
                    assert_eq!(c.status, status::SAFE_HOLD);
                    zeroed_at.get_or_insert(t);
                }
            }
        }
        assert_eq!(zeroed_at, Some(hold + 1));
        let st = *svc.stats();
        assert_eq!(st.host_lost, 1);
        assert_eq!(st.host_lost_after_ns, (hold + 1) * 2_000_000);
        assert_eq!(st.host_lost_after_ticks, hold + 1);
        // The host comes back: its command is applied, and a second silence counts again.
        let back = step_on(&mut svc, &mut b, 1, 500_000_000);
        assert!(back.u1_v != 0.0);
        assert_eq!(svc.tick(500_000_001, false, &mut b), None);
        for t in 0..=hold {
            svc.tick(600_000_000 + u64::from(t), false, &mut b);
        }
        assert_eq!(svc.stats().host_lost, 2);
    }

    #[test]
    fn lockstep_pauses_beyond_the_hold_do_not_change_the_commands() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        let hold = svc.controller().config().guard.hold_limit;
        let mut host = board_controller();
        for k in 0..40 {
            // A pause of 0 to 2.5 holds between samples: the host-silence rule zeroes the
            // outputs now and then, the controller never sees it.
            for t in 0..(k % 6) * hold / 2 {
                svc.tick(u64::from(t), false, &mut b);
            }
            assert_eq!(
                step_on(&mut svc, &mut b, k, 0),
                host.step(&sample(k)),
                "seq {k}"
            );
        }
        assert!(svc.stats().host_lost > 0);
    }

    #[test]
    fn every_mode_counts_a_lost_host_and_a_new_config_forgets_it() {
        for link in [LinkMode::FreeRunning, LinkMode::TargetPaced] {
            let (mut svc, mut b) = configured(link, 0);
            let hold = svc.controller().config().guard.hold_limit;
            svc.handle(Ok(Message::Sample(sample(0))), &mut b);
            svc.tick(0, false, &mut b);
            svc.on_frames(1, &mut b);
            let outs: Vec<_> = (1..=hold + 3)
                .map(|t| svc.tick(u64::from(t) * 2_000_000, false, &mut b))
                .collect();
            let last = outs.last().unwrap().unwrap();
            assert_eq!((last.u1_v, last.u2_n), (0.0, 0.0), "{link:?}");
            assert_eq!(svc.stats().host_lost, 1, "{link:?}");
            let settings = board_settings();
            svc.handle(Ok(config(ControllerMode::Lqg, link, 0, settings)), &mut b);
            assert_eq!(svc.stats().host_lost, 0, "a fresh run's own count");
        }
    }

    #[test]
    fn a_config_above_the_full_scale_is_refused_counted_and_the_limit_in_force_stays() {
        let (mut svc, mut b) = configured(LinkMode::Lockstep, 0);
        let settings = ControllerSettings {
            u1_max_v: 1e30,
            ..board_settings()
        };
        svc.handle(
            Ok(config(
                ControllerMode::Coordinated,
                LinkMode::Lockstep,
                0,
                settings,
            )),
            &mut b,
        );
        assert!(matches!(
            b.sent.pop(),
            Some(Message::ConfigAck { refused: 10, .. })
        ));
        assert_eq!(svc.stats().config_refused, 1);
        assert_eq!(svc.controller().config().u1_max_v, 10.0);
        // The limit binds at the board's full scale: a 10 degree tilt asks for more than 10 V.
        let c = step_on(&mut svc, &mut b, 0, 0);
        let tilt = SensorSample {
            y2_rad: 0.17,
            ..sample(1)
        };
        svc.handle(Ok(Message::Sample(tilt)), &mut b);
        let c2 = svc.on_frames(0, &mut b).unwrap();
        assert!(c.u1_v.abs() <= 10.0 && c2.u1_v.abs() == 10.0, "{c2:?}");
        assert_ne!(c2.status & status::SATURATED, 0);
        // Exactly the full scale is accepted.
        let at = ControllerSettings {
            u1_max_v: 10.0,
            u2_max_n: 1.0,
            ..settings
        };
        svc.handle(
            Ok(config(
                ControllerMode::Coordinated,
                LinkMode::Lockstep,
                0,
                at,
            )),
            &mut b,
        );
        assert!(matches!(
            b.sent.pop(),
            Some(Message::ConfigAck { refused: 0, .. })
        ));
        assert_eq!(svc.stats().config_refused, 1, "a whole-link count");
    }

    #[test]
    fn hello_carries_the_full_scale_and_the_default_config_stays_within_it() {
        let svc = Service::new(ControllerMode::Coordinated, hello(), 1, 0);
        let mut b = Mock::default();
        svc.say_hello(&mut b);
        assert_eq!(b.sent, [Message::Hello(hello())]);
        let c = svc.controller().config();
        assert_eq!((c.u1_max_v, c.u2_max_n), (10.0, 1.0));
        assert_eq!(Config::default().u1_max_v, 1000.0);
    }
}
