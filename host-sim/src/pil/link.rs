//! [`PilLink`]: the [`ControllerLink`] to the image under QEMU, over the link UART's byte stream.
//!
//! The target says `Hello` first (bytes sent before its UART is on would be lost); then
//! `Config`, and in lockstep one `Sample` frame out and the compact `Command` frame back, with a
//! `Status` frame before it when the controller's fault counters changed (and every
//! `status_every` periods). The full [`ActuatorCommand`] is rebuilt from the compact one, the
//! sample's time and the latest status's fault counters, which the command's `faults_total`
//! confirms. A `Nack` (the target refused our frame) or a refused incoming frame makes the host
//! send the sample again; the target answers a repeated seq with its status and last command
//! without stepping, so resending never runs a step twice. A `Command` for an older seq (a
//! duplicate answer) is skipped. Every refusal is counted, and so are the bytes of each period.
//!
//! Real time: [`PilLink::exchange_paced`] (target-paced: the target's `SampleRequest` at its
//! tick, the compact sample back, the command on arrival, timed) and
//! [`PilLink::exchange_until`] (host-paced: the sample at the host's release, the target on its
//! own unsynchronised tick).

use crate::sim::link::{ControllerLink, ControllerSpec, LinkError};
use fip_shared::frame::{
    self, ControllerSettings, Deframer, FirmwareStats, Hello, LinkMode, Message, OutputFullScale,
    MAX_FRAME,
};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use std::io::{ErrorKind, Read, Write};
use std::time::Duration;

/// Times a sample is sent again before the link gives up on it.
pub const MAX_RESENDS: u32 = 4;

/// Counters of the host side of the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames from the target refused by the host (COBS, CRC, length).
    pub host_bad_frames: u32,
    /// `Nack`s received (the target refused a frame).
    pub nacks: u32,
    /// Samples sent again.
    pub resends: u32,
    /// Duplicate or unexpected frames skipped.
    pub skipped: u32,
}

/// Status frames per second of sample time asked from the target (one every 50 periods).
pub const STATUS_EVERY: u32 = 50;

/// The link to the firmware over a byte stream (a `TcpStream` with a read timeout set).
pub struct PilLink<S: Read + Write> {
    stream: S,
    deframer: Deframer,
    rx: [u8; 512],
    rx_len: usize,
    rx_pos: usize,
    /// Instructions of each step, in order (from the command frames).
    pub instructions: Vec<u32>,
    /// Bytes on the line (both directions, framing included) in each exchange, in order.
    pub period_bytes: Vec<u32>,
    /// Host-side counters.
    pub counters: LinkCounters,
    /// The latest status from the target (its fault counters complete the commands).
    pub status: FirmwareStats,
    /// What the target said at start (board, line rate, full scale, reset cause, clock).
    pub hello: Option<Hello>,
    /// The pace asked for at the next `configure`.
    pub link_mode: LinkMode,
    /// What the target was last configured with: mode, settings, step budget asked.
    configured: Option<(ControllerMode, ControllerSettings, u32)>,
    bytes: u32,
    /// Host-paced real time: when the last sample went out.
    sent_at: Option<std::time::Instant>,
    /// Host-paced real time: when the command [`PilLink::exchange_until`] returned arrived,
    /// in seconds after its sample went out (one period when none came in the period).
    pub arrival_s: f64,
}

/// Checks the output limits of `settings` against the board's full scale `fs` (its `Hello`)
/// before anything runs; the error names the limit asked for and the board's figure. The board
/// refuses such a configuration anyway; this says why in the host's words.
pub fn within_full_scale(
    settings: &ControllerSettings,
    fs: &OutputFullScale,
) -> Result<(), String> {
    for (name, option, unit, asked, full) in [
        ("u1", "--u1-max-v", "V", settings.u1_max_v, fs.u1_v),
        ("u2", "--u2-max-n", "N", settings.u2_max_n, fs.u2_n),
    ] {
        // Anything but "at most the full scale": a NaN limit is refused too.
        if !matches!(asked.partial_cmp(&full), Some(o) if o.is_le()) {
            return Err(format!(
                "the {name} limit {asked} {unit} is above the board's full scale of {full} {unit} \
                 (from its Hello): its output stage cannot deliver more, so the controller would \
                 saturate where the board does not; ask for at most {full} {unit} ({option})"
            ));
        }
    }
    Ok(())
}

