//! A rig board's run: a board that reads its own encoders and accelerometer at its tick (the
//! STM32F405's `rig` build, `Hello` board [`board::STM32F405_RIG`]) and steps on them. The
//! host only configures it (free-running, [`super::PilOptions::rig`]) and logs: each period
//! brings the board's reading (a `Sample`) and then its command, which [`record`] pairs by seq.
//! A reading without its command, or a command without its reading (a frame lost on the line),
//! is counted, never guessed; a `Status` frame updates the fault counters the commands are
//! rebuilt with.

use super::link::PilLink;
use crate::sim::link::LinkError;
use fip_shared::frame::{board, Message};
use fip_shared::{ActuatorCommand, FaultCounters, SensorSample};
use std::io::{Read, Write};

/// One period of a rig board: what it read and what it commanded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigPeriod {
    /// The board's reading, in the simulator's units (seq from 0 at the run's first tick,
    /// time on the board's clock).
    pub sample: SensorSample,
    /// The command it computed from the reading (rebuilt from the compact frame).
    pub command: ActuatorCommand,
    /// Instructions (cycles on silicon) of the step.
    pub instructions: u32,
}

/// What the host saw of a rig run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RigCounters {
    /// Periods logged (a reading and its command).
    pub periods: usize,
    /// Readings without their command and commands without their reading.
    pub unpaired: u32,
    /// `Status` frames received.
    pub status_frames: u32,
    /// Frames refused by the host (COBS, CRC, length), from the link's counters.
    pub host_bad_frames: u32,
}

/// Whether `hello_board` is a rig board.
pub fn is_rig(hello_board: u32) -> bool {
    hello_board == board::STM32F405_RIG
}

/// Logs up to `periods` periods of a configured rig board, handing each to `on_period` as it
/// comes; `on_period` returning `false` ends the log early (a signal).
pub fn record<S: Read + Write>(
    link: &mut PilLink<S>,
    periods: usize,
    mut on_period: impl FnMut(&RigPeriod) -> bool,
) -> Result<RigCounters, LinkError> {
    let mut counters = RigCounters::default();
    let mut reading: Option<SensorSample> = None;
    let mut faults = FaultCounters::default();
    let bad_before = link.counters.host_bad_frames;
    while counters.periods < periods {
        match link.recv(0)? {
            Ok(Message::Sample(s)) => {
                if reading.replace(s).is_some() {
                    counters.unpaired += 1;
                }
            }
            Ok(Message::Command(c)) => match reading.take() {
                Some(s) if s.seq == c.seq => {
                    counters.periods += 1;
                    let go_on = on_period(&RigPeriod {
                        sample: s,
                        command: c.to_command(s.t_us, faults),
                        instructions: c.instructions,
                    });
                    if !go_on {
                        break;
                    }
                }
                Some(_) | None => counters.unpaired += 1,
            },
            Ok(Message::Status(st)) => {
                faults = st.faults;
                link.status = st;
                counters.status_frames += 1;
            }
            Ok(other) => {
                return Err(LinkError::Protocol(format!(
                    "a rig board sent {other:?} during its run (expected readings, commands \
                     and status frames)"
                )))
            }
            // Counted in the link's host_bad_frames.
            Err(()) => {}
        }
    }
    counters.host_bad_frames = link.counters.host_bad_frames - bad_before;
    Ok(counters)
}
