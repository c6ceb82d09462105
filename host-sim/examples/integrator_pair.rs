//! The accuracy matrix (`bench::plant::accuracy_scenarios`: every controller mode at 5, 10, 15
//! degrees and on the sweep plants) of parameters A against the `[integrator]` of B, one line a
//! case and the summary JSON last. Arguments are TOML overrides, `\n` for newlines:
//!
//! ```sh
//! cargo run --release -p fip-host-sim --example integrator_pair -- \
//!   '[sensors]\nquantize = false\n[integrator]\nmethod = "etd4"\nsubsteps_per_period = 3' \
//!   '[integrator]\nsubsteps_per_period = 80'
//! ```
use fip_host_sim::bench::plant::compare_integrators;
use fip_host_sim::Params;
fn main() {
    let a = std::env::args().nth(1).unwrap().replace("\\n", "\n");
    let b = std::env::args().nth(2).unwrap().replace("\\n", "\n");
    let pa = Params::from_toml_str(&a).unwrap();
    let pb = Params::from_toml_str(&b).unwrap();
    let m = compare_integrators(&pa, &pb.integrator, 2).unwrap();
    for c in &m.cases {
        let (metric, v) = c.worst();
        println!(
            "{:30} {:18} {:.2e} | y3 {:.4} {:.4} x {:.5} {:.5} th {:.5} {:.5} u1 {:.2} {:.2} div {:?} {:?}",
            c.name, metric, v, c.default.rms_y3_m_s2, c.reference.rms_y3_m_s2,
            c.default.rms_x_err_m, c.reference.rms_x_err_m,
            c.default.rms_theta_err_rad, c.reference.rms_theta_err_rad,
            c.default.max_abs_u1_v, c.reference.max_abs_u1_v,
            c.default.diverged_at_s, c.reference.diverged_at_s
        );
    }
    println!("{}", serde_json::to_string(&m.summary_json()).unwrap());
}
