//! The messages of the link ([`Message`]), their kind codes and payload lengths, and the
//! dispatch from a message to its kind's payload writer and back.

use super::command::{CommandFrame, COMMAND_LEN};
use super::config::{self, ControllerSettings, LinkMode, CONFIG_ACK_LEN, CONFIG_LEN};
use super::fields::{Reader, Writer};
use super::hello::{Hello, HELLO_LEN};
use super::sample::{self, SAMPLE_COMPACT_LEN, SAMPLE_LEN};
use super::status::{FirmwareStats, STATUS_LEN};
use super::FrameError;
use crate::{ControllerMode, SensorSample};

/// The messages of the link. Host to target: `Config`, `Sample`, `SampleCompact`,
/// `StatsRequest`, `Stop`. Target to host: `Hello`, `ConfigAck`, `Command`, `Status`, `Nack`,
/// `SampleRequest`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Message {
    /// The target is up and listening (sent once at start; bytes sent earlier may be lost).
    Hello(Hello),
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
    /// less: seq and y1..y3. Decodes as [`Message::Sample`]; [`super::SampleCompact::of`] says
    /// when a sample fits. Real time over QEMU's USART costs about 20 us a byte host to target.
    SampleCompact(SensorSample),
    /// [`LinkMode::TargetPaced`]: the target's tick asks for the sample of this instant.
    SampleRequest {
        /// The target's tick count (1 for the first tick after `Config`).
        tick: u32,
    },
}

/// Wire codes of the message kinds.
pub mod kind {
    /// [`super::Message::Config`].
    pub const CONFIG: u8 = 1;
    /// [`super::Message::ConfigAck`].
    pub const CONFIG_ACK: u8 = 2;
    /// [`super::Message::Sample`].
    pub const SAMPLE: u8 = 3;
    /// [`super::Message::Command`].
    pub const COMMAND: u8 = 4;
    /// [`super::Message::StatsRequest`].
    pub const STATS_REQUEST: u8 = 5;
    /// [`super::Message::Status`].
    pub const STATUS: u8 = 6;
    /// [`super::Message::Stop`].
    pub const STOP: u8 = 7;
    /// [`super::Message::Nack`].
    pub const NACK: u8 = 8;
    /// [`super::Message::Hello`].
    pub const HELLO: u8 = 9;
    /// [`super::Message::SampleRequest`].
    pub const SAMPLE_REQUEST: u8 = 10;
    /// [`super::Message::SampleCompact`].
    pub const SAMPLE_COMPACT: u8 = 11;
}

/// The payload length (bytes, without kind and CRC) of kind `kind`.
pub fn payload_len(kind: u8) -> Result<usize, FrameError> {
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

pub(super) fn write_payload(msg: &Message, w: &mut Writer<'_>) {
    match msg {
        Message::Hello(h) => {
            w.u8(kind::HELLO);
            h.write(w);
        }
        Message::Config {
            mode,
            link,
            status_every,
            budget_instructions,
            settings,
        } => {
            w.u8(kind::CONFIG);
            config::write_config(
                w,
                *mode as u32,
                *link as u32,
                *status_every,
                *budget_instructions,
                settings,
            );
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
            sample::write_full(s, w);
        }
        Message::Command(c) => {
            w.u8(kind::COMMAND);
            c.write(w);
        }
        Message::StatsRequest => w.u8(kind::STATS_REQUEST),
        Message::Status(s) => {
            w.u8(kind::STATUS);
            s.write(w);
        }
        Message::Stop => w.u8(kind::STOP),
        Message::Nack { bad_frames } => {
            w.u8(kind::NACK);
            w.u32(*bad_frames);
        }
        Message::SampleCompact(s) => {
            w.u8(kind::SAMPLE_COMPACT);
            sample::write_compact(s, w);
        }
        Message::SampleRequest { tick } => {
            w.u8(kind::SAMPLE_REQUEST);
            w.u32(*tick);
        }
    }
}

pub(super) fn read_payload(kind: u8, r: &mut Reader<'_>) -> Result<Message, FrameError> {
    Ok(match kind {
        kind::HELLO => Message::Hello(Hello::read(r)),
        kind::CONFIG => config::read_config(r)?,
        kind::CONFIG_ACK => config::read_config_ack(r)?,
        kind::SAMPLE => Message::Sample(sample::read_full(r)),
        kind::COMMAND => Message::Command(CommandFrame::read(r)),
        kind::STATS_REQUEST => Message::StatsRequest,
        kind::STATUS => Message::Status(FirmwareStats::read(r)),
        kind::STOP => Message::Stop,
        kind::NACK => Message::Nack {
            bad_frames: r.u32(),
        },
        kind::SAMPLE_REQUEST => Message::SampleRequest { tick: r.u32() },
        kind::SAMPLE_COMPACT => Message::Sample(sample::read_compact(r)),
        k => return Err(FrameError::UnknownKind(k)),
    })
}
