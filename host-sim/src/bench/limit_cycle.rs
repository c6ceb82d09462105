//! The LQG-only limit cycle as an ensemble: the rigid-model LQG alone on the flexible plant,
//! encoders unquantised, from [`STARTS`] tilts 10 deg + k x 0.001 deg, 10 s each; over 5-10 s
//! the rms tip deflection about its mean (the amplitude) and the frequency of its upward
//! crossings of that mean, with their mean, standard deviation and standard error over the
//! starts ([`spread`]). The cycle moves with its start by more than any integrator error worth
//! judging (the converged plant's amplitude has a standard deviation of 1.7 % over the starts,
//! its frequency 3.9 %: docs/performance.md), so an integrator is judged on the ensemble mean:
//! [`compare`] puts the difference of two means in standard errors.

use crate::params::Integrator;
use crate::plant::PlantKind;
use crate::report::csv::Row;
use crate::sim::closed_loop::{self, Scenario};
use crate::Params;
use fip_shared::ControllerMode;
use serde_json::{json, Value};

/// Starts of the ensemble.
pub const STARTS: u32 = 16;

/// The first start's tilt (deg); the others are [`STEP_DEG`] apart.
pub const FIRST_DEG: f64 = 10.0;

/// The tilt between two starts (deg).
pub const STEP_DEG: f64 = 0.001;

/// The part of each run the cycle is measured over (s, to the end at 10 s).
pub const FROM_S: f64 = 5.0;