/// Maps an I/O failure to the link's error.
fn io_error(e: std::io::Error, seq: u32) -> LinkError {
    match e.kind() {
        ErrorKind::WouldBlock | ErrorKind::TimedOut => LinkError::Timeout { seq },
        _ => LinkError::Disconnected(e.to_string()),
    }
}

impl<S: Read + Write> PilLink<S> {
    /// A link over `stream`; `expected_steps` sizes the per-step record up front.
    pub fn new(stream: S, expected_steps: usize) -> Self {
        Self {
            stream,
            deframer: Deframer::new(),
            rx: [0; 512],
            rx_len: 0,
            rx_pos: 0,
            instructions: Vec::with_capacity(expected_steps),
            period_bytes: Vec::with_capacity(expected_steps),
            counters: LinkCounters::default(),
            status: FirmwareStats::default(),
            hello: None,
            link_mode: LinkMode::Lockstep,
            configured: None,
            bytes: 0,
            sent_at: None,
            arrival_s: 0.0,
        }
    }

    /// The underlying stream.
    pub fn stream(&self) -> &S {
        &self.stream
    }

    /// Sends one message.
    pub fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        let mut out = [0u8; MAX_FRAME];
        let n = frame::encode(msg, &mut out);
        self.send_raw(&out[..n])
    }

    /// Sends bytes as they are (already framed).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.bytes = self.bytes.wrapping_add(bytes.len() as u32);
        self.stream
            .write_all(bytes)
            .and_then(|_| self.stream.flush())
            .map_err(|e| LinkError::Disconnected(format!("writing to the link: {e}")))
    }

    /// The next well-formed message; refused frames are counted and returned as `Err(())`.
    pub(crate) fn recv(&mut self, seq: u32) -> Result<Result<Message, ()>, LinkError> {
        loop {
            while self.rx_pos < self.rx_len {
                let b = self.rx[self.rx_pos];
                self.rx_pos += 1;
                self.bytes = self.bytes.wrapping_add(1);
                match self.deframer.push(b) {
                    None => {}
                    Some(Ok(m)) => return Ok(Ok(m)),
                    Some(Err(_)) => {
                        self.counters.host_bad_frames += 1;
                        return Ok(Err(()));
                    }
                }
            }
            let n = self
                .stream
                .read(&mut self.rx)
                .map_err(|e| io_error(e, seq))?;
            if n == 0 {
                return Err(LinkError::Disconnected(
                    "the firmware closed the link (QEMU exited?)".into(),
                ));
            }
            self.rx_len = n;
            self.rx_pos = 0;
        }
    }

    /// Waits for the target's `Hello` (once per link).
    pub fn wait_hello(&mut self) -> Result<Hello, LinkError> {
        if let Some(h) = self.hello {
            return Ok(h);
        }
        loop {
            match self.recv(0)? {
                Ok(Message::Hello(h)) => {
                    self.hello = Some(h);
                    return Ok(h);
                }
                Ok(_) => self.counters.skipped += 1,
                Err(()) => {}
            }
        }
    }

    /// Starts a fresh controller in `mode` with `settings` on the target, paced as
    /// [`PilLink::link_mode`] says, with the budget `budget_instructions` per step (0: the
    /// target's own); returns the budget in force.
    pub fn configure(
        &mut self,
        mode: ControllerMode,
        settings: ControllerSettings,
        budget_instructions: u32,
    ) -> Result<u32, LinkError> {
        let hello = self.wait_hello()?;
        within_full_scale(&settings, &hello.full_scale).map_err(LinkError::Protocol)?;
        self.send_config(mode, settings, budget_instructions)
    }

    /// [`PilLink::configure`] without the host's own check of the limits against the board's
    /// full scale: the settings go to the target as they are (a test shows that the board
    /// refuses what the host would have refused).
    pub fn send_config(
        &mut self,
        mode: ControllerMode,
        settings: ControllerSettings,
        budget_instructions: u32,
    ) -> Result<u32, LinkError> {
        let budget_instructions_asked = budget_instructions;
        self.wait_hello()?;
        for _ in 0..=MAX_RESENDS {
            self.send(&Message::Config {
                mode,
                link: self.link_mode,
                status_every: STATUS_EVERY,
                budget_instructions,
                settings,
            })?;
            loop {
                match self.recv(0)? {
                    Ok(Message::ConfigAck {
                        mode: m,
                        link,
                        budget_instructions,
                        refused,
                    }) if m == mode && link == self.link_mode => {
                        if refused != 0 {
                            let why = fip_firmware::SettingsError::describe(refused)
                                .unwrap_or("a refusal code this host does not know");
                            return Err(LinkError::Protocol(format!(
                                "the target refused the settings (code {refused}: {why}): \
                                 {settings:?}"
                            )));
                        }
                        self.configured = Some((mode, settings, budget_instructions_asked));
                        self.status = FirmwareStats::default();
                        return Ok(budget_instructions);
                    }
                    // Answers (and requests) of a free-running target still in flight.
                    Ok(
                        Message::Command(_) | Message::Status(_) | Message::SampleRequest { .. },
                    ) => self.counters.skipped += 1,
                    Ok(Message::Nack { .. }) => {
                        self.counters.nacks += 1;
                        break;
                    }
                    Ok(other) => {
                        return Err(LinkError::Protocol(format!(
                            "expected the configuration's acknowledgement, got {other:?}"
                        )))
                    }
                    Err(()) => break,
                }
            }
            self.counters.resends += 1;
        }
        Err(LinkError::Protocol(
            "the target refused the configuration".into(),
        ))
    }

    /// The target's whole-run figures (a `Status` on request).
    pub fn stats(&mut self) -> Result<FirmwareStats, LinkError> {
        for _ in 0..=MAX_RESENDS {
            self.send(&Message::StatsRequest)?;
            loop {
                match self.recv(0)? {
                    Ok(Message::Status(s)) => {
                        self.status = s;
                        return Ok(s);
                    }
                    // A free-running target's answers (and a rig board's readings) in flight.
                    Ok(
                        Message::Command { .. }
                        | Message::SampleRequest { .. }
                        | Message::Sample(_),
                    ) => self.counters.skipped += 1,
                    Ok(Message::Nack { .. }) => {
                        self.counters.nacks += 1;
                        break;
                    }
                    Ok(other) => {
                        return Err(LinkError::Protocol(format!(
                            "expected stats, got {other:?}"
                        )))
                    }
                    Err(()) => break,
                }
            }
            self.counters.resends += 1;
        }
        Err(LinkError::Protocol("no stats from the target".into()))
    }

    /// Ends the run: the firmware exits QEMU with success.
    pub fn stop(&mut self) -> Result<(), LinkError> {
        self.send(&Message::Stop)
    }

    /// [`PilLink::stop`], then whatever is still in flight is read and dropped until the target's
    /// side closes the link (QEMU exits) or nothing more comes within the read timeout. A
    /// free-running rig board writes every period, and an emulator whose UART output nobody
    /// reads stalls its CPU before it can take the `Stop`.
    pub fn stop_and_drain(&mut self) -> Result<(), LinkError> {
        self.stop()?;
        loop {
            match self.recv(0) {
                Ok(_) => {}
                Err(LinkError::Disconnected(_) | LinkError::Timeout { .. }) => return Ok(()),
                Err(e) => return Err(e),
            }
        }
    }
}

