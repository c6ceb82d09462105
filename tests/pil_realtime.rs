//! Real-time tier (`.ci/realtime`): `host-sim pil --board stm32f405 --mode realtime --controller
//! coordinated --duration 10 --out C` stays bounded, with the cart and angle rms errors within
//! 10 % of lockstep's (`host-sim run`, byte-identical to lockstep PIL) as the median of three
//! runs, and reports the target's stale samples and overruns and the host's measured latencies.
//!
//! Judged only where it was measured: each run first calibrates this host's byte path (the
//! request-to-command latency less the step's own time, `pil::calibrate`), and a host whose p99
//! is over the 1.4 ms budget is refused (exit 5, the figures in summary.json): the test then says "not
//! judged on this host" with those figures and ends, neither passing the loop nor failing it.
//! The calibration measures the host, not the loop: a loop late by design (commands held back,
//! a slow step) on a fast host runs, and fails here.

use fip_host_sim::firmware_image;
use fip_host_sim::pil::qemu::Machine;
use fip_host_sim::pil::COMMAND_LATENCY_BUDGET_S;
use fip_host_sim::realtime::EXIT_CANNOT_MEET_BUDGET;
use fip_tests::pil::scratch;
use fip_tests::realtime_tier::{fail, machine_line, machine_to_blame};
use serde_json::Value;

