//! The `Status` kind: the target's figures and the controller's fault counters
//! ([`FirmwareStats`]), sent at a low rate, whenever the fault counters changed, after a
//! repeated sample and on request: the bulky part of the telemetry, off the per-period frame.

use super::fields::{Reader, Writer};
use crate::FaultCounters;

/// The target's figures and the controller's fault counters.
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
    /// Times the host went silent: a run of control ticks without a new sample longer than the
    /// hold limit, which put both outputs to zero (in every link mode).
    pub host_lost: u32,
    /// The last host loss: from the last step on a sample to the tick that zeroed the outputs,
    /// on the board's free-running clock (ns).
    pub host_lost_after_ns: u32,
    /// The last host loss: control ticks from the last step on a sample to the one that zeroed
    /// the outputs (hold limit + 1 by the rule).
    pub host_lost_after_ticks: u32,
    /// Configurations refused (a bad setting, or a limit above the board's full scale); a
    /// whole-link count like `bad_frames`.
    pub config_refused: u32,
    /// Frames the board could not send since it started (one that did not fit its transmit
    /// buffer, or each frame of a buffer still going out); a whole-link count like
    /// `bad_frames`; 0 on a board that writes each byte as it goes.
    pub tx_dropped: u32,
    /// Time from the first tick to the last on the board's free-running clock (ns; TIM5
    /// under QEMU, whose 1 GHz clock is the virtual time); 0 without a control timer.
    pub tick_span_ns: u64,
}

/// Status: 19 u32 and the tick span (u64).
pub(super) const STATUS_LEN: usize = 19 * 4 + 8;

impl FirmwareStats {
    pub(super) fn write(&self, w: &mut Writer<'_>) {
        let f = &self.faults;
        for v in [
            self.last_seq,
            f.non_finite,
            f.out_of_range,
            f.time_jump,
            f.time_repeat,
            self.ticks,
            self.steps,
            self.stale,
            self.overruns,
            self.bad_frames,
            self.repeats,
            self.max_step_instructions,
            self.stack_peak_bytes,
            self.stack_painted_bytes,
            self.host_lost,
            self.host_lost_after_ns,
            self.host_lost_after_ticks,
            self.config_refused,
            self.tx_dropped,
        ] {
            w.u32(v);
        }
        w.u64(self.tick_span_ns);
    }

    pub(super) fn read(r: &mut Reader<'_>) -> Self {
        Self {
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
            host_lost: r.u32(),
            host_lost_after_ns: r.u32(),
            host_lost_after_ticks: r.u32(),
            config_refused: r.u32(),
            tx_dropped: r.u32(),
            tick_span_ns: r.u64(),
        }
    }
}
