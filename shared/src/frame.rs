//! The PIL link's wire format: one [`Message`] per frame, COBS-encoded, ending in a zero byte.
//!
//! Frame before COBS: `kind (u8) | payload (little-endian fields) | CRC-32 (IEEE, LE, 4 bytes)`.
//! The CRC covers kind and payload. A zero byte never occurs inside an encoded frame, so a
//! receiver that lost bytes resynchronises at the next zero. [`Deframer`] refuses frames that
//! are too long, badly COBS-coded, of the wrong length for their kind, or with a bad CRC; the
//! caller counts the refusals. Floats travel as their IEEE bits, so both sides see the same bits.
//! No allocation: fixed buffers of [`MAX_FRAME`] bytes.

use crate::{ActuatorCommand, ControllerMode, FaultCounters, SensorSample, Telemetry};

/// Longest payload (bytes) of any message, without kind and CRC.
pub const MAX_PAYLOAD: usize = 64;
/// Longest raw frame (kind + payload + CRC) before COBS.
pub const MAX_RAW: usize = 1 + MAX_PAYLOAD + 4;
/// Longest encoded frame on the wire, with COBS overhead and the closing zero.
pub const MAX_FRAME: usize = MAX_RAW + MAX_RAW / 254 + 2;

/// The controller's runtime configuration as the link carries it (mirrors
/// `fip_firmware::Config`; the firmware and the host convert to and from it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ControllerSettings {
    /// |u1| limit (V).
    pub u1_max_v: f32,
    /// |u2| limit (N).
    pub u2_max_n: f32,
    /// Error observer variant: 0 fixed, 1 as printed.
    pub observer: u32,
    /// Input guard: |y1| limit (m).
    pub y1_max_m: f32,
    /// Input guard: |y2| limit (rad).
    pub y2_max_rad: f32,
    /// Input guard: |y3| limit (m/s^2).
    pub y3_max_m_s2: f32,
    /// Input guard: allowed deviation of the sample spacing from the period (us).
    pub time_tolerance_us: u64,
    /// Input guard: refused samples during which the last good command is held.
    pub hold_limit: u32,
    /// Bits from [`settings_flags`].
    pub flags: u32,
}

/// Bits of [`ControllerSettings::flags`].
pub mod settings_flags {
    /// Anti-windup: freeze the adaptation in a period whose command saturates.
    pub const FREEZE_ADAPTATION_ON_SATURATION: u32 = 1 << 0;
    /// The LQG's Kalman filter is propagated with the u1 really applied.
    pub const LQG_SEES_APPLIED_U1: u32 = 1 << 1;
    /// The estimators coast (time update only) over periods without an accepted sample.
    pub const COAST_UNMEASURED: u32 = 1 << 2;
}

/// Who sets the pace of the controller on the target.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LinkMode {
    /// The target computes command k only after sample k (at its next timer tick, or at once on
    /// a board without a control timer); a tick without a new sample does nothing. The host
    /// waits for each command: deterministic, for bit-identical runs and metering.
    #[default]
    Lockstep = 0,
    /// The target's timer sets the pace: each tick steps on the newest sample; a tick without
    /// a new one is counted stale and the controller's input guard sees the last sample again
    /// (and holds, then zeroes, the output).
    FreeRunning = 1,
    /// The target's timer sets the pace and the sampling instant, as on a board that reads its
    /// sensors at the tick: each tick sends [`Message::SampleRequest`]; the host answers with
    /// the plant's sample at that instant, the target steps as soon as it arrives and answers
    /// the command at once. A tick whose request went unanswered is counted stale (the input
    /// guard holds, then zeroes).
    TargetPaced = 2,
}

impl LinkMode {
    /// The mode with that wire code.
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(LinkMode::Lockstep),
            1 => Some(LinkMode::FreeRunning),
            2 => Some(LinkMode::TargetPaced),
            _ => None,
        }
    }
}

/// Boards that answer on the link ([`Message::Hello`]).
pub mod board {
    /// QEMU mps2-an386 (CMSDK UART, no control timer): the instruction-metering image.
    pub const MPS2_AN386: u32 = 1;
    /// STM32F405 (QEMU netduinoplus2, or silicon): RTIC, TIM2 at 500 Hz, USART1.
    pub const STM32F405: u32 = 2;
}