/// Why PIL refuses a design other than the image's: the target runs the coefficients compiled
/// into it, and the link carries only the runtime settings, not coefficients.
pub const REFUSED_DESIGN: &str = "the Cortex-M4F image runs the coefficients compiled into it \
    (the design of firmware/src/coefficients.rs, the host's own), and the PIL link carries only \
    the runtime settings, not coefficients. To run a controller designed for your plant on the \
    target, bake it into the image: `host-sim design --params FILE --emit \
    firmware/src/coefficients.rs`, rebuild, and pass the image with --firmware ELF (or use \
    `run`/`hil --design-for params`)";

impl<S: Read + Write> ControllerLink for PilLink<S> {
    /// Configures the target with `spec`'s mode and settings (every field of the controller's
    /// `Config` travels in them; nothing is sent when the target already runs them). A spec
    /// with other coefficients than the image's is refused ([`REFUSED_DESIGN`]), and so are
    /// settings the target refuses.
    fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
        let image = crate::design::fingerprint::coefficients_hash(
            &fip_firmware::coefficients::COEFFICIENTS,
        );
        if spec.coefficients_hash() != image {
            return Err(LinkError::Refused(format!(
                "coefficients {:016x} over PIL: {REFUSED_DESIGN}",
                spec.coefficients_hash()
            )));
        }
        let settings = fip_firmware::settings::settings_of(&spec.config);
        match self.configured {
            Some((mode, s, _)) if mode == spec.mode && s == settings => Ok(()),
            // The session lowered the params' limits to the board's full scale (its Hello):
            // the target runs the spec as far as the board can.
            Some((mode, s, _))
                if mode == spec.mode
                    && self.hello.as_ref().is_some_and(|h| {
                        let lowered = ControllerSettings {
                            u1_max_v: settings.u1_max_v.min(h.full_scale.u1_v),
                            u2_max_n: settings.u2_max_n.min(h.full_scale.u2_n),
                            ..settings
                        };
                        s == lowered
                    }) =>
            {
                Ok(())
            }
            other => {
                let budget = other.map_or(0, |(_, _, b)| b);
                PilLink::configure(self, spec.mode, settings, budget).map(|_| ())
            }
        }
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        self.bytes = 0;
        for attempt in 0..=MAX_RESENDS {
            if attempt > 0 {
                self.counters.resends += 1;
            }
            self.send(&Message::Sample(*sample))?;
            loop {
                match self.recv(sample.seq) {
                    Ok(Ok(Message::Status(s))) => self.status = s,
                    Ok(Ok(Message::Command(c))) if c.seq == sample.seq => {
                        if c.faults_total != self.status.faults.total() {
                            // The status of this step was lost (its frame was refused and a
                            // resend is on its way): wait for the repeated status + command.
                            self.counters.skipped += 1;
                            continue;
                        }
                        self.instructions.push(c.instructions);
                        self.period_bytes.push(self.bytes);
                        return Ok(c.to_command(sample.t_us, self.status.faults));
                    }
                    Ok(Ok(Message::Command { .. })) => self.counters.skipped += 1,
                    Ok(Ok(Message::Nack { .. })) => {
                        self.counters.nacks += 1;
                        break;
                    }
                    Ok(Ok(other)) => {
                        return Err(LinkError::Protocol(format!(
                            "expected the command for sample {}, got {other:?}",
                            sample.seq
                        )))
                    }
                    Ok(Err(())) => break,
                    Err(LinkError::Timeout { .. }) if attempt < MAX_RESENDS => break,
                    Err(e) => return Err(e),
                }
            }
        }
        Err(LinkError::Timeout { seq: sample.seq })
    }
}

