//! The plant's per-period interface as the loop runners use it: reset, seeding, sample times,
//! encoder quantisation, saturation, zero-order hold and y3's feedthrough, the open-loop CLI.

use fip_host_sim::cli::common::{PlantArg, ScenarioArgs};
use fip_host_sim::plant::{Plant, PlantKind};
use fip_host_sim::Params;

fn noisy() -> Params {
    let mut p = Params::nominal();
    p.sensors.accel_noise_m_s2 = 0.2;
    p
}

fn run(plant: &mut Plant, periods: u32) -> Vec<(u64, f32, f32, f32)> {
    (0..periods)
        .map(|k| {
            let s = plant.sample(k);
            let u = if k % 50 < 25 { 2.0 } else { -2.0 };
            plant.apply(u, 0.1 * u);
            plant.advance();
            (s.t_us, s.y1_m, s.y2_rad, s.y3_m_s2)
        })
        .collect()
}

#[test]
fn runs_are_reproducible_and_seeded() {
    let p = noisy();
    let mut a = Plant::new(&p, PlantKind::Flexible).unwrap();
    let mut b = Plant::new(&p, PlantKind::Flexible).unwrap();
    a.reset(0.1);
    b.reset(0.1);
    let (ra, rb) = (run(&mut a, 300), run(&mut b, 300));
    assert_eq!(ra, rb, "same seed, same bits");
    // reset re-seeds: the same run again.
    a.reset(0.1);
    assert_eq!(run(&mut a, 300), ra);
    // another seed: other noise, kept across reset.
    a.set_seed(99);
    a.reset(0.1);
    let rc = run(&mut a, 300);
    assert_ne!(rc, ra);
    a.reset(0.1);
    assert_eq!(run(&mut a, 300), rc);
    assert_eq!(ra[0].0, 0);
    assert_eq!(ra[299].0, 299 * 2000);
    assert!((a.t_s() - 0.6).abs() < 1e-12);
}

#[test]
fn encoders_are_quantised_and_switchable() {
    let mut p = Params::nominal();
    let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
    plant.reset(0.1);
    for (_, y1, y2, _) in run(&mut plant, 200) {
        let c1 = y1 as f64 / p.sensors.cart_m_per_count;
        let c2 = y2 as f64 / p.sensors.angle_rad_per_count;
        assert!((c1 - c1.round()).abs() < 1e-3 && (c2 - c2.round()).abs() < 1e-3);
    }
    p.sensors.quantize = false;
    let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
    plant.reset(0.1);
    let s = plant.sample(0);
    assert_eq!(s.y2_rad, 0.1f32);
}

#[test]
fn inputs_are_saturated_held_and_feed_through_to_y3() {
    let mut p = Params::nominal();
    p.limits.u1_max_v = 10.0;
    p.limits.u2_max_n = 1.0;
    let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
    plant.reset(0.0);
    plant.apply(50.0, -3.0);
    let o = plant.observe();
    assert_eq!((o.u1_v, o.u2_n), (10.0, -1.0));
    plant.apply(f64::NAN, f64::INFINITY);
    assert_eq!((plant.observe().u1_v, plant.observe().u2_n), (0.0, 0.0));
    // y3 has direct feedthrough: the sample reads the input held now.
    let y_zero = plant.sample(0).y3_m_s2;
    plant.apply(5.0, 0.0);
    let y_push = plant.sample(0).y3_m_s2;
    let lin = Plant::linearize(&p, PlantKind::Flexible).unwrap();
    let expected = lin.d[(2, 0)] * 5.0;
    assert!(
        ((y_push - y_zero) as f64 - expected).abs() < 1e-4 * expected.abs(),
        "{y_push} {expected}"
    );
    // Upright at rest with no input stays at rest (equilibrium), for both plants.
    for kind in [PlantKind::Flexible, PlantKind::Rigid] {
        let mut plant = Plant::new(&p, kind).unwrap();
        plant.reset(0.0);
        for _ in 0..100 {
            plant.advance();
        }
        let o = plant.observe();
        assert_eq!((o.x_m, o.theta_rad, o.tip_w_m), (0.0, 0.0, 0.0));
    }
}

