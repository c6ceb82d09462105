//! Benchmark figures of the plant: `plant_step_ns` (p50, p99) for one 2 ms step of the nominal
//! flexible plant (sample + apply + advance, as the loop runners call it), and
//! `open_loop_realtime_factor`: simulated time over the CPU time this thread spent on whole
//! 10 s open-loop runs (sample, apply, observe, advance), i.e. the speed on one core whatever
//! else the machine is doing; `open_loop_realtime_factor_wall` is the same over wall time, which
//! falls when other processes share the core. Both for the default integrator and, in the same
//! run and interleaved with it, for the reference scheme (`params/reference-rk4-10.toml`:
//! `..._rk4_10` keys), with the model evaluations per period of each (noise-free).
//!
//! [`accuracy_matrix`] is the accuracy check of the default integrator against the reference:
//! the summary metrics of every controller mode on the nominal plant at 5, 10 and 15 degrees
//! and on the paper's sweep plants, run with both; the LQG-only limit cycle is judged apart, as
//! an ensemble ([`super::limit_cycle`]).

use crate::plant::{Plant, PlantKind};
use crate::sim::closed_loop::{self, Scenario};
use crate::sim::metrics::Report;
use crate::Params;
use fip_shared::{ControllerMode, SAMPLE_PERIOD_S};
use serde_json::json;
use std::time::Instant;

/// The reference integration (today's scheme), as shipped in `params/reference-rk4-10.toml`.
pub const REFERENCE_RK4_10_TOML: &str = include_str!("../../params/reference-rk4-10.toml");

/// The reference parameters: `params` with the reference file's `[integrator]`.
pub fn with_reference_integrator(params: &Params) -> Params {
    let reference = Params::from_toml_str(REFERENCE_RK4_10_TOML).expect("shipped file is valid");
    let mut p = params.clone();
    p.integrator = reference.integrator;
    p
}

/// One figure set of a plant figure run: (realtime factor over CPU, over wall, evaluations per
/// period, steps per period).
struct OpenLoop {
    cpu_s: f64,
    wall_s: f64,
    simulated_s: f64,
    evaluations: u64,
    periods: u64,
}

/// `runs` open-loop runs of 10 s (sample, apply, observe, advance) of `plant`, timed.
fn open_loop(plant: &mut Plant, runs: usize) -> OpenLoop {
    let periods = crate::sim::open_loop::periods(10.0);
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s();
    let e0 = plant.evaluations();
    for _ in 0..runs {
        let mut rows = 0usize;
        plant.reset(10f64.to_radians());
        for k in 0..periods {
            std::hint::black_box(plant.sample(k as u32));
            plant.apply(0.0, 0.0);
            std::hint::black_box(plant.observe());
            plant.advance();
            rows += 1;
        }
        std::hint::black_box(rows);
    }
    OpenLoop {
        wall_s: t0.elapsed().as_secs_f64(),
        cpu_s: thread_cpu_s() - cpu0,
        simulated_s: runs as f64 * periods as f64 * SAMPLE_PERIOD_S,
        evaluations: plant.evaluations() - e0,
        periods: runs as u64 * periods as u64,
    }
}

