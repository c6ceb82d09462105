//! The open-loop scenario: zero input from a tilted start, the plant alone. It has the same
//! per-period shape as the closed loop (sample, apply, advance) with the command fixed at zero.

use crate::cli::common::ScenarioArgs;
use crate::plant::{Plant, PlantKind};
use crate::report::csv::{self, Row};
use crate::Params;
use fip_shared::SAMPLE_PERIOD_S;
use std::process::ExitCode;

/// Number of control periods in `duration_s` (rounded to the nearest period).
pub fn periods(duration_s: f64) -> usize {
    (duration_s / SAMPLE_PERIOD_S).round() as usize
}

/// Runs `periods` control periods from rest at `theta0_rad` with zero input; one row per period
/// (the state and the sensors at t_k, before the period's integration).
pub fn simulate(plant: &mut Plant, theta0_rad: f64, periods: usize) -> Vec<Row> {
    plant.reset(theta0_rad);
    let mut rows = Vec::with_capacity(periods);
    for k in 0..periods {
        let s = plant.sample(k as u32);
        plant.apply(0.0, 0.0);
        let o = plant.observe();
        rows.push(Row::of_period(&o, &s, (o.u1_v, o.u2_n), None));
        plant.advance();
    }
    rows
}

/// `host-sim run --scenario open-loop`: writes `OUT/run.csv`.
pub fn run_cli(args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    let params = Params::load_or_nominal(args.params.as_deref())?;
    let kind: PlantKind = args.plant.into();
    let mut plant = Plant::new(&params, kind)?;
    if let Some(seed) = args.seed {
        plant.set_seed(seed);
    }
    let rows = simulate(
        &mut plant,
        args.theta0_deg.to_radians(),
        periods(args.duration),
    );
    let path = args.out.join("run.csv");
    csv::write_file(&path, &rows)?;
    let last = rows.last().copied().unwrap_or_default();
    eprintln!(
        "open-loop: {} periods ({} {:?} sub-steps each), theta {:.3} rad and x {:.3} m at t = {:.3} s; wrote {}",
        rows.len(),
        plant.substeps(),
        plant.method(),
        last.theta_rad,
        last.x_m,
        last.t_s,
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}
