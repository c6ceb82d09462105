//! Statically allocated delay line: the last N values, newest first, in a fixed array.
//!
//! heapless's `HistoryBuf` was the first choice, but its `write` indexes the buffer with a
//! runtime cursor that the compiler cannot prove in range: the thumbv7em release build of
//! `Controller::step` then carried two `panic_bounds_check` calls (found by disassembling the
//! object). Shifting a 3-element array has no panic path and is as cheap for three taps.

/// The last `N` values pushed, newest first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelayLine<T: Copy, const N: usize> {
    taps: [T; N],
}

impl<T: Copy, const N: usize> DelayLine<T, N> {
    /// A line holding `fill` in every tap.
    pub const fn new(fill: T) -> Self {
        Self { taps: [fill; N] }
    }

    /// Refills every tap with `v` (the history at start-up: no fake step).
    pub fn fill(&mut self, v: T) {
        self.taps = [v; N];
    }

    /// Pushes the newest value, dropping the oldest.
    pub fn push(&mut self, v: T) {
        for i in (1..N).rev() {
            self.taps[i] = self.taps[i - 1];
        }
        if let Some(first) = self.taps.first_mut() {
            *first = v;
        }
    }

    /// The taps, newest first: [v(k), v(k-1), ..., v(k-N+1)].
    pub fn newest_first(&self) -> [T; N] {
        self.taps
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
    }
}
