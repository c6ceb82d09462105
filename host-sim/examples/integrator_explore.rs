//! Temporary exploration: accuracy matrix of a candidate [integrator] against the reference.
use fip_host_sim::bench::plant::accuracy_matrix;
use fip_host_sim::plant::{Plant, PlantKind};
use fip_host_sim::Params;

fn energy_drift(p: &Params, theta0_deg: f64, secs: f64) -> (f64, usize, f64) {
    let mut p = p.clone();
    p.actuator.a2_ns_m = 0.0;
    p.cart.friction_ns_m = 0.0;
    p.beam.damping_ratio = 0.0;
    let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
    plant.reset(theta0_deg.to_radians());
    let e0 = plant.observe().energy_j;
    let mut de: f64 = 0.0;
    let n = (secs / 0.002).round() as usize;
    let ev0 = plant.evaluations();
    for _ in 0..n {
        plant.advance();
        de = de.max((plant.observe().energy_j - e0).abs());
    }
    (
        de / e0.abs(),
        plant.substeps(),
        (plant.evaluations() - ev0) as f64 / n as f64,
    )
}

fn main() {
    let text = std::env::args().nth(1).unwrap_or_default();
    let text = text.replace("\\n", "\n");
    let p = Params::from_toml_str(&text).unwrap();
    for modes in [3, 8] {
        let mut q = p.clone();
        q.beam.modes = modes;
        let (d, n, e) = energy_drift(&q, 37.0, 2.5);
        println!("energy drift 37deg 2.5s, {modes} modes: {d:.3e} ({n} steps, {e} evals/period)");
    }
    let t0 = std::time::Instant::now();
    let m = accuracy_matrix(&p, 2).unwrap();
    for c in &m.cases {
        let (metric, v) = c.worst();
        println!(
            "{:32} worst {:18} {:.2e}  div {:?}@{:?} vs {:?}@{:?}  evals {:?}",
            c.name,
            metric,
            v,
            c.default.divergence,
            c.default.diverged_at_s,
            c.reference.divergence,
            c.reference.diverged_at_s,
            c.evaluations_per_period
        );
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&m.summary_json()).unwrap()
    );
    println!("took {:.1} s", t0.elapsed().as_secs_f64());
}
