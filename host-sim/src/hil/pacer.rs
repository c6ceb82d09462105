//! Real-time pacing on absolute deadlines: release k is due at `t0 + k * period`, never at
//! "previous release + period", so lateness does not accumulate. The schedule is published on a
//! [`ReleaseClock`] for the threads that keep the CPUs awake around the releases.

use crate::realtime::keeper::ReleaseClock;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Sleep only until this long before a deadline, then spin (the scheduler's wake-up slack on
/// Linux is tens of us, more under load).
pub const SPIN_MARGIN: Duration = Duration::from_micros(300);

/// Releases periods at absolute times.
#[derive(Debug)]
pub struct Pacer {
    /// The schedule: the period, and release 0's time once the first release started it.
    clock: Arc<ReleaseClock>,
}

impl Pacer {
    /// A pacer with `period`; the clock starts at the first release.
    pub fn new(period: Duration) -> Self {
        Self {
            clock: Arc::new(ReleaseClock::new(period)),
        }
    }

    /// Where this pacer publishes its schedule (unset until the first release).
    pub fn clock(&self) -> Arc<ReleaseClock> {
        self.clock.clone()
    }

    /// Waits for release `k` (the first call starts the clock); returns the scheduled release
    /// time and the lateness (ns) of the actual release.
    pub fn wait_release(&mut self, k: u32) -> (Instant, f64) {
        let t0 = self.clock.t0().unwrap_or_else(|| {
            let t0 = Instant::now();
            self.clock.publish(t0);
            t0
        });
        let due = t0 + self.clock.period() * k;
        wait_until(due);
        let late = Instant::now().saturating_duration_since(due);
        (due, late.as_nanos() as f64)
    }
}

/// Sleeps, then spins, until `t` (returns at once if `t` has passed).
pub fn wait_until(t: Instant) {
    let now = Instant::now();
    if t > now + SPIN_MARGIN {
        std::thread::sleep(t - now - SPIN_MARGIN);
    }
    while Instant::now() < t {
        core::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn releases_are_absolute() {
        let mut p = Pacer::new(Duration::from_millis(2));
        assert_eq!(p.clock().t0(), None);
        let (r0, _) = p.wait_release(0);
        assert_eq!(p.clock().t0(), Some(r0));
        // Overrun periods 1 and 2. The schedule is absolute: release 3 is 6 ms after release 0
        // however late the caller was; how late the thread then woke is the machine's (the
        // real-time tier's business).
        std::thread::sleep(Duration::from_millis(5));
        let (r3, _) = p.wait_release(3);
        assert_eq!(r3 - r0, Duration::from_millis(6));
        let (r4, _) = p.wait_release(4);
        assert_eq!(r4 - r0, Duration::from_millis(8));
        assert!(Instant::now() >= r4);
        assert_eq!(
            p.clock().t0(),
            Some(r0),
            "published once, at the first release"
        );
    }
}