/// Counters of a real-time PIL run on the host side.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RealtimeCounters {
    /// Periods whose own command arrived before the next release.
    pub on_time: u32,
    /// Periods that applied an older command (the target's tick had not come yet).
    pub held: u32,
    /// Release lateness of the host's pacing above 0.5 ms.
    pub late_releases: u32,
    /// Commands received (on time or late).
    pub answers: u32,
    /// Sum of the times from sending a sample to receiving its command (us).
    pub answer_us_sum: u64,
    /// Longest such time (us).
    pub answer_us_max: u64,
}

impl PilLink<std::net::TcpStream> {
    /// Real time: sends `sample` now and takes the command for it if it arrives before
    /// `deadline`; otherwise returns the newest command received so far (held, counted), or
    /// zero output if none came yet. The target runs free on its own timer.
    pub fn exchange_until(
        &mut self,
        sample: &SensorSample,
        deadline: std::time::Instant,
        rt: &mut RealtimeCounters,
        newest: &mut Option<ActuatorCommand>,
        sent_t_us: &mut std::collections::VecDeque<(u32, u64, std::time::Instant)>,
    ) -> Result<ActuatorCommand, LinkError> {
        self.bytes = 0;
        self.send(&Message::Sample(*sample))?;
        self.sent_at = Some(std::time::Instant::now());
        sent_t_us.push_back((sample.seq, sample.t_us, std::time::Instant::now()));
        while sent_t_us.len() > 64 {
            sent_t_us.pop_front();
        }
        // Non-blocking reads and short sleeps: a socket read timeout is rounded up to the
        // kernel's tick (4 ms here), far coarser than the period.
        self.nonblocking(|link| link.receive_until(sample, deadline, rt, newest, sent_t_us))
    }

