//! The open-loop scenario: zero input from a tilted start, the plant alone. It has the same
//! per-period shape as the closed loop (sample, apply, advance) with the command fixed at zero.

use crate::plant::Plant;
use crate::report::csv::Row;
use fip_shared::SAMPLE_PERIOD_S;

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
