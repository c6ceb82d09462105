//! Order statistics of measured values: the one percentile rule of the project (nearest rank
//! of a sorted list, `round(q (n - 1))`), used by the benchmarks, the rigs' round trips and
//! latencies, and the telemetry's own cost.

/// The value at quantile `q` (0 to 1) of `sorted` (ascending): the nearest rank
/// `round(q (n - 1))`; `None` when empty.
pub fn nearest_rank<T>(sorted: &[T], q: f64) -> Option<&T> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1);
    sorted.get(i)
}

/// Percentiles of a set of timings (ns).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    /// Percentiles of `samples` (sorted here; NaN when empty).
    pub fn of(samples: &mut [f64]) -> Self {
        samples.sort_by(f64::total_cmp);
        let at = |q: f64| nearest_rank(samples, q).copied().unwrap_or(f64::NAN);
        Self {
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: at(1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_of_a_known_list() {
        let v: Vec<u32> = (1..=101).collect();
        assert_eq!(nearest_rank(&v, 0.5), Some(&51));
        assert_eq!(nearest_rank(&v, 0.99), Some(&100));
        assert_eq!(nearest_rank(&v, 1.0), Some(&101));
        assert_eq!(nearest_rank(&v, 0.0), Some(&1));
        assert_eq!(nearest_rank::<u32>(&[], 0.5), None);
        let p = Percentiles::of(&mut [3.0, 1.0, 2.0]);
        assert_eq!((p.p50, p.max), (2.0, 3.0));
        assert!(Percentiles::of(&mut []).p50.is_nan());
    }
}