    /// Runs `f` with the link's reads non-blocking (a read with nothing waiting is a
    /// [`LinkError::Timeout`]), blocking again afterwards whatever `f` returned.
    fn nonblocking<T>(
        &mut self,
        f: impl FnOnce(&mut Self) -> Result<T, LinkError>,
    ) -> Result<T, LinkError> {
        self.stream
            .set_nonblocking(true)
            .map_err(|e| LinkError::Disconnected(format!("making the link non-blocking: {e}")))?;
        let result = f(self);
        self.stream
            .set_nonblocking(false)
            .map_err(|e| LinkError::Disconnected(format!("making the link blocking again: {e}")))?;
        result
    }

    fn receive_until(
        &mut self,
        sample: &SensorSample,
        deadline: std::time::Instant,
        rt: &mut RealtimeCounters,
        newest: &mut Option<ActuatorCommand>,
        sent_t_us: &mut std::collections::VecDeque<(u32, u64, std::time::Instant)>,
    ) -> Result<ActuatorCommand, LinkError> {
        self.arrival_s = f64::NAN;
        loop {
            if std::time::Instant::now() >= deadline && self.rx_pos >= self.rx_len {
                break;
            }
            match self.recv(sample.seq) {
                Ok(Ok(Message::Status(s))) => self.status = s,
                Ok(Ok(Message::Command(c))) => {
                    let sent = sent_t_us.iter().find(|(seq, _, _)| *seq == c.seq);
                    let t_us = sent.map_or(0, |(_, t, _)| *t);
                    if let Some((_, _, at)) = sent {
                        let us = at.elapsed().as_micros() as u64;
                        rt.answers += 1;
                        rt.answer_us_sum += us;
                        rt.answer_us_max = rt.answer_us_max.max(us);
                    }
                    let cmd = c.to_command(t_us, self.status.faults);
                    self.instructions.push(c.instructions);
                    *newest = Some(cmd);
                    self.arrival_s = self.sent_at.map_or(0.0, |t0| t0.elapsed().as_secs_f64());
                    if c.seq == sample.seq {
                        rt.on_time += 1;
                        self.period_bytes.push(self.bytes);
                        return Ok(cmd);
                    }
                }
                Ok(Ok(Message::Nack { .. })) => self.counters.nacks += 1,
                Ok(Ok(_)) => self.counters.skipped += 1,
                Ok(Err(())) => {}
                Err(LinkError::Timeout { .. }) => std::thread::sleep(Duration::from_micros(50)),
                Err(e) => return Err(e),
            }
        }
        rt.held += 1;
        if self.arrival_s.is_nan() {
            // Nothing came in this period: the plant keeps what it holds.
            self.arrival_s = fip_shared::SAMPLE_PERIOD_S;
        }
        self.period_bytes.push(self.bytes);
        Ok(match newest {
            // The held command keeps the seq of the sample it answered.
            Some(c) => *c,
            None => ActuatorCommand {
                seq: sample.seq,
                t_us: sample.t_us,
                ..Default::default()
            },
        })
    }
}

