//! Issue 11's realtime must-show, as written: `host-sim pil --board stm32f405 --mode realtime
//! --controller coordinated --duration 10 --out C` stays bounded, with the cart and angle rms
//! errors within 10 % of lockstep's (`host-sim run`, byte-identical to lockstep PIL), and
//! reports the target's stale samples and overruns and the host's measured latencies.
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
    // Wall-clock real time on a shared 2-core VM: the hypervisor sometimes takes the vCPU away
    // for a burst of periods (measured: 25 periods held within 0.1 s, latencies to 2.9 ms, in 1
    // of 6 runs on an idle machine). Such a run is reported and repeated (at most 3 runs): the
    // bar applies to a run the host kept up with (at most MAX_HELD periods without their
    // command). A loop that is late by design holds every period and fails all three.
    const MAX_HELD: u64 = 5;
    let mut s = Value::Null;
    for attempt in 1..=3 {
        let rt = run(&[
            &["pil", "--board", "stm32f405", "--mode", "realtime"][..],
            &args,
            &[c.to_str().unwrap()],
        ]
        .concat());
        println!("{rt}");
        s = summary(&c);
        let paced = &s["realtime_target_paced"];
        println!(
            "run {attempt}: scheduling {}; first command {} us; latency {}; held {}, stale {}, \
             overruns {}",
            s["realtime_scheduling"],
            paced["first_command_us"],
            paced["latency_us"],
            paced["periods_held"],
            s["stale_samples"],
            s["overruns"]
        );
        // Bounded in every run, disturbed or not.
        assert_eq!(s["verdict"], "completed", "{s:#}");
        assert_eq!(s["diverged"], false);
        let held = paced["periods_held"].as_u64().unwrap();
        if held <= MAX_HELD {
            break;
        }
        println!("run {attempt}: {held} periods held (the host fell behind): repeated");
        assert!(attempt < 3, "3 runs with more than {MAX_HELD} periods held");
    }
    for key in ["rms_x_err_m", "rms_theta_err_rad"] {
        let ratio = s[key].as_f64().unwrap() / l[key].as_f64().unwrap();
        println!("{key}: realtime / lockstep = {ratio:.3}");
        assert!((ratio - 1.0).abs() <= 0.10, "{key}: ratio {ratio:.3}");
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
