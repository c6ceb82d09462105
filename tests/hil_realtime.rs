//! Realtime HIL from the command line.
//!
//! In the gate (event-driven, no wall-clock figure asserted): SIGINT/SIGTERM end a realtime run
//! cleanly (rows so far, summary saying interrupted, node ended, no shared memory left, exit
//! 130/143), and an in-process run likewise.
//!
//! In the real-time tier (`bash .ci/realtime`, `#[ignore]`d in the gate), with criteria that
//! can fail, each run keeping its CPUs busy and reporting the machine over it (steal,
//! interrupts, the wake-up probe's lateness) beside its figures: a coordinated 20 s run under
//! SCHED_FIFO keeps wall time and its deadlines (at most 0.1 % controller misses and 0.1 % plant
//! overruns: the run's own verdict, exit 0); a controller late by design (a test controller that
//! answers 1.3 ms after each sample) fails it whatever the machine did; a stalled controller
//! fails the deadline verdict; a killed controller is restarted while the plant's time runs on.
//! When a criterion fails and the run measured the machine at fault (steal above
//! `realtime::machine::STEAL_SHARE_LIMIT` with its CPUs busy, or wake-up probe lateness above
//! `realtime::probe::LATE_SHARE_LIMIT`), the test says `RETRY ALLOWED` (the machine, not the
//! loop); `.ci/realtime` then runs it once more.

use fip_tests::realtime_tier::{fail, fifo_permitted, machine_line};
use fip_tests::{host_sim_bin, iox_leftovers, out_dir, summary, unique_rig, Proc};
use std::io::BufRead;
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
#[ignore = "real-time tier: bash .ci/realtime"]
fn a_realtime_run_keeps_wall_time_and_its_deadlines() {
    if !fifo_permitted() {
        println!(
            "NOT JUDGED ON THIS HOST: SCHED_FIFO is not permitted here (no CAP_SYS_NICE), and \
             a realtime run without it is at the mercy of every other task"
        );
        return;
    }
    let (service, prefix) = unique_rig("rtwall");
    let out = out_dir("rtwall");
    // 10,001 periods (t = 0 to 20 s): 20 s from the first release to the last.
    const SPAN_S: f64 = 20.0;
    const PERIODS: u64 = 10_001;
    let o = Proc(Some(
        hil(
            &service,
            &prefix,
            &out,
            &["--duration", "20", "--rt-priority", "50"],
        )
        .spawn()
        .unwrap(),
    ))
    // A time-out that only catches a hang (the run takes 20 s).
    .wait(Duration::from_secs(120));
    let s = summary(&out);
    let (misses, overruns) = (u(&s, "controller_misses"), u(&s, "plant_overruns"));
    let wall = s["realtime_release_span_s"].as_f64().unwrap_or(f64::NAN);
    let jitter = &s["period_jitter_us"];
    println!(
        "20 s realtime coordinated, SCHED_FIFO 50: {misses} controller misses, {overruns} plant \
         overruns of {} periods, releases over {wall:.4} s, release lateness p99 {} us, max {} \
         us; exit {:?}; CPU keepers {}; {}",
        u(&s, "link_samples"),
        jitter["p99"],
        jitter["max"],
        o.status.code(),
        s["cpu_keepers"],
        machine_line(&s)
    );
    assert_eq!(s["hil_mode"], "realtime");
    assert_eq!(u(&s, "link_samples"), PERIODS, "{s}");
    assert!(s["machine"]["interval_s"].as_f64().unwrap() > 19.0, "{s}");
    // The run kept its CPUs as the build's default says (host-sim is built with this test's
    // profile, tests/lib.rs): spinning throughout in a debug build, left to idle in a release
    // build, where the keepers cost more steal than they saved (docs/hil.md).
    let keeping = if cfg!(debug_assertions) {
        "always"
    } else {
        "off"
    };
    assert_eq!(s["cpu_keepers"]["keeping"], keeping, "{}", s["cpu_keepers"]);
    let kept = s["cpu_keepers"]["cpus"].as_array().map_or(0, Vec::len);
    if keeping == "always" {
        assert!(kept >= 1, "no CPU keepers: {}", s["cpu_keepers"]);
    }
    // The criteria: the run's own verdict at 0.1 % (at most 10 misses and 10 overruns), and
    // its releases over 20 s of wall time to 0.1 % (a pacer that drifts, or stops while it
    // waits, takes longer; one that does not wait takes a fraction).
    if !(0.999 * SPAN_S..=1.001 * SPAN_S).contains(&wall) {
        fail(
            &format!("the releases of the 20 s run took {wall} s of wall time"),
            &s,
        );
    }
    if misses > PERIODS / 1000 || overruns > PERIODS / 1000 {
        fail(
            &format!("{misses} controller misses, {overruns} plant overruns of {PERIODS}"),
            &s,
        );
    }
    assert_eq!(s["deadline_verdict"], "pass", "{s}");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(iox_leftovers(&prefix).is_empty());
    let _ = std::fs::remove_dir_all(&out);
}

