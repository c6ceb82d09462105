//! Statically allocated delay line: the last N values, newest first, in a `heapless::Deque`
//! kept full (one `pop_back` and one `push_front` per push).
//!
//! heapless 0.9 measured on the target (thumbv7em `firmware` profile, PIL paper runs,
//! instructions per step mean / max, `arm-none-eabi-objdump -d` of the image):
//!
//! | delay line | coordinated | lqg | stack peak | panic calls in `Controller::step` |
//! |---|---|---|---|---|
//! | `HistoryBuf::write` + `oldest_ordered().rev()` | 2,906.7 / 3,028 | 1,488 / 1,492 | 3,436 B | 2 `panic_bounds_check` |
//! | `Deque` (this) | 2,917.4 / 3,036 | 1,473.4 / 1,488 | 2,940 B | none |
//! | shifting a `[T; N]` | 2,901.4 / 3,020 | 1,452 / 1,452 | 2,884 B | none |
//!
//! `HistoryBuf::write` indexes its storage slice with the runtime cursor `write_at`, which the
//! compiler cannot prove in range, so the bounds checks stay; `Deque`'s push/pop/iter use
//! unchecked accesses behind its own invariants and leave no panic path, for 16 (coordinated
//! mean) to 36 (lqg max) instructions a step more than the plain array (the ring position
//! varies, hence mean < max).

use heapless::Deque;

/// The last `N` values pushed, newest first.
#[derive(Clone, Debug)]
pub struct DelayLine<T: Copy + Default, const N: usize> {
    taps: Deque<T, N>,
}

impl<T: Copy + Default, const N: usize> DelayLine<T, N> {
    /// A line holding `fill` in every tap.
    pub fn new(fill: T) -> Self {
        let mut d = Self { taps: Deque::new() };
        d.fill(fill);
        d
    }

    /// Refills every tap with `v` (the history at start-up: no fake step).
    pub fn fill(&mut self, v: T) {
        self.taps.clear();
        while self.taps.push_back(v).is_ok() {}
    }

    /// Pushes the newest value, dropping the oldest.
    pub fn push(&mut self, v: T) {
        let _ = self.taps.pop_back();
        let _ = self.taps.push_front(v);
    }

    /// The taps, newest first: [v(k), v(k-1), ..., v(k-N+1)].
    pub fn newest_first(&self) -> [T; N] {
        // Always full: `unwrap_or_default` only stands in for a tap that cannot be missing
        // (and keeps the panic path out).
        let mut it = self.taps.iter();
        core::array::from_fn(|_| it.next().copied().unwrap_or_default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_last_three_newest_first() {
        let mut d: DelayLine<u32, 3> = DelayLine::new(0);
        assert_eq!(d.newest_first(), [0, 0, 0]);
        d.push(1);
        assert_eq!(d.newest_first(), [1, 0, 0]);
        d.push(2);
        d.push(3);
        d.push(4);
        assert_eq!(d.newest_first(), [4, 3, 2]);
        d.fill(7);
        assert_eq!(d.newest_first(), [7, 7, 7]);
        d.push(8);
        assert_eq!(d.newest_first(), [8, 7, 7]);
        // Around the ring more than once.
        for v in 9..20 {
            d.push(v);
        }
        assert_eq!(d.newest_first(), [19, 18, 17]);
    }
}