/// The host's side of a target-paced run ([`LinkMode::TargetPaced`]): the target's tick asks
/// for a sample, the host answers with the plant's sample of that instant, the target steps on
/// arrival and answers. A period runs from one request to the next.
#[derive(Clone, Debug, Default)]
pub struct Paced {
    /// A request received and not answered yet: (its tick, when it arrived).
    pending: Option<(u32, std::time::Instant)>,
    /// (seq, t_us, when its request came) of the samples sent lately, to date their commands.
    sent: std::collections::VecDeque<(u32, u64, std::time::Instant)>,
    /// The newest command received (held when a period brings none).
    newest: Option<ActuatorCommand>,
    /// A late command received while waiting for a request: it acts from the period's start.
    carried: Option<ActuatorCommand>,
    /// Requests answered.
    pub requests: u32,
    /// Requests superseded by a newer one before the host read them (the host was late).
    pub requests_missed: u32,
    /// Periods whose own command arrived before the next request.
    pub on_time: u32,
    /// Periods whose own command did not arrive before the next request (the plant held the
    /// newest command it had).
    pub held: u32,
    /// Commands that arrived in a later period than their sample's.
    pub late_commands: u32,
    /// Per answered period: from the request's arrival (the sampling instant) to the arrival
    /// of its command (us).
    pub latency_us: Vec<u32>,
    /// Per answered period: from sending the sample to the arrival of its command (us).
    pub round_trip_us: Vec<u32>,
    /// Period 0: from its request to its command (us). The plant's clock starts with the
    /// first command (see [`PilLink::exchange_paced`]), so this is not in `latency_us`.
    pub first_command_us: Option<u32>,
    /// Every command received for a sample of this run, on time or late, in order of arrival.
    pub answers: Vec<Answer>,
}

impl Paced {
    /// A fresh run (sized for `periods`).
    pub fn new(periods: usize) -> Self {
        Self {
            latency_us: Vec::with_capacity(periods),
            round_trip_us: Vec::with_capacity(periods),
            answers: Vec::with_capacity(periods),
            ..Self::default()
        }
    }

    fn t_us_of(&self, seq: u32) -> u64 {
        self.sent
            .iter()
            .find(|(s, _, _)| *s == seq)
            .map_or(0, |(_, t, _)| *t)
    }

    /// Records the arrival (`now`) of the command for `seq` with its step cost `step`.
    fn answered(&mut self, seq: u32, step: u32, now: std::time::Instant, late: bool) {
        if let Some((_, _, t_req)) = self.sent.iter().find(|(s, _, _)| *s == seq) {
            let latency_us = (now - *t_req).as_micros().min(u32::MAX as u128) as u32;
            self.answers.push(Answer {
                latency_us,
                step,
                late,
            });
        }
    }
}

/// One command of a target-paced run, as it reached the host: from its period's request (the
/// sampling instant) to its arrival (us), and the step's own cost as the target measured it (the
/// command frame's `instructions`: ns of the emulator's clock on the STM32 image under QEMU
/// without icount, TIM5 at 1 GHz).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Answer {
    /// From the request to the command (us).
    pub latency_us: u32,
    /// The step's cost (the target's meter).
    pub step: u32,
    /// Whether it came after the next request (its period held the command before).
    pub late: bool,
}

impl PilLink<std::net::TcpStream> {
    /// Target-paced real time: waits for the target's request for this period (if it has not
    /// come yet), answers it with `sample`, and takes the command for it, or, if the next
    /// request comes first, the newest command so far (held). Returns the command and when it
    /// reached the host, in seconds after the request (the sampling instant; one period when
    /// this period brought no command). Blocking reads: the host wakes when bytes arrive.
    pub fn exchange_paced(
        &mut self,
        sample: &SensorSample,
        p: &mut Paced,
    ) -> Result<(ActuatorCommand, f64), LinkError> {
        self.exchange_paced_inner(sample, p)
    }

