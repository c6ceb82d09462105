//! Realtime HIL from the command line: the pacer really keeps wall time, the deadline counters
//! add up and decide the exit code, a stalled controller fails the verdict, and SIGINT/SIGTERM
//! end a run cleanly (rows so far, summary saying interrupted, node ended, no shared memory
//! left, exit 130/143).

use fip_tests::{host_sim_bin, iox_leftovers, out_dir, summary, unique_rig, Proc};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn hil(service: &str, prefix: &str, out: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(host_sim_bin());
    c.args(["hil", "--controller", "coordinated", "--mode", "realtime"])
        .args(["--service", service, "--iox-prefix", prefix])
        .arg("--out")
        .arg(out)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Processes whose command line names `service` (the node a run started, if still there).
fn processes_of(service: &str) -> Vec<String> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains(service) && cmd.contains("controller") && !cmd.contains("hil ") {
            found.push(format!("{}: {cmd}", e.file_name().to_string_lossy()));
        }
    }
    found
}

fn u(s: &serde_json::Value, k: &str) -> u64 {
    s[k].as_u64().unwrap_or_else(|| panic!("{k} missing: {s}"))
}

#[test]
fn realtime_keeps_wall_time_and_its_counters_decide_the_exit() {
    let (service, prefix) = unique_rig("rtwall");
    let out = out_dir("rtwall");
    let t0 = Instant::now();
    let o = Proc(Some(
        hil(&service, &prefix, &out, &["--link-only", "--duration", "2"])
            .spawn()
            .unwrap(),
    ))
    .wait(Duration::from_secs(60));
    let wall = t0.elapsed().as_secs_f64();
    let s = summary(&out);
    // 1000 periods of 2 ms: a pacer that never sleeps would take a few ms.
    let run_wall = s["wall_s"].as_f64().unwrap();
    assert!(
        (1.99..2.3).contains(&run_wall),
        "the 2 s run took {run_wall} s of wall time"
    );
    assert!(wall >= 2.0, "the process took {wall} s");
    assert_eq!(s["hil_mode"], "realtime");
    assert_eq!(u(&s, "link_samples"), 1000);
    let (answered, misses, on_overrun) = (
        u(&s, "link_answered"),
        u(&s, "controller_misses"),
        u(&s, "misses_on_overrun"),
    );
    assert_eq!(answered + misses + on_overrun, 1000, "{s}");
    assert_eq!(u(&s, "absent_periods"), 0);
    assert!(u(&s, "plant_overruns") >= on_overrun);
    // Misses are in the round-trip percentiles at their time-out value.
    assert_eq!(s["round_trip_us"]["count"], 1000);
    assert_eq!(
        s["round_trip_answered_us"]["count"].as_u64().unwrap(),
        answered
    );
    assert_eq!(s["max_miss_rate"], 0.001);
    let pass = misses as f64 / 1000.0 <= 0.001 && u(&s, "plant_overruns") as f64 / 1000.0 <= 0.001;
    assert_eq!(
        s["deadline_verdict"],
        if pass { "pass" } else { "fail" },
        "{s}"
    );
    assert_eq!(
        o.status.code(),
        Some(if pass { 0 } else { 3 }),
        "{}",
        stderr(&o)
    );
    assert!(stderr(&o).contains("controller misses"), "{}", stderr(&o));
    eprintln!(
        "2 s realtime: {misses} controller misses, {} plant overruns, round trip p50 {} us",
        u(&s, "plant_overruns"),
        s["round_trip_us"]["p50"]
    );
    assert!(iox_leftovers(&prefix).is_empty());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_stalled_controller_fails_the_deadline_verdict() {
    let (service, prefix) = unique_rig("rtstall");
    let out = out_dir("rtstall");
    let mut node = Command::new(host_sim_bin());
    node.args(["controller", "--mode", "coordinated", "--once"])
        .args(["--service", &service, "--iox-prefix", &prefix])
        .args(["--fault-stall-at", "200"])
        .stderr(Stdio::null());
    let node = Proc(Some(node.spawn().unwrap()));
    let o = Proc(Some(
        hil(
            &service,
            &prefix,
            &out,
            &[
                "--attach",
                "--link-only",
                "--duration",
                "1",
                "--max-consecutive-misses",
                "100000",
                // Releases count as on time unless 100 ms late, so that the misses of the
                // stalled node are charged to it even on a loaded test machine.
                "--plant-slack-us",
                "100000",
            ],
        )
        .spawn()
        .unwrap(),
    ))
    .wait(Duration::from_secs(60));
    let s = summary(&out);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert_eq!(s["deadline_verdict"], "fail");
    assert!(
        stderr(&o).contains("controller miss rate"),
        "{}",
        stderr(&o)
    );
    // Samples 200..499 unanswered: charged to the controller (or, for a late release, apart);
    // a few before 200 may have missed too on a loaded machine.
    let missed = u(&s, "controller_misses") + u(&s, "misses_on_overrun");
    assert!((300..=310).contains(&missed), "{s}");
    assert!(u(&s, "controller_misses") >= 300, "{s}");
    assert_eq!(u(&s, "link_answered") + missed, 500, "{s}");
    drop(node); // SIGKILL: the stalled node cannot clean up after itself
    let config = fip_host_sim::hil::services::iox_config(&prefix).unwrap();
    assert!(fip_host_sim::hil::services::cleanup_dead_nodes(&config) >= 1);
    drop(fip_host_sim::hil::services::DomainGuard::new(&config));
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}

fn interrupted(sig: &str, code: i32, tag: &str) {
    let (service, prefix) = unique_rig(tag);
    let out = out_dir(tag);
    let p = Proc(Some(
        hil(&service, &prefix, &out, &["--duration", "20"])
            .spawn()
            .unwrap(),
    ));
    std::thread::sleep(Duration::from_millis(2500));
    if processes_of(&service).is_empty() {
        let o = p.wait(Duration::from_secs(5));
        panic!(
            "the run's controller node is not running; the run: {:?} {}",
            o.status,
            stderr(&o)
        );
    }
    let t_sig = Instant::now();
    p.signal(sig);
    let o = p.wait(Duration::from_secs(20));
    let took = t_sig.elapsed();
    assert_eq!(o.status.code(), Some(code), "{}", stderr(&o));
    assert!(took < Duration::from_secs(3), "took {took:?} to stop");
    let s = summary(&out);
    assert_eq!(s["interrupted"], true, "{s}");
    assert_eq!(s["completed"], false);
    assert_eq!(s["verdict"], "interrupted");
    assert!(s["diverged"].is_null(), "{s}");
    let t = s["t_reached_s"].as_f64().unwrap();
    assert!((0.3..2.6).contains(&t), "t_reached_s {t}");
    let csv = std::fs::read_to_string(out.join("run.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    assert_eq!(
        rows as f64,
        (t / 0.002).round() + 1.0,
        "rows vs t_reached_s {t}"
    );
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("INTERRUPTED"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    assert!(
        processes_of(&service).is_empty(),
        "{:?}",
        processes_of(&service)
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sigint_ends_a_realtime_run_cleanly_with_exit_130() {
    interrupted("-INT", 130, "sigint");
}

#[test]
fn sigterm_ends_a_realtime_run_cleanly_with_exit_143() {
    interrupted("-TERM", 143, "sigterm");
}

/// The pid of the controller node a run started (its command line names the run's service).
fn node_pid(service: &str) -> Option<String> {
    processes_of(service)
        .first()
        .and_then(|l| l.split(':').next())
        .map(str::to_string)
}

#[test]
fn a_spawned_controller_killed_mid_run_is_restarted_and_answers_again() {
    let (service, prefix) = unique_rig("respawn");
    let out = out_dir("respawn");
    let p = Proc(Some(
        hil(
            &service,
            &prefix,
            &out,
            &[
                "--link-only",
                "--duration",
                "4",
                "--restart-wait-s",
                "3",
                "--max-miss-rate",
                "1",
            ],
        )
        .spawn()
        .unwrap(),
    ));
    std::thread::sleep(Duration::from_millis(1500));
    let pid = node_pid(&service).expect("the run's node is running");
    assert!(Command::new("kill")
        .args(["-KILL", &pid])
        .status()
        .unwrap()
        .success());
    let o = p.wait(Duration::from_secs(30));
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("died"), "{err}");
    assert!(err.contains("restarted the controller node"), "{err}");
    assert!(err.contains("resynchronising"), "{err}");
    let s = summary(&out);
    assert_eq!(u(&s, "link_respawns"), 1, "{s}");
    assert_eq!(u(&s, "link_reconnects"), 1, "{s}");
    // The plant's time ran on (2000 periods in 4 s), the safe output held meanwhile, and the
    // new node answered most of what came after.
    assert_eq!(u(&s, "link_samples"), 2000);
    let absent = u(&s, "absent_periods");
    assert!(absent > 0, "{s}");
    let after = u(&s, "link_answered_since_reconnect");
    assert!(after > 500, "only {after} answered after the restart: {s}");
    let run_wall = s["wall_s"].as_f64().unwrap();
    assert!(
        (3.99..4.5).contains(&run_wall),
        "wall {run_wall} s: the plant's time stopped"
    );
    assert!(
        iox_leftovers(&prefix).is_empty(),
        "{:?}",
        iox_leftovers(&prefix)
    );
    assert!(processes_of(&service).is_empty());
    eprintln!("respawn: {absent} periods without a controller, {after} answered after");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sigint_ends_an_in_process_run_cleanly_too() {
    let out = out_dir("runint");
    let p = Proc(Some(
        Command::new(host_sim_bin())
            .args(["run", "--controller", "decentralized", "--duration", "900"])
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    std::thread::sleep(Duration::from_millis(1000));
    p.signal("-INT");
    let o = p.wait(Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["interrupted"], true);
    let t = s["t_reached_s"].as_f64().unwrap();
    assert!(t > 0.0 && t < 900.0, "{t}");
    let rows = std::fs::read_to_string(out.join("run.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows as f64, (t / 0.002).round() + 1.0);
    let _ = std::fs::remove_dir_all(&out);
}