/// A controller late by design, in this process: it takes the controller's seat on `service`,
/// answers the plant's hello with the spec the plant asks for, and answers every sample with a
/// zero command `delay` after it arrived (a step that takes that long), until the plant ends.
fn late_controller(service: &str, prefix: &str, delay: Duration) -> std::thread::JoinHandle<u64> {
    use fip_host_sim::hil::frame::{
        CommandFrame, FrameHeader, FLAG_END, FLAG_HELLO, FLAG_WAKE_EVENT,
    };
    use fip_host_sim::hil::services::{self, Endpoint, Frame};
    let (service, prefix) = (service.to_string(), prefix.to_string());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let t = std::thread::spawn(move || {
        let config = services::iox_config(&prefix).unwrap();
        // Dropped last: removes the domain's files once this side is gone too.
        let _domain = services::DomainGuard::new(&config);
        let node = services::create_node(&config, "fip-late-test-controller").unwrap();
        let svc = services::Services::open(&node, &service).unwrap();
        let mut ep = Endpoint::controller(&svc, &service, "late test controller")
            .map_err(|e| e.into_error())
            .unwrap();
        ready_tx.send(()).unwrap();
        let mut answered = 0u64;
        // A time-out that only catches a hang (the plant's end frame ends this loop).
        let give_up = Instant::now() + Duration::from_secs(60);
        while Instant::now() < give_up {
            // A poll interval, not a figure: the loop looks at the clock above every 10 ms.
            let Some(f) = ep
                .receive_until(Instant::now() + Duration::from_millis(10))
                .unwrap()
            else {
                continue;
            };
            let h = f.header;
            ep.wake = if h.flags & FLAG_WAKE_EVENT != 0 {
                fip_host_sim::hil::Wake::Event
            } else {
                fip_host_sim::hil::Wake::BusyPoll
            };
            if h.flags & FLAG_END != 0 {
                break;
            }
            let hello = h.flags & FLAG_HELLO != 0;
            if !hello {
                // The step that takes too long: the lateness this test is about, by design
                // (a spin, as a slow controller step would be).
                let until = Instant::now() + delay;
                while Instant::now() < until {
                    std::hint::spin_loop();
                }
            }
            let mut out = CommandFrame {
                header: FrameHeader {
                    session: h.session,
                    seq: h.seq,
                    flags: h.flags & (FLAG_WAKE_EVENT | FLAG_HELLO),
                    pid: std::process::id(),
                    ..FrameHeader::default()
                },
                spec: if hello { f.spec } else { Default::default() },
                command: fip_shared::ActuatorCommand {
                    seq: f.sample.seq,
                    t_us: f.sample.t_us,
                    ..Default::default()
                },
            };
            out.seal();
            let _ = ep.send(out);
            answered += u64::from(!hello);
        }
        answered
    });
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("the late controller took its seat");
    t
}