/// The per-period command, as compact as run.csv allows: what the controller computed for the
/// sample `seq` and what the step cost. The host rebuilds the [`ActuatorCommand`] from it with
/// the sample's time and the fault counters of the latest [`Message::Status`]
/// ([`CommandFrame::to_command`]); `faults_total` tells it whether that status is current.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CommandFrame {
    /// Number of the sample this answers.
    pub seq: u32,
    /// Bits from [`crate::status`].
    pub status: u32,
    /// u1 (V).
    pub u1_v: f32,
    /// u2 (N).
    pub u2_n: f32,
    /// Telemetry: x_m (m).
    pub x_ref_m: f32,
    /// Telemetry: theta_m (rad).
    pub theta_ref_rad: f32,
    /// Telemetry: y_m3 (m/s^2).
    pub y3_ref_m_s2: f32,
    /// Telemetry: u_ad1 (V).
    pub u_ad1: f32,
    /// Telemetry: u_ad2 (N).
    pub u_ad2: f32,
    /// Telemetry: ||M-hat||.
    pub norm_m: f32,
    /// Telemetry: ||N-hat||.
    pub norm_n: f32,
    /// Instructions (cycles on silicon) of this step.
    pub instructions: u32,
    /// `FaultCounters::total()` after this step.
    pub faults_total: u32,
}

impl CommandFrame {
    /// The compact form of `c`, measured at `instructions`.
    pub fn of(c: &ActuatorCommand, instructions: u32) -> Self {
        let t = &c.telemetry;
        Self {
            seq: c.seq,
            status: c.status,
            u1_v: c.u1_v,
            u2_n: c.u2_n,
            x_ref_m: t.x_ref_m,
            theta_ref_rad: t.theta_ref_rad,
            y3_ref_m_s2: t.y3_ref_m_s2,
            u_ad1: t.u_ad1,
            u_ad2: t.u_ad2,
            norm_m: t.norm_m,
            norm_n: t.norm_n,
            instructions,
            faults_total: t.faults.total(),
        }
    }

    /// The full command, with the time of the sample it answers and the fault counters of the
    /// status in force (the caller checks `faults.total() == self.faults_total`).
    pub fn to_command(&self, t_us: u64, faults: FaultCounters) -> ActuatorCommand {
        ActuatorCommand {
            seq: self.seq,
            status: self.status,
            t_us,
            u1_v: self.u1_v,
            u2_n: self.u2_n,
            telemetry: Telemetry {
                x_ref_m: self.x_ref_m,
                theta_ref_rad: self.theta_ref_rad,
                y3_ref_m_s2: self.y3_ref_m_s2,
                u_ad1: self.u_ad1,
                u_ad2: self.u_ad2,
                norm_m: self.norm_m,
                norm_n: self.norm_n,
                reserved: 0.0,
                faults,
            },
        }
    }
}

/// The target's figures and the controller's fault counters, sent at a low rate (every
/// `status_every` ticks), whenever the fault counters changed, after a repeated sample and on
/// request: the bulky part of the telemetry, off the per-period frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FirmwareStats {
    /// Sample number of the last step run (the counters below are as after it).
    pub last_seq: u32,
    /// The controller's refused-sample counters.
    pub faults: FaultCounters,
    /// Control timer ticks since the configuration (0 on a board without a control timer).
    pub ticks: u32,
    /// Controller steps run.
    pub steps: u32,
    /// Free-running: ticks that found no new sample.
    pub stale: u32,
    /// Steps over the instruction budget, or still running at the next tick.
    pub overruns: u32,
    /// Frames refused by the target (COBS, length, CRC, kind), or lost for a full queue.
    pub bad_frames: u32,
    /// Samples answered again from the last command (repeated seq), without a new step.
    pub repeats: u32,
    /// Largest instruction count of one step.
    pub max_step_instructions: u32,
    /// Deepest stack use seen (bytes, from the painted stack).
    pub stack_peak_bytes: u32,
    /// Size of the painted stack window (bytes): a peak equal to it means "at least".
    pub stack_painted_bytes: u32,
    /// Time from the first tick to the last on the board's free-running clock (ns; TIM5
    /// under QEMU, whose 1 GHz clock is the virtual time); 0 without a control timer.
    pub tick_span_ns: u64,
}

/// The messages of the link. Host to target: `Config`, `Sample`, `StatsRequest`, `Stop`.
/// Target to host: `Hello`, `ConfigAck`, `Command`, `Status`, `Nack`, `SampleRequest`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Message {
    /// The target is up and listening (sent once at start; bytes sent earlier may be lost).
    Hello {
        /// The board (a code of [`board`]).
        board: u32,
        /// The line rate the target's UART is set to (baud).
        uart_baud: u32,
    },
    /// Start over: a fresh controller in `mode`.
    Config {
        /// The controller configuration to run.
        mode: ControllerMode,
        /// Who sets the pace.
        link: LinkMode,
        /// A status frame every this many ticks (0: only on change and on request).
        status_every: u32,
        /// Instruction budget of one step; 0 keeps the target's own (period times its clock).
        /// A test lowers it to provoke overruns.
        budget_instructions: u32,
        /// The controller's configuration.
        settings: ControllerSettings,
    },
    /// The target's answer to `Config`.
    ConfigAck {
        /// The mode the controller was created in.
        mode: ControllerMode,
        /// The pace in force.
        link: LinkMode,
        /// Instruction budget of one step (period times the stated clock).
        budget_instructions: u32,
        /// 0: the settings were accepted; else why they were refused (the previous ones stay).
        refused: u32,
    },
    /// One sensor sample.
    Sample(SensorSample),
    /// The compact command answering the sample with the same seq.
    Command(CommandFrame),
    /// Ask for [`Message::Status`].
    StatsRequest,
    /// The target's figures and the controller's fault counters.
    Status(FirmwareStats),
    /// End the run (outputs to zero; a test image exits QEMU with success).
    Stop,
    /// The target refused a frame; the host may send it again.
    Nack {
        /// Frames refused by the target so far.
        bad_frames: u32,
    },
    /// A sample on the period grid (`t_us` = `seq` x the period, no other field set) in 8 bytes
    /// less: seq and y1..y3. Decodes as [`Message::Sample`]; [`SampleCompact::of`] says when a
    /// sample fits. Real time over QEMU's USART costs about 20 us a byte host to target.
    SampleCompact(SensorSample),
    /// [`LinkMode::TargetPaced`]: the target's tick asks for the sample of this instant.
    SampleRequest {
        /// The target's tick count (1 for the first tick after `Config`).
        tick: u32,
    },
}

