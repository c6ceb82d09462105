//! `host-sim sweep` and `host-sim sweep-merge`: robustness maps over plant uncertainty.
//!
//! Every run uses the controller designed once for the nominal plant (the firmware's generated
//! coefficients), whatever plant a point has: the map shows how far that one design holds.

use crate::params::Params;
use crate::sweep::{self, heatmap, Axis, Spec};
use anyhow::{bail, Context, Result};
use fip_shared::ControllerMode;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `sweep`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A grid axis `key=lo:hi:n` over a parameter key of the TOML file (e.g.
    /// `beam.ei_nm2=1.0:3.0:5`) or `theta0_deg`; several multiply.
    #[arg(long)]
    pub grid: Vec<String>,
    /// Monte Carlo: a uniform axis `key=lo:hi` (with --samples and --seed).
    #[arg(long)]
    pub uniform: Vec<String>,
    /// Monte Carlo: number of points.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Monte Carlo: seed of the draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Initial tilt (deg) unless an axis sets theta0_deg.
    #[arg(
        long = "theta0-deg",
        default_value_t = 10.0,
        allow_hyphen_values = true
    )]
    pub theta0_deg: f64,
    /// Controllers run at every point, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "decentralized,coordinated,integral"
    )]
    pub controllers: Vec<String>,
    /// Length of every run (s).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Parameter file the points start from (default: the nominal plant).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run shard K of N only (`K/N`); `sweep-merge` joins the shards.
    #[arg(long)]
    pub shard: Option<String>,
    /// A tip impulse `T_S:IMPULSE_NS` in every run (as `run --disturbance`).
    #[arg(long, value_name = "T_S:IMPULSE_NS", value_parser = crate::cli::common::parse_disturbance, allow_hyphen_values = true)]
    pub disturbance: Option<crate::cli::common::Disturbance>,
    /// A cart set-point step `T_S:X_M` in every run (as `run --setpoint`).
    #[arg(long, value_name = "T_S:X_M", value_parser = crate::cli::common::parse_setpoint, allow_hyphen_values = true)]
    pub setpoint: Option<crate::cli::common::SetpointStep>,
    /// Output directory (sweep.csv, summary.json, heatmaps).
    #[arg(long, default_value = "out/sweep")]
    pub out: PathBuf,
}

/// Arguments of `sweep-merge`.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shards' output directories.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Output directory of the merged sweep.
    #[arg(long, default_value = "out/sweep")]
    pub out: PathBuf,
}

fn spec_of(a: &Args) -> Result<Spec> {
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        bail!("--duration {} must be in (0, 3600] s", a.duration);
    }
    let mut axes = Vec::new();
    for g in &a.grid {
        axes.push(Axis::parse_grid(g)?);
    }
    for u in &a.uniform {
        axes.push(Axis::parse_uniform(u)?);
    }
    let modes = a
        .controllers
        .iter()
        .map(|c| {
            ControllerMode::from_name(c).with_context(|| {
                format!("--controllers: unknown '{c}' (lqg, decentralized, coordinated, integral)")
            })
        })
        .collect::<Result<Vec<_>>>()?;
    crate::cli::common::check_scenario_events(a.disturbance, a.setpoint, a.duration)?;
    let spec = Spec {
        base: Params::load_or_nominal(a.params.as_deref())?,
        axes,
        monte_carlo: a.samples.map(|n| (n, a.seed)),
        theta0_deg: a.theta0_deg,
        modes,
        duration_s: a.duration,
        events: crate::sim::closed_loop::Events {
            disturbance: a.disturbance,
            setpoint: a.setpoint,
        },
    };
    spec.check()?;
    Ok(spec)
}

/// A writable output directory, checked before any run.
fn out_dir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).with_context(|| format!("--out {}", p.display()))?;
    let probe = p.join(".write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("--out {} is not writable", p.display()))?;
    std::fs::remove_file(probe)?;
    Ok(())
}

