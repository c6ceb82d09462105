//! The fixed error observer (driven by Bd (u_m - u), u including -u_ad) departs from Sections
//! IV and VI, and the paper's Lyapunov argument (24)-(26) does not cover it. The evidence that
//! exists: the linearised sampled closed loop with the adaptation in it (the network linearised
//! about M = 0, N = 0), on the nominal plant and on every plant of the robustness sweep.

use fip_host_sim::params::Params;
use fip_host_sim::report::paper::adaptive_linear_loops;
use fip_host_sim::sim::paper::sweep_variants;

#[test]
fn the_linearised_adaptive_loop_is_stable_with_the_fixed_observer_on_every_sweep_plant() {
    let nominal = Params::nominal();
    let (table, rows) = adaptive_linear_loops(&nominal, &sweep_variants(&nominal)).unwrap();
    println!("{table}");
    let rows = rows.as_array().unwrap();
    // nominal, EI and tip mass at 0.7x and 1.3x (the tilt variants share the nominal plant)
    assert_eq!(rows.len(), 5, "{rows:?}");
    for r in rows {
        let get = |k: &str| r[k].as_f64().unwrap();
        let name = r["plant"].as_str().unwrap();
        assert!(
            get("coordinated_fixed_observer_max_real_1_s") < 0.0,
            "{name}: {r}"
        );
        assert!(
            get("rigid_plant_coordinated_fixed_observer_max_real_1_s") < 0.0,
            "{name}: {r}"
        );
        // The printed observer flips the training signal's sign: unstable even on the rigid
        // plant.
        assert!(
            get("rigid_plant_coordinated_printed_observer_max_real_1_s") > 0.0,
            "{name}: {r}"
        );
    }
}