    fn exchange_paced_inner(
        &mut self,
        sample: &SensorSample,
        p: &mut Paced,
    ) -> Result<(ActuatorCommand, f64), LinkError> {
        use std::time::Instant;
        let period_s = fip_shared::SAMPLE_PERIOD_S;
        self.bytes = 0;
        if p.requests == 0 {
            // The first period: requests the target sent while the host configured it are old
            // (its next tick may be due at once): drop them and wait for a fresh one.
            self.drain_waiting()?;
            p.pending = None;
        }
        // Period 0 starts the plant's clock: it waits for its own command, which acts as every
        // later one does (at the fixed actuation instant, `--actuation-us`), whenever it comes.
        // A rig's controller runs before the pendulum is let go; here the target's first step on
        // a fresh controller is the one that can take more than a period (measured: 1 run in 6
        // under load had command 0 miss period 0 and theta's error 1.87x lockstep's).
        let first = p.requests == 0;
        let (_tick, t_req) = match p.pending.take() {
            Some(r) => r,
            None => self.wait_request(sample.seq, p)?,
        };
        // 8 bytes less on the slow direction when the sample is on the period grid.
        self.send(&frame::SampleCompact::of(sample))?;
        let t_sent = Instant::now();
        p.requests += 1;
        p.sent.push_back((sample.seq, sample.t_us, t_req));
        while p.sent.len() > 16 {
            p.sent.pop_front();
        }
        let mut arrived: Option<(ActuatorCommand, Instant)> = p.carried.take().map(|c| (c, t_req));
        loop {
            match self.recv(sample.seq)? {
                Ok(Message::Status(s)) => self.status = s,
                Ok(Message::Command(c)) => {
                    let now = Instant::now();
                    let cmd = c.to_command(p.t_us_of(c.seq), self.status.faults);
                    self.instructions.push(c.instructions);
                    p.answered(c.seq, c.instructions, now, c.seq != sample.seq);
                    p.newest = Some(cmd);
                    arrived = Some((cmd, now));
                    if c.seq == sample.seq {
                        let us =
                            |d: std::time::Duration| d.as_micros().min(u32::MAX as u128) as u32;
                        if first {
                            p.first_command_us = Some(us(now - t_req));
                            break;
                        }
                        p.on_time += 1;
                        p.latency_us.push(us(now - t_req));
                        p.round_trip_us.push(us(now - t_sent));
                        break;
                    }
                    p.late_commands += 1;
                }
                Ok(Message::SampleRequest { tick }) => {
                    // The next period began before this one's command came.
                    if p.pending.replace((tick, Instant::now())).is_some() {
                        p.requests_missed += 1;
                    }
                    if first {
                        continue; // period 0 waits for its command (the clock starts with it)
                    }
                    p.held += 1;
                    break;
                }
                Ok(Message::Nack { .. }) => self.counters.nacks += 1,
                Ok(_) => self.counters.skipped += 1,
                Err(()) => {}
            }
        }
        self.period_bytes.push(self.bytes);
        Ok(match arrived {
            Some((cmd, _)) if first => (cmd, 0.0),
            Some((cmd, at)) => (cmd, (at - t_req).as_secs_f64()),
            None => (
                p.newest.unwrap_or(ActuatorCommand {
                    seq: sample.seq,
                    t_us: sample.t_us,
                    ..Default::default()
                }),
                period_s,
            ),
        })
    }

    /// Reads and drops what has arrived so far (statuses are kept), without waiting.
    fn drain_waiting(&mut self) -> Result<(), LinkError> {
        self.nonblocking(|link| loop {
            match link.recv(0) {
                Ok(Ok(Message::Status(s))) => link.status = s,
                Ok(_) => link.counters.skipped += 1,
                Err(LinkError::Timeout { .. }) => break Ok(()),
                Err(e) => break Err(e),
            }
        })
    }

    /// Waits for the target's next sample request; a newer one already in the buffer
    /// supersedes it (counted missed). Commands arriving meanwhile (late answers) are kept as
    /// the newest.
    fn wait_request(
        &mut self,
        seq: u32,
        p: &mut Paced,
    ) -> Result<(u32, std::time::Instant), LinkError> {
        let mut got: Option<(u32, std::time::Instant)> = None;
        loop {
            if got.is_some() && self.rx_pos >= self.rx_len {
                return Ok(got.unwrap_or((0, std::time::Instant::now())));
            }
            match self.recv(seq)? {
                Ok(Message::SampleRequest { tick }) => {
                    if got.is_some() {
                        p.requests_missed += 1;
                    }
                    got = Some((tick, std::time::Instant::now()));
                }
                Ok(Message::Status(s)) => self.status = s,
                Ok(Message::Command(c)) => {
                    let cmd = c.to_command(p.t_us_of(c.seq), self.status.faults);
                    self.instructions.push(c.instructions);
                    p.answered(c.seq, c.instructions, std::time::Instant::now(), true);
                    p.newest = Some(cmd);
                    p.carried = Some(cmd);
                    p.late_commands += 1;
                }
                Ok(Message::Nack { .. }) => self.counters.nacks += 1,
                Ok(_) => self.counters.skipped += 1,
                Err(()) => {}
            }
        }
    }
}