#[test]
#[ignore = "real-time tier: bash .ci/realtime"]
fn a_controller_late_by_design_fails_the_deadlines_whatever_the_machine() {
    // 1.3 ms after each sample: past the 1 ms command deadline, inside the period.
    let (service, prefix) = unique_rig("rtlate");
    let out = out_dir("rtlate");
    let node = late_controller(&service, &prefix, Duration::from_micros(1300));
    let fifo: &[&str] = if fifo_permitted() {
        &["--rt-priority", "50"]
    } else {
        &[]
    };
    let o = Proc(Some(
        hil(
            &service,
            &prefix,
            &out,
            &[
                "--attach",
                "--link-only",
                "--duration",
                "2",
                "--max-consecutive-misses",
                "100000",
            ],
        )
        .args(fifo)
        .spawn()
        .unwrap(),
    ))
    // A time-out that only catches a hang (the run takes 2 s).
    .wait(Duration::from_secs(60));
    let answered = node.join().unwrap();
    let s = summary(&out);
    println!(
        "late controller: {} controller misses, {} plant overruns, {} answered of {}; the \
         controller sent {answered}; {}",
        u(&s, "controller_misses"),
        u(&s, "plant_overruns"),
        u(&s, "link_answered"),
        u(&s, "link_samples"),
        machine_line(&s)
    );
    // Whatever the steal: a loop late by design fails, and no retry is offered.
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert_eq!(s["deadline_verdict"], "fail");
    // It answered (late), and no period got its command in time: every period is a miss,
    // charged to the controller or, where the plant's release was late, apart. (Both kinds
    // come: after each miss the plant checks that the node is alive, a read of the node
    // registry, and in a debug build on a loaded machine that makes its next release late,
    // measured p50 570 us; so the split between the two is not what this test is about.)
    // (Spinning 1.3 ms a sample under SCHED_OTHER beside other work it may skip samples.)
    assert!(answered > 100, "the controller answered {answered}");
    let missed = u(&s, "controller_misses") + u(&s, "misses_on_overrun");
    assert_eq!(missed + u(&s, "link_answered"), 1000, "{s}");
    assert!(u(&s, "controller_misses") > 100, "{s}");
    // (A plant released late finds the late answer waiting already and takes it: at most a
    // small share.)
    assert!(u(&s, "link_answered") <= 1000 / 20, "{s}");
    assert!(u(&s, "late_commands") > 100, "{s}");
    assert!(iox_leftovers(&prefix).is_empty());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
#[ignore = "real-time tier: bash .ci/realtime"]
fn a_stalled_controller_fails_the_deadline_verdict() {
    let (service, prefix) = unique_rig("rtstall");
    let out = out_dir("rtstall");
    // The node with a stall injected (tests/bin/test_node.rs).
    let mut node = Command::new(fip_tests::test_node_bin!());
    node.args(["--mode", "coordinated", "--once"])
        .args(["--service", &service, "--iox-prefix", &prefix])
        .args(["--stall-at", "200"])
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
    // A time-out that only catches a hang (the run takes 1 s).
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
    // at most 10 before 200 may have missed too (a real-time criterion: whose it is, the
    // machine's or the loop's, the run's own measurement says).
    let missed = u(&s, "controller_misses") + u(&s, "misses_on_overrun");
    assert!(missed >= 300, "{s}");
    assert!(u(&s, "controller_misses") >= 300, "{s}");
    assert_eq!(u(&s, "link_answered") + missed, 500, "{s}");
    if missed > 310 {
        fail(
            &format!("{missed} misses: {} before the stall", missed - 300),
            &s,
        );
    }
    drop(node); // SIGKILL: the stalled node cannot clean up after itself
    let config = fip_host_sim::hil::services::iox_config(&prefix).unwrap();
    assert!(fip_host_sim::hil::services::cleanup_dead_nodes(&config) >= 1);
    drop(fip_host_sim::hil::services::DomainGuard::new(&config));
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Takes the child's stdout and returns, once a line containing `marker` was printed (the
/// event: "the run is going"), a handle giving all of stdout after the child ended.
fn wait_for_line(p: &mut Proc, marker: &str) -> std::thread::JoinHandle<String> {
    let stdout = p.0.as_mut().unwrap().stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let wanted = marker.to_string();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if line.contains(&wanted) {
                let _ = tx.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    // A time-out that only catches a hang (the line comes within a second or two).
    rx.recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("no line with {marker:?} on stdout within 60 s"));
    reader
}

/// Waits for the first record of the live telemetry `stream` (published every 10 periods): the
/// event that a run is under way. The viewer is ended when the returned guard goes.
fn first_record(stream: &str, prefix: &str) -> Proc {
    let mut watch = Proc(Some(
        Command::new(host_sim_bin())
            .args(["watch", stream, "--plain"])
            .args(["--iox-prefix", prefix, "--wait-s", "30"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ));
    let _records = wait_for_line(&mut watch, "");
    watch
}

/// The line `run_with_link` prints after installing its signal handlers, just before the first
/// period.
const RUN_STARTED: &str = "controller designed for";

fn interrupted(sig: &str, code: i32, tag: &str) {
    let (service, prefix) = unique_rig(tag);
    let out = out_dir(tag);
    let mut p = Proc(Some(
        hil(&service, &prefix, &out, &["--duration", "20"])
            .spawn()
            .unwrap(),
    ));
    let stdout = wait_for_line(&mut p, RUN_STARTED);
    let _watch = first_record(&format!("{service}/telemetry"), &prefix);
    if processes_of(&service).is_empty() {
        let o = p.wait(Duration::from_secs(5));
        panic!(
            "the run's controller node is not running; the run: {:?} {}",
            o.status,
            stderr(&o)
        );
    }
    p.signal(sig);
    // A time-out that only catches a hang.
    let o = p.wait(Duration::from_secs(20));
    let stdout = stdout.join().unwrap();
    assert_eq!(o.status.code(), Some(code), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["interrupted"], true, "{s}");
    assert_eq!(s["completed"], false);
    assert_eq!(s["verdict"], "interrupted");
    assert!(s["diverged"].is_null(), "{s}");
    // Stopped before its end, at a period of the run.
    let t = s["t_reached_s"].as_f64().unwrap();
    assert!((0.0..20.0).contains(&t), "t_reached_s {t}");
    let csv = std::fs::read_to_string(out.join("run.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    assert_eq!(
        rows as f64,
        (t / 0.002).round() + 1.0,
        "rows vs t_reached_s {t}"
    );
    assert!(stdout.contains("INTERRUPTED"), "{stdout}");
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

/// Waits until the controller node of `service` is running and has blocked for a frame at
/// least `switches` times since it was first seen (`voluntary_ctxt_switches`: about one a
/// sample it answered, each sample waking it by an event): the event that it is answering.
/// Returns its pid.
fn node_answering(service: &str, switches: u64) -> String {
    // A time-out that only catches a hang (the node answers within a second or two).
    let give_up = Instant::now() + Duration::from_secs(60);
    let mut first: Option<(String, u64)> = None;
    loop {
        if let Some(pid) = node_pid(service) {
            let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
            let n: u64 = status
                .lines()
                .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
                .and_then(|v| v.trim().parse().ok())
                .unwrap_or(0);
            // Counted from when the process was first seen (its start-up blocks a few times).
            match &first {
                Some((p, n0)) if *p == pid && n >= n0 + switches => return pid,
                Some((p, _)) if *p == pid => {}
                _ => first = Some((pid, n)),
            }
        }
        assert!(
            Instant::now() < give_up,
            "the node of {service} did not answer within 60 s"
        );
        // A poll interval, not a figure.
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
#[ignore = "real-time tier: bash .ci/realtime"]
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
                "10",
                // The restarted node (a debug build designing its controller) takes seconds
                // on a loaded machine.
                "--restart-wait-s",
                "8",
                "--max-miss-rate",
                "1",
            ],
        )
        .spawn()
        .unwrap(),
    ));
    let pid = node_answering(&service, 500);
    assert!(Command::new("kill")
        .args(["-KILL", &pid])
        .status()
        .unwrap()
        .success());
    // A time-out that only catches a hang (the run takes 10 s).
    let o = p.wait(Duration::from_secs(30));
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("died"), "{err}");
    assert!(err.contains("restarted the controller node"), "{err}");
    assert!(err.contains("resynchronising"), "{err}");
    let s = summary(&out);
    assert_eq!(u(&s, "link_respawns"), 1, "{s}");
    assert_eq!(u(&s, "link_reconnects"), 1, "{s}");
    // The plant's time ran on (5000 periods in 10 s), the safe output held meanwhile, and the
    // new node answered what came after.
    assert_eq!(u(&s, "link_samples"), 5000);
    let absent = u(&s, "absent_periods");
    assert!(absent > 0, "{s}");
    let after = u(&s, "link_answered_since_reconnect");
    assert!(after > 500, "only {after} answered after the restart: {s}");
    // The releases span the run's 10 s (4,999 periods after the first) to 0.1 %: the plant's
    // time did not stop while the node was gone.
    let span = s["realtime_release_span_s"].as_f64().unwrap_or(f64::NAN);
    if !(0.999 * 9.998..=1.001 * 9.998).contains(&span) {
        fail(
            &format!("the releases of the 10 s run took {span} s: the plant's time stopped"),
            &s,
        );
    }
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
    let (service, _) = unique_rig("runint");
    let stream = format!("{service}/telemetry");
    let mut p = Proc(Some(
        Command::new(host_sim_bin())
            .args(["run", "--controller", "decentralized", "--duration", "900"])
            .args(["--telemetry", &stream])
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    let _stdout = wait_for_line(&mut p, RUN_STARTED);
    let _watch = first_record(&stream, "iox2_");
    p.signal("-INT");
    // A time-out that only catches a hang.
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
