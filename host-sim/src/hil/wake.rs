//! How a side waits for the other's frame: busy-poll (spin, then sleep-poll) or iceoryx2
//! events. The choice and its measurements are in the [`crate::hil`] documentation.

use std::time::{Duration, Instant};

/// How a side waits for the other's frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Wake {
    /// Spin on the subscriber (one core per side stays busy), sleep-polling after
    /// [`SPIN_BUDGET`].
    #[default]
    BusyPoll,
    /// Block on an iceoryx2 event the sender notifies after each frame.
    Event,
}

impl Wake {
    /// The name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Wake::BusyPoll => "busy-poll",
            Wake::Event => "event",
        }
    }
}

/// Busy-poll: spin this long on the subscriber, then poll with short sleeps. Half a control
/// period: far longer than any compute step of plant or controller, so a healthy lockstep
/// exchange never gets there; a side that has waited this long waits for a peer that lost its
/// core, or (realtime) for the next period, and spinning on would only keep the core from others.
/// (Measured on the 2-core build machine under load: a 200 us budget gave no better lockstep
/// factor than pure spinning, 10-82x vs 58-87x, and a worse p99.)
pub const SPIN_BUDGET: Duration = Duration::from_millis(1);
/// Busy-poll after [`SPIN_BUDGET`]: sleep between polls (plus the kernel's timer slack, 50 us).
pub const POLL_SLEEP: Duration = Duration::from_micros(20);

/// The idle steps of a busy-poll wait: spin, then sleep-poll (see [`SPIN_BUDGET`]).
#[derive(Debug)]
pub struct Poller {
    start: Instant,
    spins: u32,
    sleeping: bool,
}

impl Poller {
    /// A wait starting now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            spins: 0,
            sleeping: false,
        }
    }

    /// One idle step between two polls; `false` once `until` has passed.
    #[inline]
    pub fn idle(&mut self, until: Instant) -> bool {
        if self.sleeping {
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(POLL_SLEEP);
            return true;
        }
        self.spins = self.spins.wrapping_add(1);
        if self.spins & 31 == 0 {
            let now = Instant::now();
            if now >= until {
                return false;
            }
            self.sleeping = now.duration_since(self.start) >= SPIN_BUDGET;
        }
        core::hint::spin_loop();
        true
    }
}

impl Default for Poller {
    fn default() -> Self {
        Self::new()
    }
}