/// Mean, standard deviation (n - 1), standard error and range of a sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub sd: f64,
    /// Standard error of the mean.
    pub se: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Stats {
    /// Of `v` (at least 2 values, else `None`).
    pub fn of(v: &[f64]) -> Option<Self> {
        if v.len() < 2 {
            return None;
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(Self {
            mean,
            sd,
            se: sd / n.sqrt(),
            min,
            max,
        })
    }

    fn json(&self) -> Value {
        json!({ "mean": self.mean, "sd": self.sd, "se": self.se, "min": self.min, "max": self.max })
    }
}

/// The ensemble of one integrator.
#[derive(Clone, Debug, PartialEq)]
pub struct Spread {
    /// The rms tip deflection about its mean (mm).
    pub amplitude_mm: Stats,
    /// The upward-crossing frequency (Hz).
    pub frequency_hz: Stats,
    /// Runs that showed a cycle over [`FROM_S`]-10 s (of [`STARTS`]).
    pub runs: usize,
}

impl Spread {
    /// summary JSON.
    pub fn json(&self) -> Value {
        json!({
            "amplitude_mm": self.amplitude_mm.json(),
            "frequency_hz": self.frequency_hz.json(),
            "runs": self.runs,
        })
    }
}

/// Over the rows from `from_s` on: the rms tip deflection about its mean (m) and the frequency
/// of its upward crossings of that mean (Hz); `None` without two crossings.
pub fn cycle(rows: &[Row], from_s: f64) -> Option<(f64, f64)> {
    let tail: Vec<&Row> = rows.iter().filter(|r| r.t_s >= from_s).collect();
    let n = tail.len() as f64;
    let mean = tail.iter().map(|r| r.tip_w_m).sum::<f64>() / n;
    let rms = (tail.iter().map(|r| (r.tip_w_m - mean).powi(2)).sum::<f64>() / n).sqrt();
    let ups: Vec<f64> = tail
        .windows(2)
        .filter_map(|w| {
            let (a, b) = (w[0].tip_w_m - mean, w[1].tip_w_m - mean);
            (a < 0.0 && b >= 0.0).then(|| w[0].t_s + (w[1].t_s - w[0].t_s) * (-a) / (b - a))
        })
        .collect();
    match (ups.first(), ups.last()) {
        (Some(f), Some(l)) if l > f && rms.is_finite() => {
            Some((rms, (ups.len() - 1) as f64 / (l - f)))
        }
        _ => None,
    }
}

/// The ensemble of `integrator` on the nominal plant of `params` (encoders unquantised), the
/// starts run on `threads` threads ([`super::on_threads`]); `on_run` is called after each run
/// (progress).
pub fn spread(
    params: &Params,
    integrator: &Integrator,
    threads: usize,
    on_run: &(dyn Fn() + Sync),
) -> anyhow::Result<Spread> {
    let mut p = params.clone();
    p.sensors.quantize = false;
    p.integrator = integrator.clone();
    let starts: Vec<u32> = (0..STARTS).collect();
    let runs = super::on_threads(threads, &starts, |&k| {
        let scn = Scenario {
            mode: ControllerMode::Lqg,
            plant: PlantKind::Flexible,
            params: p.clone(),
            theta0_rad: (FIRST_DEG + f64::from(k) * STEP_DEG).to_radians(),
            duration_s: 10.0,
            stop_on_divergence: false,
            events: Default::default(),
        };
        let mut link = scn.in_process_link();
        let run = closed_loop::run(&scn, &mut link);
        on_run();
        run.map(|r| cycle(&r.rows, FROM_S))
    })?;
    let found: Vec<(f64, f64)> = runs
        .into_iter()
        .collect::<anyhow::Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    let amp: Vec<f64> = found.iter().map(|(a, _)| a * 1e3).collect();
    let hz: Vec<f64> = found.iter().map(|(_, f)| *f).collect();
    match (Stats::of(&amp), Stats::of(&hz)) {
        (Some(amplitude_mm), Some(frequency_hz)) => Ok(Spread {
            amplitude_mm,
            frequency_hz,
            runs: found.len(),
        }),
        _ => anyhow::bail!(
            "{integrator:?}: {} of {STARTS} runs showed a limit cycle over {FROM_S}-10 s",
            found.len()
        ),
    }
}

/// The difference of two ensemble means in standard errors: (a - b) / sqrt(se_a^2 + se_b^2).
pub fn diff_in_se(a: &Stats, b: &Stats) -> f64 {
    (a.mean - b.mean) / (a.se.powi(2) + b.se.powi(2)).sqrt()
}

/// `candidate` against `reference` (summary JSON): both ensembles and the differences of their
/// means in standard errors.
pub fn compare(candidate: &Spread, reference: &Spread) -> Value {
    let da = diff_in_se(&candidate.amplitude_mm, &reference.amplitude_mm);
    let df = diff_in_se(&candidate.frequency_hz, &reference.frequency_hz);
    json!({
        "candidate": candidate.json(),
        "reference": reference.json(),
        "amplitude_diff_se": da,
        "frequency_diff_se": df,
        "within_2_se": da.abs() <= 2.0 && df.abs() <= 2.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_s: f64, w: f64) -> Row {
        Row {
            t_s,
            tip_w_m: w,
            ..Default::default()
        }
    }

    #[test]
    fn a_sine_s_amplitude_and_frequency() {
        // 50 Hz, 3 mm peak, sampled at 500 Hz from 0 to 10 s with a 1 mm offset.
        let rows: Vec<Row> = (0..5000)
            .map(|k| {
                let t = f64::from(k) * 0.002 + 0.0003;
                row(
                    t,
                    1e-3 + 3e-3 * (2.0 * std::f64::consts::PI * 50.0 * t).sin(),
                )
            })
            .collect();
        let (rms, hz) = cycle(&rows, 5.0).unwrap();
        assert!((rms - 3e-3 / 2f64.sqrt()).abs() < 1e-6, "{rms}");
        assert!((hz - 50.0).abs() < 0.01, "{hz}");
        // A still tip has no cycle.
        let still: Vec<Row> = (0..5000).map(|k| row(f64::from(k) * 0.002, 0.0)).collect();
        assert_eq!(cycle(&still, 5.0), None);
    }

    #[test]
    fn stats_and_the_difference_in_standard_errors() {
        let s = Stats::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!((s.mean, s.min, s.max), (2.5, 1.0, 4.0));
        assert!((s.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.se - s.sd / 2.0).abs() < 1e-12);
        assert_eq!(Stats::of(&[1.0]), None);
        let b = Stats { mean: 0.0, ..s };
        assert!((diff_in_se(&s, &b) - 2.5 / (2.0 * s.se.powi(2)).sqrt()).abs() < 1e-12);
    }
}