#[test]
fn a_tilted_pendulum_falls_toward_its_tilt_and_the_cart_recoils() {
    for kind in [PlantKind::Flexible, PlantKind::Rigid] {
        let mut plant = Plant::new(&Params::nominal(), kind).unwrap();
        plant.reset(0.1);
        for _ in 0..100 {
            plant.apply(0.0, 0.0);
            plant.advance();
        }
        let o = plant.observe();
        assert!(
            o.theta_rad > 0.13 && o.thetadot_rad_s > 0.0,
            "{kind:?}: {o:?}"
        );
        assert!(o.x_m < 0.0, "{kind:?}: the cart moves the other way: {o:?}");
    }
}

#[test]
fn open_loop_cli_writes_run_csv() {
    let dir = std::env::temp_dir().join(format!("fip-plant-open-loop-{}", std::process::id()));
    let args = ScenarioArgs {
        plant: PlantArg::Flexible,
        params: None,
        theta0_deg: 5.0,
        duration: 0.5,
        seed: None,
        out: dir.clone(),
        ..Default::default()
    };
    fip_host_sim::cli::run::run_open_loop(&args).unwrap();
    let text = std::fs::read_to_string(dir.join("run.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "t_s",
        "x_m",
        "theta_rad",
        "xdot_m_s",
        "thetadot_rad_s",
        "y1_m",
        "y2_rad",
        "y3_m_s2",
        "u1_v",
        "u2_n",
        "energy_j",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 250);
    assert!((rows[0][2] - 5f64.to_radians()).abs() < 1e-15);
    // Energy only falls (back-EMF damping on the cart, no input).
    let e = header.iter().position(|c| *c == "energy_j").unwrap();
    assert!(rows.windows(2).all(|w| w[1][e] <= w[0][e] + 1e-12));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn plant_info_json_has_the_parameters_modes_and_linearisation() {
    let p = Params::nominal();
    let v = fip_host_sim::cli::plant_info::info(&p, PlantKind::Flexible).unwrap();
    // The parameters with the TOML's structure.
    assert_eq!(v["beam"]["ei_nm2"], 2.0);
    assert_eq!(v["actuator"]["a1_n_per_v"], 1.72);
    assert_eq!(v["gravity_m_s2"], 9.81);
    let hz = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (clamped, free) = (hz("clamped_modes_hz"), hz("free_modes_hz"));
    assert_eq!((clamped.len(), free.len()), (3, 3));
    assert!(clamped.windows(2).all(|w| w[0] < w[1]) && free.windows(2).all(|w| w[0] < w[1]));
    let lin = &v["linear"];
    let states: Vec<&str> = lin["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(
        states,
        [
            "x_m",
            "theta_rad",
            "q1",
            "q2",
            "q3",
            "xdot_m_s",
            "thetadot_rad_s",
            "qdot1",
            "qdot2",
            "qdot3"
        ]
    );
    assert_eq!(lin["inputs"].as_array().unwrap().len(), 2);
    assert_eq!(lin["outputs"].as_array().unwrap().len(), 3);
    let shape = |k: &str| {
        let rows = lin[k].as_array().unwrap();
        (rows.len(), rows[0].as_array().unwrap().len())
    };
    assert_eq!(
        (shape("A"), shape("B"), shape("C"), shape("D")),
        ((10, 10), (10, 2), (3, 10), (3, 2))
    );
    // Round trip: the parameters in the JSON load back to the same plant.
    let mut map = v.as_object().unwrap().clone();
    for k in [
        "clamped_modes_hz",
        "free_modes_hz",
        "linear",
        "plant",
        "substeps_per_period",
        "fastest_pole_rad_s",
    ] {
        map.remove(k);
    }
    let back: Params = serde_json::from_value(serde_json::Value::Object(map)).unwrap();
    assert_eq!(back, p);
    let rigid = fip_host_sim::cli::plant_info::info(&p, PlantKind::Rigid).unwrap();
    assert_eq!(rigid["linear"]["A"].as_array().unwrap().len(), 4);
    assert_eq!(rigid["clamped_modes_hz"].as_array().unwrap().len(), 0);
}