/// Wire codes of the message kinds.
mod kind {
    pub const CONFIG: u8 = 1;
    pub const CONFIG_ACK: u8 = 2;
    pub const SAMPLE: u8 = 3;
    pub const COMMAND: u8 = 4;
    pub const STATS_REQUEST: u8 = 5;
    pub const STATUS: u8 = 6;
    pub const STOP: u8 = 7;
    pub const NACK: u8 = 8;
    pub const HELLO: u8 = 9;
    pub const SAMPLE_REQUEST: u8 = 10;
    pub const SAMPLE_COMPACT: u8 = 11;
}

/// When a sample travels as [`Message::SampleCompact`].
pub struct SampleCompact;

impl SampleCompact {
    /// The sample the compact frame of `s` decodes to.
    pub fn decoded(s: &SensorSample) -> SensorSample {
        SensorSample {
            seq: s.seq,
            t_us: u64::from(s.seq) * crate::SAMPLE_PERIOD_US,
            y1_m: s.y1_m,
            y2_rad: s.y2_rad,
            y3_m_s2: s.y3_m_s2,
            ..SensorSample::default()
        }
    }

    /// The compact message for `s` if it decodes to exactly `s`, else the full
    /// [`Message::Sample`].
    pub fn of(s: &SensorSample) -> Message {
        if same_sample(&Self::decoded(s), s) {
            Message::SampleCompact(*s)
        } else {
            Message::Sample(*s)
        }
    }
}