fn progress(len: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some(len),
        if std::io::stderr().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}

/// Runs `sweep`.
pub fn run(a: Args) -> Result<ExitCode> {
    let spec = spec_of(&a)?;
    let shard = a.shard.as_deref().map(sweep::parse_shard).transpose()?;
    out_dir(&a.out)?;
    let points = match shard {
        Some(s) => sweep::shard_points(spec.len(), s),
        None => (0..spec.len()).collect(),
    };
    let work: Vec<(usize, ControllerMode)> = points
        .iter()
        .flat_map(|&p| spec.modes.iter().map(move |&m| (p, m)))
        .collect();
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the worker threads")?;
    eprintln!(
        "sweep: {} points x {} controllers = {} runs of {} s on {jobs} threads{}; the controller is the one designed for the nominal plant",
        points.len(),
        spec.modes.len(),
        work.len(),
        spec.duration_s,
        shard.map_or(String::new(), |(k, n)| format!(" (shard {k}/{n} of {} points)", spec.len())),
    );
    let bar = progress(work.len() as u64);
    let started = Instant::now();
    // Rows come back in work order whatever thread ran them: the file does not depend on --jobs.
    let rows: Vec<(String, bool)> = pool.install(|| {
        work.par_iter()
            .map(|&(p, m)| {
                let row = sweep::run_row(&spec, &spec.point(p), m);
                bar.inc(1);
                row
            })
            .collect::<Result<Vec<_>>>()
    })?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let mut csv = spec.csv_header();
    for (r, _) in &rows {
        csv.push_str(r);
        csv.push('\n');
    }
    std::fs::write(a.out.join("sweep.csv"), &csv)?;
    let maps = if shard.is_none() {
        heatmap::write_maps(&csv, &a.out)?
    } else {
        Vec::new()
    };
    let diverged = rows.iter().filter(|(_, d)| *d).count();
    let summary = json!({
        "command": std::env::args().collect::<Vec<_>>(),
        "provenance": crate::provenance::json(),
        "designed_for": "nominal",
        "params_file": a.params.as_ref().map(|p| p.display().to_string()),
        "axes": spec.axes.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>(),
        "monte_carlo": spec.monte_carlo.map(|(n, s)| json!({"samples": n, "seed": s})),
        "theta0_deg": spec.theta0_deg,
        "controllers": spec.modes.iter().map(|m| m.name()).collect::<Vec<_>>(),
        "duration_s": spec.duration_s,
        "disturbance": spec.events.disturbance,
        "setpoint": spec.events.setpoint,
        "points": spec.len(),
        "shard": shard.map(|(k, n)| format!("{k}/{n}")),
        "runs": rows.len(),
        "diverged_runs": diverged,
        "jobs": jobs,
        "wall_time_s": wall_s,
        "maps": maps.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    });
    std::fs::write(
        a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    println!(
        "sweep: {} runs, {diverged} diverged, {wall_s:.1} s on {jobs} threads -> {}",
        rows.len(),
        a.out.join("sweep.csv").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Runs `sweep-merge`.
pub fn run_merge(a: MergeArgs) -> Result<ExitCode> {
    out_dir(&a.out)?;
    let csvs = a
        .shards
        .iter()
        .map(|d| {
            let p = d.join("sweep.csv");
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let merged = sweep::merge(&csvs)?;
    std::fs::write(a.out.join("sweep.csv"), &merged)?;
    let maps = heatmap::write_maps(&merged, &a.out)?;
    let summary = json!({
        "command": std::env::args().collect::<Vec<_>>(),
        "provenance": crate::provenance::json(),
        "merged_from": a.shards.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "runs": merged.lines().count() - 1,
        "maps": maps.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    });
    std::fs::write(
        a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    println!(
        "sweep-merge: {} runs -> {}",
        merged.lines().count() - 1,
        a.out.join("sweep.csv").display()
    );
    Ok(ExitCode::SUCCESS)
}
