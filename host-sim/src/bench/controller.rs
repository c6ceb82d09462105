//! Benchmark of one controller step per mode: `controller_step_ns: {lqg, decentralized,
//! coordinated, integral}`, each `{p50, p99}` (ns per `step`, over batches of 64 calls after a
//! warm-up: one clock read per call would cost as much as an LQG step), on a precomputed synthetic in-range sample stream with increasing time stamps (every sample is
//! accepted, so the full step runs). Target: coordinated under 1 us on the host (release).

use super::{time_batches, Percentiles};
use fip_firmware::{Controller, ControllerMode, SensorSample};
use serde_json::json;
use std::hint::black_box;

/// Adds this part's figures to `out`.
pub fn collect(
    quick: bool,
    out: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    let n = if quick { 20_000 } else { 400_000 };
    let mut figures = serde_json::Map::new();
    for mode in ControllerMode::ALL {
        let ys: Vec<[f32; 3]> = (0..4096)
            .map(|i| {
                let t = i as f32 * 0.002;
                [
                    0.05 * libm::sinf(0.7 * t),
                    0.1 * libm::cosf(2.1 * t),
                    3.0 * libm::sinf(37.0 * t),
                ]
            })
            .collect();
        let mut c = Controller::new(mode);
        let mut k = 0u32;
        let samples = time_batches(n / 10, n / 64, 64, || {
            let y = ys[k as usize % ys.len()];
            let s = SensorSample {
                seq: k,
                t_us: k as u64 * 2_000,
                y1_m: y[0],
                y2_rad: y[1],
                y3_m_s2: y[2],
                ..Default::default()
            };
            k = k.wrapping_add(1);
            black_box(c.step(black_box(&s)));
        });
        let mut v = samples;
        let p = Percentiles::of(&mut v);
        figures.insert(mode.name().into(), json!({ "p50": p.p50, "p99": p.p99 }));
    }
    out.insert("controller_step_ns".into(), figures.into());
    Ok(())
}
