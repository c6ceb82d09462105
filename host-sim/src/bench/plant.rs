//! Benchmark figures of the plant: `plant_step_ns` (p50, p99) for one 2 ms step of the nominal
//! flexible plant (sample + apply + advance, as the loop runners call it), and
//! `open_loop_realtime_factor` (simulated time over wall time of a whole open-loop run).

use crate::plant::{Plant, PlantKind};
use crate::Params;
use fip_shared::SAMPLE_PERIOD_S;
use serde_json::json;
use std::time::Instant;

/// Adds this part's figures to `out`.
pub fn collect(
    quick: bool,
    out: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    let params = Params::nominal();
    let mut plant = Plant::new(&params, PlantKind::Flexible)?;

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
        if k % 2_500 == 0 {
            plant.reset(0.2);
        }
    });
    let p = super::Percentiles::of(&mut samples);

    // A whole open-loop run (10 s simulated, repeated), timed end to end.
    let runs = if quick { 2 } else { 10 };
    let periods = crate::sim::open_loop::periods(10.0);
    let t0 = Instant::now();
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
    let wall = t0.elapsed().as_secs_f64();
    let simulated = runs as f64 * periods as f64 * SAMPLE_PERIOD_S;

    out.insert(
        "plant_step_ns".into(),
        json!({ "p50": p.p50, "p99": p.p99, "p999": p.p999, "max": p.max }),
    );
    out.insert("open_loop_realtime_factor".into(), json!(simulated / wall));
    out.insert("plant_substeps_per_period".into(), json!(plant.substeps()));
    out.insert("plant_modes".into(), json!(params.beam.modes));
    Ok(())
}