/// Whether `a` and `b` are bit for bit the same in the fields a sample frame carries (seq,
/// t_us, y1..y3) and equal in all others (the reserved words, and any field added later).
fn same_sample(a: &SensorSample, b: &SensorSample) -> bool {
    let bits = |s: &SensorSample| {
        (
            s.seq,
            s.t_us,
            s.y1_m.to_bits(),
            s.y2_rad.to_bits(),
            s.y3_m_s2.to_bits(),
        )
    };
    let rest = |s: &SensorSample| SensorSample {
        seq: 0,
        t_us: 0,
        y1_m: 0.0,
        y2_rad: 0.0,
        y3_m_s2: 0.0,
        ..*s
    };
    bits(a) == bits(b) && rest(a) == rest(b)
}

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameError {
    /// More bytes than [`MAX_FRAME`] before the closing zero.
    TooLong,
    /// The COBS code bytes do not fit the frame.
    Cobs,
    /// Shorter than kind + CRC.
    TooShort,
    /// The CRC does not match.
    Crc,
    /// A kind code no message has.
    UnknownKind(u8),
    /// The payload's length does not fit the kind.
    Length {
        /// The kind code.
        kind: u8,
        /// The payload length received (bytes).
        len: usize,
    },
    /// A controller mode code no mode has.
    BadMode(u32),
    /// A link mode code no mode has.
    BadLinkMode(u32),
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::TooLong => write!(f, "frame longer than {MAX_FRAME} bytes"),
            FrameError::Cobs => write!(f, "bad COBS coding"),
            FrameError::TooShort => write!(f, "frame shorter than kind and CRC"),
            FrameError::Crc => write!(f, "CRC mismatch"),
            FrameError::UnknownKind(k) => write!(f, "unknown message kind {k}"),
            FrameError::Length { kind, len } => {
                write!(f, "payload of {len} bytes does not fit kind {kind}")
            }
            FrameError::BadMode(m) => write!(f, "unknown controller mode code {m}"),
            FrameError::BadLinkMode(m) => write!(f, "unknown link mode code {m}"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// CRC-32 (IEEE 802.3, reflected, poly 0xEDB88320), a nibble table: 64 bytes of flash.

const CRC_TABLE: [u32; 16] = {
    let mut t = [0u32; 16];
    let mut i = 0;
    while i < 16 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 4 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC-32 (IEEE) of `data`; `crc32(b"123456789") == 0xCBF4_3926`.
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c = CRC_TABLE[((c ^ b as u32) & 0xF) as usize] ^ (c >> 4);
        c = CRC_TABLE[((c ^ (b as u32 >> 4)) & 0xF) as usize] ^ (c >> 4);
    }
    !c
}

// ---------------------------------------------------------------------------------------------
// COBS

/// Stores `v` at `dst[i]` if it is there (callers size `dst` so that it always is; a write
/// past the end is dropped rather than panicking).
fn put(dst: &mut [u8], i: usize, v: u8) {
    if let Some(d) = dst.get_mut(i) {
        *d = v;
    }
}

/// COBS-encodes `src` into `dst` (no closing zero); returns the encoded length. `dst` must hold
/// `src.len() + src.len() / 254 + 1` bytes (bytes beyond it are dropped).
fn cobs_encode(src: &[u8], dst: &mut [u8]) -> usize {
    let mut code_at = 0;
    let mut out = 1;
    let mut code = 1u8;
    for &b in src {
        if b == 0 {
            put(dst, code_at, code);
            code_at = out;
            out += 1;
            code = 1;
        } else {
            put(dst, out, b);
            out += 1;
            code += 1;
            if code == 0xFF {
                put(dst, code_at, code);
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    put(dst, code_at, code);
    out.min(dst.len())
}

/// Decodes COBS in place; returns the decoded length.
fn cobs_decode_in_place(buf: &mut [u8]) -> Result<usize, FrameError> {
    let mut read = 0;
    let mut write = 0;
    while let Some(&c) = buf.get(read) {
        let code = c as usize;
        if code == 0 || read + code > buf.len() {
            return Err(FrameError::Cobs);
        }
        read += 1;
        for _ in 1..code {
            // write < read <= buf.len() always: the decoded text never outruns the encoded.
            let v = buf.get(read).copied().ok_or(FrameError::Cobs)?;
            put(buf, write, v);
            write += 1;
            read += 1;
        }
        if code != 0xFF && read < buf.len() {
            put(buf, write, 0);
            write += 1;
        }
    }
    Ok(write)
}

// ---------------------------------------------------------------------------------------------
// Fields (no panic path: an access past the buffer writes nothing or reads zero; the callers
// size the buffers for the longest message and check the payload length before reading)

struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn bytes<const N: usize>(&mut self, v: [u8; N]) {
        if let Some(d) = self.buf.get_mut(self.pos..self.pos + N) {
            d.copy_from_slice(&v);
        }
        self.pos += N;
    }
    fn u8(&mut self, v: u8) {
        self.bytes([v]);
    }
    fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut b = [0u8; N];
        if let Some(s) = self.buf.get(self.pos..self.pos + N) {
            b.copy_from_slice(s);
        }
        self.pos += N;
        b
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }
    fn f32(&mut self) -> f32 {
        f32::from_bits(self.u32())
    }
    fn mode(&mut self) -> Result<ControllerMode, FrameError> {
        let code = self.u32();
        ControllerMode::from_code(code).ok_or(FrameError::BadMode(code))
    }
    fn link_mode(&mut self) -> Result<LinkMode, FrameError> {
        let code = self.u32();
        LinkMode::from_code(code).ok_or(FrameError::BadLinkMode(code))
    }
}

/// Sample: seq, t_us, y1..y3 and the cart set-point (the record's reserved word does not
/// travel). The set-point goes in every frame, not only on a change: 4 bytes a period (20 us at
/// 2 Mbaud), and a lost frame cannot lose a set-point step or make the target's reference
/// depend on which frames arrived.
const SAMPLE_LEN: usize = 4 + 8 + 4 * 4;
/// Compact sample: seq, y1..y3 (t_us = seq x the period, no set-point: see
/// [`SampleCompact::of`]).
const SAMPLE_COMPACT_LEN: usize = 4 + 3 * 4;
const CONFIG_LEN: usize = 4 * 4 + 10 * 4;
const CONFIG_ACK_LEN: usize = 4 * 4;
const COMMAND_LEN: usize = 13 * 4;
const STATUS_LEN: usize = 14 * 4 + 8;
const HELLO_LEN: usize = 8;

fn payload_len(kind: u8) -> Result<usize, FrameError> {
    Ok(match kind {
        kind::CONFIG => CONFIG_LEN,
        kind::CONFIG_ACK => CONFIG_ACK_LEN,
        kind::SAMPLE => SAMPLE_LEN,
        kind::COMMAND => COMMAND_LEN,
        kind::STATS_REQUEST | kind::STOP => 0,
        kind::STATUS => STATUS_LEN,
        kind::NACK | kind::SAMPLE_REQUEST => 4,
        kind::SAMPLE_COMPACT => SAMPLE_COMPACT_LEN,
        kind::HELLO => HELLO_LEN,
        k => return Err(FrameError::UnknownKind(k)),
    })
}

/// Bytes of `msg` on the wire, framing included (kind, CRC, COBS, closing zero).
pub fn wire_len(msg: &Message) -> usize {
    let mut out = [0u8; MAX_FRAME];
    encode(msg, &mut out)
}

fn write_payload(msg: &Message, w: &mut Writer<'_>) {
    match msg {
        Message::Hello { board, uart_baud } => {
            w.u8(kind::HELLO);
            w.u32(*board);
            w.u32(*uart_baud);
        }
        Message::Config {
            mode,
            link,
            status_every,
            budget_instructions,
            settings: c,
        } => {
            w.u8(kind::CONFIG);
            w.u32(*mode as u32);
            w.u32(*link as u32);
            w.u32(*status_every);
            w.u32(*budget_instructions);
            w.f32(c.u1_max_v);
            w.f32(c.u2_max_n);
            w.u32(c.observer);
            w.f32(c.y1_max_m);
            w.f32(c.y2_max_rad);
            w.f32(c.y3_max_m_s2);
            w.u64(c.time_tolerance_us);
            w.u32(c.hold_limit);
            w.u32(c.flags);
        }
        Message::ConfigAck {
            mode,
            link,
            budget_instructions,
            refused,
        } => {
            w.u8(kind::CONFIG_ACK);
            w.u32(*mode as u32);
            w.u32(*link as u32);
            w.u32(*budget_instructions);
            w.u32(*refused);
        }
        Message::Sample(s) => {
            w.u8(kind::SAMPLE);
            w.u32(s.seq);
            w.u64(s.t_us);
            w.f32(s.y1_m);
            w.f32(s.y2_rad);
            w.f32(s.y3_m_s2);
            w.f32(s.cart_setpoint_m);
        }
        Message::Command(c) => {
            w.u8(kind::COMMAND);
            w.u32(c.seq);
            w.u32(c.status);
            for v in [
                c.u1_v,
                c.u2_n,
                c.x_ref_m,
                c.theta_ref_rad,
                c.y3_ref_m_s2,
                c.u_ad1,
                c.u_ad2,
                c.norm_m,
                c.norm_n,
            ] {
                w.f32(v);
            }
            w.u32(c.instructions);
            w.u32(c.faults_total);
        }
        Message::StatsRequest => w.u8(kind::STATS_REQUEST),
        Message::Status(s) => {
            w.u8(kind::STATUS);
            let f = &s.faults;
            for v in [
                s.last_seq,
                f.non_finite,
                f.out_of_range,
                f.time_jump,
                f.time_repeat,
                s.ticks,
                s.steps,
                s.stale,
                s.overruns,
                s.bad_frames,
                s.repeats,
                s.max_step_instructions,
                s.stack_peak_bytes,
                s.stack_painted_bytes,
            ] {
                w.u32(v);
            }
            w.u64(s.tick_span_ns);
        }
        Message::Stop => w.u8(kind::STOP),
        Message::Nack { bad_frames } => {
            w.u8(kind::NACK);
            w.u32(*bad_frames);
        }
        Message::SampleCompact(s) => {
            w.u8(kind::SAMPLE_COMPACT);
            w.u32(s.seq);
            w.f32(s.y1_m);
            w.f32(s.y2_rad);
            w.f32(s.y3_m_s2);
        }
        Message::SampleRequest { tick } => {
            w.u8(kind::SAMPLE_REQUEST);
            w.u32(*tick);
        }
    }
}

fn read_payload(kind: u8, r: &mut Reader<'_>) -> Result<Message, FrameError> {
    Ok(match kind {
        kind::HELLO => Message::Hello {
            board: r.u32(),
            uart_baud: r.u32(),
        },
        kind::CONFIG => Message::Config {
            mode: r.mode()?,
            link: r.link_mode()?,
            status_every: r.u32(),
            budget_instructions: r.u32(),
            settings: ControllerSettings {
                u1_max_v: r.f32(),
                u2_max_n: r.f32(),
                observer: r.u32(),
                y1_max_m: r.f32(),
                y2_max_rad: r.f32(),
                y3_max_m_s2: r.f32(),
                time_tolerance_us: r.u64(),
                hold_limit: r.u32(),
                flags: r.u32(),
            },
        },
        kind::CONFIG_ACK => Message::ConfigAck {
            mode: r.mode()?,
            link: r.link_mode()?,
            budget_instructions: r.u32(),
            refused: r.u32(),
        },
        kind::SAMPLE => Message::Sample(SensorSample {
            seq: r.u32(),
            reserved: 0,
            t_us: r.u64(),
            y1_m: r.f32(),
            y2_rad: r.f32(),
            y3_m_s2: r.f32(),
            cart_setpoint_m: r.f32(),
        }),
        kind::COMMAND => Message::Command(CommandFrame {
            seq: r.u32(),
            status: r.u32(),
            u1_v: r.f32(),
            u2_n: r.f32(),
            x_ref_m: r.f32(),
            theta_ref_rad: r.f32(),
            y3_ref_m_s2: r.f32(),
            u_ad1: r.f32(),
            u_ad2: r.f32(),
            norm_m: r.f32(),
            norm_n: r.f32(),
            instructions: r.u32(),
            faults_total: r.u32(),
        }),
        kind::STATS_REQUEST => Message::StatsRequest,
        kind::STATUS => Message::Status(FirmwareStats {
            last_seq: r.u32(),
            faults: FaultCounters {
                non_finite: r.u32(),
                out_of_range: r.u32(),
                time_jump: r.u32(),
                time_repeat: r.u32(),
            },
            ticks: r.u32(),
            steps: r.u32(),
            stale: r.u32(),
            overruns: r.u32(),
            bad_frames: r.u32(),
            repeats: r.u32(),
            max_step_instructions: r.u32(),
            stack_peak_bytes: r.u32(),
            stack_painted_bytes: r.u32(),
            tick_span_ns: r.u64(),
        }),
        kind::STOP => Message::Stop,
        kind::NACK => Message::Nack {
            bad_frames: r.u32(),
        },
        kind::SAMPLE_REQUEST => Message::SampleRequest { tick: r.u32() },
        kind::SAMPLE_COMPACT => {
            let seq = r.u32();
            Message::Sample(SampleCompact::decoded(&SensorSample {
                seq,
                y1_m: r.f32(),
                y2_rad: r.f32(),
                y3_m_s2: r.f32(),
                ..SensorSample::default()
            }))
        }
        k => return Err(FrameError::UnknownKind(k)),
    })
}

/// Encodes `msg` as one frame (COBS, closing zero included) into `out`; returns its length.
pub fn encode(msg: &Message, out: &mut [u8; MAX_FRAME]) -> usize {
    let mut raw = [0u8; MAX_RAW];
    let mut w = Writer {
        buf: &mut raw,
        pos: 0,
    };
    write_payload(msg, &mut w);
    let n = w.pos.min(MAX_RAW - 4);
    let crc = crc32(raw.get(..n).unwrap_or(&[]));
    w = Writer {
        buf: &mut raw,
        pos: n,
    };
    w.u32(crc);
    let len = cobs_encode(raw.get(..n + 4).unwrap_or(&[]), &mut out[..MAX_FRAME - 1]);
    put(out, len, 0);
    len + 1
}

/// Decodes one frame's bytes (without the closing zero), checking COBS, CRC and length. The
/// bytes are decoded in place.
pub fn decode(frame: &mut [u8]) -> Result<Message, FrameError> {
    if frame.len() > MAX_FRAME - 1 {
        return Err(FrameError::TooLong);
    }
    let n = cobs_decode_in_place(frame)?;
    let decoded = frame.get(..n).ok_or(FrameError::Cobs)?;
    let Some((&kind, rest)) = decoded.split_first() else {
        return Err(FrameError::TooShort);
    };
    if rest.len() < 4 {
        return Err(FrameError::TooShort);
    }
    let (payload, crc_bytes) = rest.split_at(rest.len() - 4);
    let mut c = [0u8; 4];
    c.copy_from_slice(crc_bytes);
    let body = decoded.get(..n - 4).unwrap_or(&[]);
    if crc32(body) != u32::from_le_bytes(c) {
        return Err(FrameError::Crc);
    }
    let len = payload.len();
    if payload_len(kind)? != len {
        return Err(FrameError::Length { kind, len });
    }
    read_payload(
        kind,
        &mut Reader {
            buf: payload,
            pos: 0,
        },
    )
}

/// Collects bytes into frames: feed every received byte to [`Deframer::push`].
#[derive(Clone, Debug)]
pub struct Deframer {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflow: bool,
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new()
    }
}

impl Deframer {
    /// An empty deframer.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            overflow: false,
        }
    }

    /// Takes one byte; at a frame's closing zero returns the decoded message or why the frame
    /// was refused. Zeros with nothing before them (idle line) return `None`.
    pub fn push(&mut self, byte: u8) -> Option<Result<Message, FrameError>> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.overflow = true,
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(FrameError::TooLong));
        }
        if len == 0 {
            return None;
        }
        Some(decode(self.buf.get_mut(..len).unwrap_or(&mut [])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u32) -> SensorSample {
        SensorSample {
            seq,
            reserved: 0,
            t_us: seq as u64 * 2000 + (1 << 40),
            y1_m: -0.125,
            y2_rad: f32::from_bits(0x3DCC_CCCD),
            y3_m_s2: f32::MIN_POSITIVE,
            cart_setpoint_m: 0.25,
        }
    }

    fn command() -> ActuatorCommand {
        let mut c = ActuatorCommand {
            seq: 7,
            status: 3,
            t_us: 14_000,
            u1_v: 1.5,
            u2_n: -0.0,
            ..Default::default()
        };
        c.telemetry.norm_m = 2.5;
        c.telemetry.faults.time_jump = 9;
        c
    }

    fn all_messages() -> [Message; 10] {
        [
            Message::Hello {
                board: board::STM32F405,
                uart_baud: 2_000_000,
            },
            Message::Config {
                mode: ControllerMode::Integral,
                link: LinkMode::FreeRunning,
                status_every: 50,
                budget_instructions: 0,
                settings: ControllerSettings {
                    u1_max_v: 10.0,
                    u2_max_n: 2.5,
                    observer: 1,
                    y1_max_m: 1.0,
                    y2_max_rad: 1.6,
                    y3_max_m_s2: 5000.0,
                    time_tolerance_us: 500,
                    hold_limit: 3,
                    flags: 0b10,
                },
            },
            Message::ConfigAck {
                mode: ControllerMode::Lqg,
                link: LinkMode::Lockstep,
                budget_instructions: 336_000,
                refused: 2,
            },
            Message::Sample(sample(0)),
            Message::Command(CommandFrame::of(&command(), 1234)),
            Message::StatsRequest,
            Message::Status(FirmwareStats {
                last_seq: 9,
                faults: FaultCounters {
                    non_finite: 1,
                    out_of_range: 2,
                    time_jump: 3,
                    time_repeat: 4,
                },
                ticks: 10,
                steps: 1,
                stale: 11,
                overruns: 3,
                bad_frames: 2,
                repeats: 7,
                max_step_instructions: 4,
                stack_peak_bytes: 5,
                stack_painted_bytes: 6,
                tick_span_ns: 1 << 40,
            }),
            Message::Stop,
            Message::Nack { bad_frames: 0 },
            Message::SampleRequest { tick: 0x0102_0304 },
        ]
    }

    #[test]
    fn a_compact_sample_decodes_to_the_sample_and_others_go_in_full() {
        let mut out = [0u8; MAX_FRAME];
        let s = SensorSample {
            seq: 7,
            t_us: 7 * crate::SAMPLE_PERIOD_US,
            y1_m: 0.25,
            y2_rad: -0.0,
            y3_m_s2: f32::from_bits(0x7fc0_0001),
            ..Default::default()
        };
        let m = SampleCompact::of(&s);
        assert!(matches!(m, Message::SampleCompact(_)));
        let n = encode(&m, &mut out);
        assert_eq!((n, wire_len(&Message::Sample(s))), (23, 35));
        match feed(&mut Deframer::new(), &out[..n]) {
            Some(Ok(Message::Sample(d))) => {
                assert_eq!((d.seq, d.t_us), (s.seq, s.t_us));
                assert_eq!(d.y2_rad.to_bits(), s.y2_rad.to_bits());
                assert_eq!(d.y3_m_s2.to_bits(), s.y3_m_s2.to_bits());
            }
            other => panic!("{other:?}"),
        }
        // Off the period grid, or a field the compact frame does not carry: the full frame.
        let off = SensorSample { t_us: 1, ..s };
        assert!(matches!(SampleCompact::of(&off), Message::Sample(_)));
        let extra = SensorSample { reserved: 1, ..s };
        assert!(matches!(SampleCompact::of(&extra), Message::Sample(_)));
        let setpoint = SensorSample {
            cart_setpoint_m: 0.1,
            ..s
        };
        assert!(matches!(SampleCompact::of(&setpoint), Message::Sample(_)));
    }

    fn feed(d: &mut Deframer, bytes: &[u8]) -> Option<Result<Message, FrameError>> {
        let mut last = None;
        for &b in bytes {
            if let Some(r) = d.push(b) {
                last = Some(r);
            }
        }
        last
    }

    #[test]
    fn crc_matches_the_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn every_message_round_trips_bit_exactly() {
        let mut d = Deframer::new();
        for m in all_messages() {
            let mut out = [0u8; MAX_FRAME];
            let n = encode(&m, &mut out);
            assert_eq!(out[n - 1], 0);
            assert!(out[..n - 1].iter().all(|&b| b != 0));
            assert_eq!(feed(&mut d, &out[..n]), Some(Ok(m)));
        }
        // -0.0 keeps its sign bit.
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&all_messages()[4], &mut out);
        match feed(&mut d, &out[..n]) {
            Some(Ok(Message::Command(c))) => assert_eq!(c.u2_n.to_bits(), 0x8000_0000),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn cobs_handles_long_runs_without_zeros() {
        let src: [u8; 600] = core::array::from_fn(|i| (i % 255) as u8 + 1);
        let mut enc = [0u8; 610];
        let n = cobs_encode(&src, &mut enc);
        assert!(enc[..n].iter().all(|&b| b != 0));
        let m = cobs_decode_in_place(&mut enc[..n]).unwrap();
        assert_eq!(&enc[..m], &src[..]);
    }

    #[test]
    fn every_single_byte_corruption_is_refused() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&Message::Sample(sample(3)), &mut out);
        for i in 0..n - 1 {
            for flip in [0x01u8, 0x80, 0xFF] {
                let mut bad = out;
                bad[i] ^= flip;
                if bad[i] == 0 {
                    continue; // a zero splits the frame: covered below
                }
                let mut d = Deframer::new();
                let r = feed(&mut d, &bad[..n]);
                assert!(matches!(r, Some(Err(_))), "byte {i} ^ {flip:#x}: {r:?}");
            }
        }
    }

    #[test]
    fn a_broken_frame_does_not_hide_the_next_one() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&Message::Sample(sample(5)), &mut out);
        let mut d = Deframer::new();
        // Truncated frame (a lost tail), then line noise with a zero inside, then a good frame.
        let mut r = feed(&mut d, &out[..n / 2]);
        assert_eq!(r, None);
        r = feed(&mut d, &[0x00]);
        assert!(matches!(r, Some(Err(_))));
        r = feed(&mut d, &[0x55, 0x02, 0x00, 0x00, 0x00]);
        assert!(matches!(r, Some(Err(_))));
        assert_eq!(
            feed(&mut d, &out[..n]),
            Some(Ok(Message::Sample(sample(5))))
        );
    }

    #[test]
    fn overlong_garbage_is_refused_and_forgotten() {
        let mut d = Deframer::new();
        let garbage = [0xA5u8; 3 * MAX_FRAME];
        assert_eq!(feed(&mut d, &garbage), None);
        assert_eq!(d.push(0), Some(Err(FrameError::TooLong)));
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&Message::Stop, &mut out);
        assert_eq!(feed(&mut d, &out[..n]), Some(Ok(Message::Stop)));
    }

    #[test]
    fn wrong_length_kind_and_mode_are_refused() {
        // A well-formed frame (good CRC) with a payload too short for its kind.
        let mut raw = [kind::SAMPLE, 1, 2, 3, 0, 0, 0, 0];
        let crc = crc32(&raw[..4]);
        raw[4..].copy_from_slice(&crc.to_le_bytes());
        let mut enc = [0u8; 16];
        let n = cobs_encode(&raw, &mut enc);
        assert_eq!(
            decode(&mut enc[..n]),
            Err(FrameError::Length {
                kind: kind::SAMPLE,
                len: 3
            })
        );
        let mut raw = [99u8, 0, 0, 0, 0];
        let crc = crc32(&raw[..1]);
        raw[1..].copy_from_slice(&crc.to_le_bytes());
        let n = cobs_encode(&raw, &mut enc);
        assert_eq!(decode(&mut enc[..n]), Err(FrameError::UnknownKind(99)));
        let mut raw = [0u8; 1 + CONFIG_LEN + 4];
        raw[0] = kind::CONFIG;
        raw[1] = 9;
        let crc = crc32(&raw[..1 + CONFIG_LEN]);
        raw[1 + CONFIG_LEN..].copy_from_slice(&crc.to_le_bytes());
        let mut enc = [0u8; 64];
        let n = cobs_encode(&raw, &mut enc);
        assert_eq!(decode(&mut enc[..n]), Err(FrameError::BadMode(9)));
    }

    #[test]
    fn the_longest_message_fits() {
        for len in [
            SAMPLE_LEN,
            CONFIG_LEN,
            CONFIG_ACK_LEN,
            COMMAND_LEN,
            STATUS_LEN,
            HELLO_LEN,
        ] {
            assert!(len <= MAX_PAYLOAD);
        }
        assert_eq!(STATUS_LEN, MAX_PAYLOAD);
    }

    #[test]
    fn the_compact_command_rebuilds_the_full_one() {
        let c = command();
        let f = CommandFrame::of(&c, 77);
        assert_eq!(f.faults_total, 9);
        assert_eq!(f.to_command(c.t_us, c.telemetry.faults), c);
    }

    /// The per-period bytes of a real line: sample + command every period, plus a status
    /// frame in the worst period; at 2 Mbaud (10 bits a byte) within half a 2 ms period.
    #[test]
    fn a_period_fits_half_a_period_at_2_mbaud() {
        let msgs = all_messages();
        let sample = wire_len(&msgs[3]);
        let command = wire_len(&msgs[4]);
        let status = wire_len(&msgs[6]);
        assert_eq!((sample, command, status), (35, 59, 71));
        let worst = (sample + command + status) as f64;
        assert!(worst * 10.0 / 2.0e6 <= 0.001, "{worst} B");
        // ...while 115,200 baud would not carry even the steady-state pair.
        assert!((sample + command) as f64 * 10.0 / 115_200.0 > 0.002);
    }
}
