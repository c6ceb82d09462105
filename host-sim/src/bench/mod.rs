//! `host-sim bench --json`: figures from benchmark loops (medians and percentiles, never a
//! single timing). Each part adds its keys to one JSON object.

use std::time::Instant;

pub mod controller;
pub mod limit_cycle;
pub mod link;
pub mod plant;

/// One benchmark part: adds its figures (`quick`: fewer iterations) to the JSON object.
pub type Part = fn(bool, &mut serde_json::Map<String, serde_json::Value>) -> anyhow::Result<()>;

pub use crate::sim::stats::Percentiles;

/// Times `f` `n` times, one call each, after `warmup` untimed calls; returns ns per call.
pub fn time_each(warmup: usize, n: usize, mut f: impl FnMut()) -> Vec<f64> {
    for _ in 0..warmup {
        f();
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = Instant::now();
        f();
        out.push(t0.elapsed().as_nanos() as f64);
    }
    out
}

/// `f` of every job on a pool of `threads` worker threads (at least one), the results in the
/// jobs' order whatever thread ran each.
pub fn on_threads<J: Sync, R: Send>(
    threads: usize,
    jobs: &[J],
    f: impl Fn(&J) -> R + Sync + Send,
) -> anyhow::Result<Vec<R>> {
    use anyhow::Context;
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .context("starting the benchmark's worker threads")?;
    Ok(pool.install(|| jobs.par_iter().map(f).collect()))
}

/// Times `f` in `batches` batches of `per_batch` calls after `warmup` untimed calls; returns ns
/// per call of each batch. For calls of tens of ns, where one clock read per call would be most
/// of what is measured.
pub fn time_batches(
    warmup: usize,
    batches: usize,
    per_batch: usize,
    mut f: impl FnMut(),
) -> Vec<f64> {
    for _ in 0..warmup {
        f();
    }
    let mut out = Vec::with_capacity(batches);
    for _ in 0..batches {
        let t0 = Instant::now();
        for _ in 0..per_batch {
            f();
        }
        out.push(t0.elapsed().as_nanos() as f64 / per_batch as f64);
    }
    out
}