/// Adds this part's figures to `out`.
pub fn collect(
    quick: bool,
    out: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    let params = Params::nominal();
    let mut plant = Plant::new(&params, PlantKind::Flexible)?;
    let reference = Plant::new(&with_reference_integrator(&params), PlantKind::Flexible)?;

    // One period as the runners use it, on a swinging plant with a varying input.
    plant.reset(0.2);
    let n = if quick { 20_000 } else { 200_000 };
    let mut k = 0u32;
    let mut samples = super::time_each(2_000, n, || {
        let s = plant.sample(k);
        let u = 0.5 * (k as f64 * 0.01).sin();
        plant.apply(u, 0.1 * u);
        plant.advance();
        k = k.wrapping_add(1);
        std::hint::black_box(s);
        // Restart the swing every 5 s so the state stays in the range the runs visit.
        if plant.t_s() >= 5.0 {
            plant.reset(0.2);
        }
    });
    let p = super::Percentiles::of(&mut samples);

    // Whole open-loop runs (10 s simulated each), timed end to end: the default, the reference
    // and the candidates alternating, `rounds` times each, so that all see the same machine;
    // medians reported, and the speed-up as the median of the per-round ratios.
    let rounds = if quick { 3 } else { 9 };
    let runs = if quick { 1 } else { 2 };
    let mut plants = vec![plant.clone(), reference.clone()];
    for (_, text) in CANDIDATES {
        plants.push(Plant::new(&candidate(&params, text)?, PlantKind::Flexible)?);
    }
    let mut cpu_rf: Vec<Vec<f64>> = vec![Vec::new(); plants.len()];
    let mut wall_rf: Vec<Vec<f64>> = vec![Vec::new(); plants.len()];
    let mut speedup: Vec<Vec<f64>> = vec![Vec::new(); plants.len()];
    let mut evals = vec![0.0; plants.len()];
    for _ in 0..rounds {
        let figs: Vec<OpenLoop> = plants.iter_mut().map(|p| open_loop(p, runs)).collect();
        for (i, f) in figs.iter().enumerate() {
            cpu_rf[i].push(f.simulated_s / f.cpu_s);
            wall_rf[i].push(f.simulated_s / f.wall_s);
            speedup[i].push(figs[1].cpu_s / f.cpu_s);
            evals[i] = f.evaluations as f64 / f.periods as f64;
        }
    }
    let median = |v: &mut Vec<f64>| super::Percentiles::of(v).p50;
    let mut candidates = Vec::new();
    for (i, (name, text)) in CANDIDATES.iter().enumerate() {
        let mut c = json!({
            "integrator": name,
            "plant_evaluations_per_period": evals[2 + i],
            "open_loop_realtime_factor": median(&mut cpu_rf[2 + i]),
            "speedup_over_rk4_10": median(&mut speedup[2 + i]),
        });
        if !quick {
            let p = candidate(&params, text)?;
            let q = accuracy_matrix(&p, 2)?;
            c["max_rel_diff_vs_rk4_10"] = json!(q.worst().2);
            let mut pu = p.clone();
            pu.sensors.quantize = false;
            let u = compare_integrators(&pu, &converged_integrator(), 2)?;
            c["max_rel_diff_vs_rk4_80_unquantised"] = u.summary_json()["max_rel_diff"].clone();
            c["max_rel_diff_vs_rk4_80_unquantised_by_metric"] =
                u.summary_json()["max_rel_diff_by_metric"].clone();
        }
        candidates.push(c);
    }
    let (fast_evals, slow_evals) = (evals[0], evals[1]);

    out.insert(
        "plant_step_ns".into(),
        json!({ "p50": p.p50, "p99": p.p99, "p999": p.p999, "max": p.max }),
    );
    out.insert(
        "open_loop_realtime_factor".into(),
        json!(median(&mut cpu_rf[0])),
    );
    out.insert(
        "open_loop_realtime_factor_wall".into(),
        json!(median(&mut wall_rf[0])),
    );
    out.insert(
        "open_loop_realtime_factor_rk4_10".into(),
        json!(median(&mut cpu_rf[1])),
    );
    out.insert(
        "open_loop_realtime_factor_rk4_10_wall".into(),
        json!(median(&mut wall_rf[1])),
    );
    out.insert(
        "open_loop_speedup_over_rk4_10".into(),
        json!(median(&mut speedup[0])),
    );
    out.insert("plant_integrator_candidates".into(), json!(candidates));
    out.insert("plant_evaluations_per_period".into(), json!(fast_evals));
    out.insert(
        "plant_evaluations_per_period_rk4_10".into(),
        json!(slow_evals),
    );
    out.insert(
        "plant_integrator".into(),
        json!(format!("{:?}", plant.method()).to_lowercase()),
    );
    out.insert("plant_substeps_per_period".into(), json!(plant.substeps()));
    out.insert("plant_modes".into(), json!(params.beam.modes));
    if !quick {
        let m = accuracy_matrix(&params, 2)?;
        out.insert("plant_accuracy".into(), m.summary_json());
        let mut pu = params.clone();
        pu.sensors.quantize = false;
        let u = compare_integrators(&pu, &converged_integrator(), 2)?;
        out.insert(
            "plant_accuracy_vs_rk4_80_unquantised".into(),
            u.summary_json(),
        );
        // The LQG-only limit cycle, judged as an ensemble (one run's cycle moves with its start
        // by more than the integrators differ): the default's against RK4-80's.
        let dots = || eprint!(".");
        eprint!(
            "bench: the limit cycle over {} starts, twice ",
            super::limit_cycle::STARTS
        );
        let default = super::limit_cycle::spread(&params, &params.integrator, 2, &dots)?;
        let reference = super::limit_cycle::spread(&params, &converged_integrator(), 2, &dots)?;
        eprintln!();
        out.insert(
            "plant_limit_cycle_vs_rk4_80_unquantised".into(),
            super::limit_cycle::compare(&default, &reference),
        );
    }
    Ok(())
}

