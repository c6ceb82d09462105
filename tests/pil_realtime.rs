//! Issue 11's realtime must-show, as written: `host-sim pil --board stm32f405 --mode realtime
//! --controller coordinated --duration 10 --out C` stays bounded, with the cart and angle rms
//! errors within 10 % of lockstep's (`host-sim run`, byte-identical to lockstep PIL) as the
//! median of three runs, and reports the target's stale samples and overruns and the host's measured latencies.
//!
//! Wall-clock real time on a shared machine: the target's tick asks for each sample, the plant
//! applies each command when it arrives (`tests/delay_margin.rs`: within 1.4 ms the loop keeps
//! its errors within 10 %), QEMU and this process run SCHED_FIFO on one CPU. Load-sensitive
//! (see the README for the spread measured); it fails when the loop degrades, e.g. with the
//! commands a period late or the host-paced mode.

use fip_host_sim::firmware_image;
use fip_host_sim::pil::qemu::Machine;
use fip_tests::pil::scratch;
use serde_json::Value;

fn summary(dir: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn the_realtime_coordinated_run_stays_bounded_within_10_percent_of_lockstep() {
    let elf = firmware_image::locate_for(Machine::Stm32f405, None).unwrap();
    let bin = fip_tests::host_sim_bin();
    let (c, b) = (scratch("rt-C"), scratch("rt-B"));
    let run = |args: &[&str]| {
        let out = std::process::Command::new(&bin)
            .args(args)
            .env(firmware_image::STM32_ELF_ENV, &elf)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        text
    };
    let args = ["--controller", "coordinated", "--duration", "10", "--out"];
    run(&[&["run"][..], &args, &[b.to_str().unwrap()]].concat());
    let l = summary(&b);
    // Wall-clock real time on a shared 2-core VM: a single run is one realisation of the
    // quantisation dither, and one command later than the actuation instant, or a burst of
    // periods the hypervisor took away, changes the rest of it (measured: x 1.117 with 0
    // periods held and one command at 1.5 ms; x 1.12 with a burst of 25 held; 0.99-1.03 in
    // most runs). So three runs: every one must stay bounded, and the median of each error
    // ratio must be within 10 % of lockstep's. A loop late by design fails all three.
    const RUNS: usize = 3;
    let keys = ["rms_x_err_m", "rms_theta_err_rad"];
    let mut ratios = [[0.0f64; RUNS]; 2];
    let mut s = Value::Null;
    for attempt in 0..RUNS {
        let rt = run(&[
            &["pil", "--board", "stm32f405", "--mode", "realtime"][..],
            &args,
            &[c.to_str().unwrap()],
        ]
        .concat());
        println!("{rt}");
        s = summary(&c);
        let paced = &s["realtime_target_paced"];
        assert_eq!(s["verdict"], "completed", "{s:#}");
        assert_eq!(s["diverged"], false);
        for (r, key) in ratios.iter_mut().zip(keys) {
            r[attempt] = s[key].as_f64().unwrap() / l[key].as_f64().unwrap();
        }
        println!(
            "run {}: x {:.3}, theta {:.3} of lockstep; scheduling {}; first command {} us; \
             latency {}; held {}, stale {}, overruns {}",
            attempt + 1,
            ratios[0][attempt],
            ratios[1][attempt],
            s["realtime_scheduling"],
            paced["first_command_us"],
            paced["latency_us"],
            paced["periods_held"],
            s["stale_samples"],
            s["overruns"]
        );
    }
    for (r, key) in ratios.iter_mut().zip(keys) {
        r.sort_by(f64::total_cmp);
        let median = r[RUNS / 2];
        println!("{key}: realtime / lockstep, median of {RUNS} = {median:.3} ({r:.3?})");
        assert!((median - 1.0).abs() <= 0.10, "{key}: ratios {r:.3?}");
    }
    let paced = &s["realtime_target_paced"];
    // The target's counts and the host's measured latencies are reported.
    for key in ["stale_samples", "overruns", "target_ticks"] {
        assert!(s[key].is_u64(), "{key}: {s:#}");
    }
    assert!(s["target_ticks"].as_u64().unwrap() >= 5000);
    assert_eq!(s["pil_mode"], "realtime");
    assert_eq!(s["realtime_pace"], "target");
    let n = paced["latency_us"]["n"].as_u64().unwrap();
    assert!(n > 4900, "{paced:#}");
    for q in ["min", "p50", "p90", "p99", "max"] {
        assert!(paced["latency_us"][q].is_u64(), "{q}: {paced:#}");
    }
    assert!(s["uart_time_per_period_s"].as_f64().unwrap() <= 0.001);
}