fn summary(dir: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

#[test]
#[ignore = "real-time tier: bash .ci/realtime"]
fn the_realtime_coordinated_run_stays_bounded_within_10_percent_of_lockstep() {
    let elf = firmware_image::locate_for(Machine::Stm32f405, None).unwrap();
    let bin = fip_tests::host_sim_bin();
    let (c, b) = (scratch("rt-C"), scratch("rt-B"));
    let run = |args: &[&str]| {
        std::process::Command::new(&bin)
            .args(args)
            .env(firmware_image::STM32_ELF_ENV, &elf)
            .output()
            .unwrap()
    };
    // The rig the board drives: its 10 V / 1 N full scale for `run` as for the board.
    let params = firmware_image::workspace_root().join("host-sim/params/stm32f405.toml");
    let params = params.to_str().unwrap();
    let args = [
        "--params",
        params,
        "--controller",
        "coordinated",
        "--duration",
        "10",
        "--out",
    ];
    let o = run(&[&["run"][..], &args, &[b.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let l = summary(&b);
    let budget_us = COMMAND_LATENCY_BUDGET_S * 1e6;
    // Wall-clock real time on a shared 2-core VM: a single run is one realisation of the
    // quantisation dither, and one command later than the actuation instant, or a burst of
    // periods the hypervisor took away, changes the rest of it (measured: x 1.117 with 0
    // periods held and one command at 1.5 ms; x 1.12 with a burst of 25 held; 0.99-1.03 in
    // most runs). So three runs: every one must stay bounded, and the median of each error
    // ratio must be within 10 % of lockstep's. A loop late by design fails all three.
    const RUNS: usize = 3;
    let keys = ["rms_x_err_m", "rms_theta_err_rad"];
    let mut ratios = [[0.0f64; RUNS]; 2];
    let mut machines = Vec::new();
    for attempt in 0..RUNS {
        let o = run(&[
            &["pil", "--board", "stm32f405", "--mode", "realtime"][..],
            &args,
            &[c.to_str().unwrap()],
        ]
        .concat());
        let (out, err) = (
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
        );
        println!("{out}");
        let s = summary(&c);
        let cal = &s["realtime_calibration"];
        // A period whose command never came makes it "inf".
        let path_p99 = cal["path_us"]["p99"].as_f64().unwrap_or(f64::INFINITY);
        if o.status.code() == Some(i32::from(EXIT_CANNOT_MEET_BUDGET)) {
            // The refusal is the calibration's, by its own figure, and nothing was run.
            assert_eq!(s["verdict"], "refused", "{s:#}");
            assert!(path_p99 > budget_us, "refused at p99 {path_p99} us: {s:#}");
            assert!(!c.join("run.csv").exists());
            println!(
                "NOT JUDGED ON THIS HOST (run {} of {RUNS}): {}\ncalibration: {cal:#}",
                attempt + 1,
                s["refused"].as_str().unwrap_or("?")
            );
            return;
        }
        assert!(o.status.success(), "{out}\n{err}");
        // A judged run was calibrated within the budget.
        assert!(path_p99 <= budget_us, "{cal:#}");
        assert_eq!(cal["refused"], false);
        machines.push(s.clone());
        // The run kept every CPU busy over the calibration and the run (QEMU's threads
        // preempting the keepers), as HIL does.
        let kept = &s["cpu_keepers"];
        assert!(
            kept["cpus"].as_array().is_some_and(|c| !c.is_empty()),
            "no CPU keepers: {kept}"
        );
        let paced = &s["realtime_target_paced"];
        // A real-time criterion that fails says whose the failure is (the machine's steal, or
        // the loop).
        let check = |ok: bool, what: &str| {
            if !ok {
                fail(&format!("run {}: {what}: {s:#}", attempt + 1), &s);
            }
        };
        check(s["verdict"] == "completed", "verdict not completed");
        check(s["diverged"] == false, "diverged");
        for (r, key) in ratios.iter_mut().zip(keys) {
            r[attempt] = s[key].as_f64().unwrap() / l[key].as_f64().unwrap();
        }
        let ticks = u(&s["target_ticks"]);
        let (stale, overruns) = (u(&s["stale_samples"]), u(&s["overruns"]));
        let (held, missed) = (u(&paced["periods_held"]), u(&paced["requests_missed"]));
        println!(
            "run {}: x {:.3}, theta {:.3} of lockstep; calibration: byte path p50 {:.0} us, p99 \
             {:.0} us; scheduling {}; first command {} us; latency {}; held {held}, missed \
             {missed}, stale {stale}, overruns {overruns} of {ticks} ticks; {}",
            attempt + 1,
            ratios[0][attempt],
            ratios[1][attempt],
            cal["path_us"]["p50"].as_f64().unwrap(),
            path_p99,
            s["realtime_scheduling"],
            paced["first_command_us"],
            paced["latency_us"],
            machine_line(&s),
        );
        // The target's counts: one tick a period from the configuration to the end (the
        // plant's 5,001 periods and the few of the start and the end), every stale tick seen by
        // the host as a held period or a missed request (or period 0, which waits for its
        // command), and overruns (a step over its budget, or still running at the next tick)
        // within 0.1 % of the ticks.
        check((5000..=5020).contains(&ticks), &format!("{ticks} ticks"));
        check(
            stale <= held + missed + 1,
            "stale ticks the host did not see",
        );
        check(
            overruns <= ticks / 1000,
            &format!("{overruns} target overruns"),
        );
        assert_eq!(s["pil_mode"], "realtime");
        assert_eq!(s["realtime_pace"], "target");
        // The host's latencies: one per period answered in time, ordered, the median within
        // the budget.
        let lat = &paced["latency_us"];
        let n = u(&lat["n"]);
        assert_eq!(n, u(&paced["commands_on_time"]), "{paced:#}");
        check(n > 4900, &format!("only {n} commands on time"));
        let q: Vec<u64> = ["min", "p50", "p90", "p99", "max"]
            .iter()
            .map(|k| u(&lat[*k]))
            .collect();
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{lat}");
        check(
            (q[1] as f64) <= budget_us,
            &format!("latency p50 {} us over the budget", q[1]),
        );
        assert!(s["uart_time_per_period_s"].as_f64().unwrap() <= 0.001);
    }
    for (r, key) in ratios.iter_mut().zip(keys) {
        r.sort_by(f64::total_cmp);
        let median = r[RUNS / 2];
        println!("{key}: realtime / lockstep, median of {RUNS} = {median:.3} ({r:.3?})");
        if (median - 1.0).abs() > 0.10 {
            let blame = machines.iter().filter(|s| machine_to_blame(s)).count();
            let steal: Vec<_> = machines.iter().map(machine_line).collect();
            if blame * 2 > RUNS {
                panic!(
                    "{key}: ratios {r:.3?}\nRETRY ALLOWED: the machine, not the loop: steal above \
                     the limit in {blame} of {RUNS} runs with their CPUs busy: {steal:#?}"
                );
            }
            panic!("{key}: ratios {r:.3?}: the loop's (the machine: {steal:#?})");
        }
    }
}