/// The other integrators measured (name, `[integrator]` TOML): each at about a third of the
/// reference's evaluations or fewer.
pub const CANDIDATES: [(&str, &str); 3] = [
    (
        "rk4-3",
        "[integrator]\nmethod = \"rk4\"\nsubsteps_per_period = 3\n",
    ),
    (
        "dp5-2",
        "[integrator]\nmethod = \"dp5\"\nsubsteps_per_period = 2\n",
    ),
    (
        "etd4-3",
        "[integrator]\nmethod = \"etd4\"\nsubsteps_per_period = 3\n",
    ),
];

/// `params` with the `[integrator]` of `toml_text`.
pub fn candidate(params: &Params, toml_text: &str) -> anyhow::Result<Params> {
    let mut p = params.clone();
    p.integrator = Params::from_toml_str(toml_text)?.integrator;
    Ok(p)
}

/// RK4 with 80 sub-steps: converged to about 2e-4 on the unquantised matrix (against 40).
pub fn converged_integrator() -> crate::params::Integrator {
    crate::params::Integrator {
        method: crate::params::Method::Rk4,
        substeps_per_period: 80,
    }
}

/// One case of the accuracy matrix.
#[derive(Clone, Debug)]
pub struct AccuracyCase {
    /// e.g. `coordinated ei=0.7x`.
    pub name: String,
    /// With the integrator of the parameters given.
    pub default: Report,
    /// With the reference integrator.
    pub reference: Report,
    /// Model evaluations per period (default, reference).
    pub evaluations_per_period: (f64, f64),
}

/// The matrix of accuracy cases.
#[derive(Clone, Debug)]
pub struct AccuracyMatrix {
    /// Every case.
    pub cases: Vec<AccuracyCase>,
}

/// |a - b| / |b| (0 when both are 0, infinite when only b is).
pub fn rel_diff(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs()
    }
}

impl AccuracyCase {
    /// Relative differences of the summary metrics, by name: rms errors, rms y3, peak theta,
    /// peak inputs, and the divergence time (infinite when only one run diverged, or they
    /// diverged differently).
    pub fn differences(&self) -> Vec<(&'static str, f64)> {
        let (a, b) = (&self.default, &self.reference);
        let div = match (a.divergence, b.divergence, a.diverged_at_s, b.diverged_at_s) {
            (None, None, _, _) => 0.0,
            (Some(x), Some(y), Some(ta), Some(tb)) if x == y => rel_diff(ta, tb),
            _ => f64::INFINITY,
        };
        vec![
            ("rms_x_err_m", rel_diff(a.rms_x_err_m, b.rms_x_err_m)),
            (
                "rms_theta_err_rad",
                rel_diff(a.rms_theta_err_rad, b.rms_theta_err_rad),
            ),
            ("rms_y3_m_s2", rel_diff(a.rms_y3_m_s2, b.rms_y3_m_s2)),
            (
                "max_abs_theta_rad",
                rel_diff(a.max_abs_theta_rad, b.max_abs_theta_rad),
            ),
            ("max_abs_u1_v", rel_diff(a.max_abs_u1_v, b.max_abs_u1_v)),
            ("max_abs_u2_n", rel_diff(a.max_abs_u2_n, b.max_abs_u2_n)),
            ("diverged_at_s", div),
        ]
    }

    /// The largest of [`AccuracyCase::differences`] and its metric.
    pub fn worst(&self) -> (&'static str, f64) {
        self.differences()
            .into_iter()
            .fold(("none", 0.0), |w, d| if d.1 > w.1 { d } else { w })
    }
}

impl AccuracyMatrix {
    /// The largest relative difference over all cases: (case, metric, value).
    pub fn worst(&self) -> (String, &'static str, f64) {
        let mut w = (String::new(), "none", 0.0);
        for c in &self.cases {
            let (m, v) = c.worst();
            if v > w.2 || w.0.is_empty() {
                w = (c.name.clone(), m, v);
            }
        }
        w
    }

