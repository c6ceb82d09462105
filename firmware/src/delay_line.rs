//! Statically allocated delay line (heapless `HistoryBuf`, always full): the last N values,
//! newest first, without heap or panics.

use heapless::HistoryBuf;

/// The last `N` values pushed.
#[derive(Clone, Debug)]
pub struct DelayLine<T: Copy, const N: usize> {
    buf: HistoryBuf<T, N>,
    fill: T,
}

impl<T: Copy, const N: usize> DelayLine<T, N> {
    /// A line holding `fill` in every tap.
    pub fn new(fill: T) -> Self {
        Self {
            buf: HistoryBuf::new_with(fill),
            fill,
        }
    }

    /// Refills every tap with `v` (the history at start-up: no fake step).
    pub fn fill(&mut self, v: T) {
        self.buf.clear_with(v);
        self.fill = v;
    }

    /// Pushes the newest value, dropping the oldest.
    pub fn push(&mut self, v: T) {
        self.buf.write(v);
    }

    /// The taps, newest first: [v(k), v(k-1), ..., v(k-N+1)].
    pub fn newest_first(&self) -> [T; N] {
        let mut out = [self.fill; N];
        for (slot, v) in out.iter_mut().rev().zip(self.buf.oldest_ordered()) {
            *slot = *v;
        }
        out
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