    /// The worst difference, each metric's worst, and the evaluation counts, as JSON.
    pub fn summary_json(&self) -> serde_json::Value {
        let mut per_metric = serde_json::Map::new();
        for c in &self.cases {
            for (m, v) in c.differences() {
                let e = per_metric.entry(m).or_insert(json!(0.0));
                if v > e.as_f64().unwrap_or(0.0) {
                    *e = json!(v);
                }
            }
        }
        let (case, metric, value) = self.worst();
        let evals = |f: fn(&AccuracyCase) -> f64| {
            self.cases.iter().map(f).sum::<f64>() / self.cases.len().max(1) as f64
        };
        json!({
            "cases": self.cases.len(),
            "max_rel_diff": value,
            "max_rel_diff_case": case,
            "max_rel_diff_metric": metric,
            "max_rel_diff_by_metric": per_metric,
            "closed_loop_evaluations_per_period": evals(|c| c.evaluations_per_period.0),
            "closed_loop_evaluations_per_period_rk4_10": evals(|c| c.evaluations_per_period.1),
        })
    }
}

/// The cases of the matrix: every controller mode on the flexible plant of `params` at 5, 10
/// and 15 degrees, and at 10 degrees on the sweep plants (EI and tip mass x0.7 and x1.3), 10 s,
/// stopping at divergence as `host-sim run` does.
pub fn accuracy_scenarios(params: &Params) -> Vec<(String, Scenario)> {
    let mut starts: Vec<(String, Params, f64)> = [5.0, 10.0, 15.0]
        .into_iter()
        .map(|d| (format!("theta0={d}deg"), params.clone(), d))
        .collect();
    for v in crate::sim::paper::sweep_variants(params) {
        if !v.name.starts_with("theta0=") {
            starts.push((v.name, v.params, v.theta0_deg));
        }
    }
    let mut out = Vec::new();
    for mode in ControllerMode::ALL {
        for (name, p, deg) in &starts {
            out.push((
                format!("{} {name}", mode.name()),
                Scenario {
                    mode,
                    plant: PlantKind::Flexible,
                    params: p.clone(),
                    theta0_rad: deg.to_radians(),
                    duration_s: 10.0,
                    stop_on_divergence: true,
                    events: Default::default(),
                },
            ));
        }
    }
    out
}

/// One run of `scn`: its report and the plant's model evaluations per period.
pub fn run_counted(scn: &Scenario) -> anyhow::Result<(Report, f64)> {
    let mut link = scn.in_process_link();
    let r = closed_loop::run(scn, &mut link)?;
    // The runner's plant is its own; count a second plant driven by the same commands.
    let mut plant = Plant::new(&scn.params, scn.plant)?;
    plant.reset(scn.theta0_rad);
    let e0 = plant.evaluations();
    for (k, row) in r.rows.iter().enumerate() {
        std::hint::black_box(plant.sample(k as u32));
        std::hint::black_box(plant.observe());
        plant.apply(row.u1_v, row.u2_n);
        std::hint::black_box(plant.observe());
        if k + 1 < r.rows.len() {
            plant.advance();
        }
    }
    let periods = r.rows.len().max(1) as f64;
    Ok((r.report, (plant.evaluations() - e0) as f64 / periods))
}

/// Runs [`accuracy_scenarios`] of `params` with its integrator and with the reference one, on
/// `threads` threads.
pub fn accuracy_matrix(params: &Params, threads: usize) -> anyhow::Result<AccuracyMatrix> {
    let reference = with_reference_integrator(params).integrator;
    compare_integrators(params, &reference, threads)
}

/// [`accuracy_scenarios`] of `params` with its integrator (`default` in the cases) and with
/// `reference`, on `threads` threads.
pub fn compare_integrators(
    params: &Params,
    reference: &crate::params::Integrator,
    threads: usize,
) -> anyhow::Result<AccuracyMatrix> {
    compare_integrators_on(params, reference, threads, |_| true)
}

/// [`compare_integrators`] on the cases whose name `keep` accepts.
pub fn compare_integrators_on(
    params: &Params,
    reference: &crate::params::Integrator,
    threads: usize,
    keep: impl Fn(&str) -> bool,
) -> anyhow::Result<AccuracyMatrix> {
    let jobs: Vec<_> = accuracy_scenarios(params)
        .into_iter()
        .filter(|(name, _)| keep(name))
        .collect();
    let cases = super::on_threads(threads, &jobs, |(name, scn)| {
        let (default, e_default) = run_counted(scn)?;
        let mut r = scn.clone();
        r.params.integrator = reference.clone();
        let (reference, e_reference) = run_counted(&r)?;
        Ok(AccuracyCase {
            name: name.clone(),
            default,
            reference,
            evaluations_per_period: (e_default, e_reference),
        })
    })?;
    Ok(AccuracyMatrix {
        cases: cases.into_iter().collect::<anyhow::Result<_>>()?,
    })
}

/// CPU time consumed by the calling thread (s).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer to a local.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}
