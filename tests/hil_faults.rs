//! Faults of the HIL rig, each with real `host-sim` processes: the controller node killed
//! mid-run, restarted while the plant waits, a second controller (and a second plant) refused,
//! corrupted and out-of-order samples and commands. No test leaves iceoryx2 files behind.

use fip_tests::{host_sim_bin, iox_leftovers, out_dir, unique_rig};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// Exit code of a run the link ended early.
const EXIT_LINK_FAULT: i32 = 2;

struct Rig {
    service: String,
    prefix: String,
    out: std::path::PathBuf,
}

impl Rig {
    fn new(tag: &str) -> Self {
        let (service, prefix) = unique_rig(tag);
        Self {
            service,
            prefix,
            out: out_dir(tag),
        }
    }

    /// `host-sim controller` for this rig (attach target), with `extra` options.
    fn controller(&self, extra: &[&str]) -> Proc {
        let c = Command::new(host_sim_bin())
            .args([
                "controller",
                "--mode",
                "coordinated",
                "--once",
                "--idle-exit-s",
                "30",
            ])
            .args(["--service", &self.service, "--iox-prefix", &self.prefix])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Proc(Some(c))
    }

    /// `host-sim hil --attach --link-only` for this rig.
    fn plant(&self, mode: &str, duration_s: &str, extra: &[&str]) -> Proc {
        let c = Command::new(host_sim_bin())
            .args([
                "hil",
                "--controller",
                "coordinated",
                "--attach",
                "--link-only",
            ])
            .args(["--mode", mode, "--duration", duration_s])
            .args(["--service", &self.service, "--iox-prefix", &self.prefix])
            .args(["--connect-timeout-s", "20"])
            // The tests run in parallel on a shared machine: realtime runs see stalls of tens
            // of ms that are not the link's doing. A silent-but-alive controller is not what
            // these tests are about (a dead one is found by the liveness check, not by this).
            .args(["--max-consecutive-misses", "2500"])
            // Nor is the deadline verdict (tests/hil_realtime.rs is).
            .args(if mode == "realtime" {
                &["--max-miss-rate", "1"][..]
            } else {
                &[][..]
            })
            .arg("--out")
            .arg(&self.out)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Proc(Some(c))
    }

    fn summary(&self) -> serde_json::Value {
        let p = self.out.join("summary.json");
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        serde_json::from_str(&text).unwrap()
    }

    fn assert_clean(&self) {
        let left = iox_leftovers(&self.prefix);
        assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        // Kept when the test failed, for the post-mortem.
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.out);
        }
    }
}

/// A child process killed (and reaped) if the test fails before waiting for it.
struct Proc(Option<Child>);

impl Proc {
    fn take(mut self) -> Child {
        self.0.take().expect("child still owned")
    }
    fn get(&mut self) -> &mut Child {
        self.0.as_mut().expect("child still owned")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Waits for `child` at most `limit` (kills it and fails the test if it hangs).
fn wait_output(child: Proc, limit: Duration) -> Output {
    let mut child = child.take();
    let until = Instant::now() + limit;
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if Instant::now() > until {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!(
                "process hung for {limit:?}; stderr: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn code(s: ExitStatus) -> Option<i32> {
    s.code()
}

/// Gives both processes time to start, attach and run for a while.
fn settle() {
    std::thread::sleep(Duration::from_millis(700));
}

fn killed_mid_run(mode: &str, tag: &str) {
    let rig = Rig::new(tag);
    let mut ctl = rig.controller(&[]);
    let duration = if mode == "lockstep" { "3600" } else { "600" };
    let plant = rig.plant(mode, duration, &[]);
    settle();
    assert!(
        ctl.get().try_wait().unwrap().is_none(),
        "controller ended early"
    );
    let t_kill = Instant::now();
    ctl.get().kill().unwrap(); // SIGKILL: no chance to clean up
    ctl.get().wait().unwrap();
    let o = wait_output(plant, Duration::from_secs(10));
    let reaction = t_kill.elapsed();
    let err = stderr(&o);
    assert_eq!(code(o.status), Some(EXIT_LINK_FAULT), "plant stderr: {err}");
    assert!(err.contains("died"), "plant stderr: {err}");
    assert!(err.contains("safe hold"), "plant stderr: {err}");
    // Process exit included; the detection itself is one liveness slice (2 ms).
    assert!(
        reaction < Duration::from_millis(500),
        "plant took {reaction:?} to stop"
    );
    let s = rig.summary();
    assert!(s["link_error"].as_str().unwrap().contains("died"));
    assert!(
        s["link_samples"].as_u64().unwrap() > 0,
        "the kill was not mid-run"
    );
    assert!(s["link_dead_nodes_cleaned"].as_u64().unwrap() >= 1);
    rig.assert_clean();
    eprintln!("{mode}: plant stopped {reaction:?} after the kill; it said: {err}");
}

#[test]
fn controller_killed_mid_run_lockstep() {
    killed_mid_run("lockstep", "killlock");
}

#[test]
fn controller_killed_mid_run_realtime() {
    killed_mid_run("realtime", "killrt");
}

#[test]
fn controller_restarted_while_plant_waits() {
    let rig = Rig::new("restart");
    let mut first = rig.controller(&[]);
    let plant = rig.plant("realtime", "3", &["--restart-wait-s", "10"]);
    settle();
    first.get().kill().unwrap();
    first.get().wait().unwrap();
    std::thread::sleep(Duration::from_millis(300)); // the plant waits meanwhile
    let second = rig.controller(&[]);
    let o = wait_output(plant, Duration::from_secs(20));
    let err = stderr(&o);
    assert!(o.status.success(), "plant stderr: {err}");
    assert!(err.contains("resynchronising"), "plant stderr: {err}");
    let s = rig.summary();
    assert_eq!(s["link_reconnects"], 1);
    // Who removes the killed node's resources (this plant or the second node) is a race; that
    // someone did is what `assert_clean` checks at the end.
    // The plant's time ran on while the controller was away: the periods without it were held
    // at the safe output (at least the 300 ms the test waited before starting the second one),
    // and the second controller answered what came after.
    let absent = s["absent_periods"].as_u64().unwrap();
    assert!(absent >= 150, "{absent} periods without a controller: {s}");
    let after = s["link_answered_since_reconnect"].as_u64().unwrap();
    assert!(
        after >= 100,
        "only {after} commands answered after the restart: {s}"
    );
    assert_eq!(s["link_samples"], 1500);
    assert_eq!(
        s["link_answered"].as_u64().unwrap()
            + absent
            + s["controller_misses"].as_u64().unwrap()
            + s["misses_on_overrun"].as_u64().unwrap(),
        1500
    );
    let o2 = wait_output(second, Duration::from_secs(10));
    assert!(o2.status.success(), "second controller: {}", stderr(&o2));
    rig.assert_clean();
}

#[test]
fn second_controller_and_second_plant_are_refused() {
    let rig = Rig::new("busy");
    let first = rig.controller(&[]);
    let plant = rig.plant("realtime", "3", &[]);
    settle();
    let intruder = wait_output(rig.controller(&[]), Duration::from_secs(10));
    let err = stderr(&intruder);
    assert!(!intruder.status.success());
    assert!(
        err.contains("refused: another controller is already attached"),
        "second controller stderr: {err}"
    );
    let other_out = out_dir("busy2");
    let second_plant = Proc(Some(
        Command::new(host_sim_bin())
            .args([
                "hil",
                "--controller",
                "lqg",
                "--attach",
                "--link-only",
                "--duration",
                "1",
            ])
            .args(["--service", &rig.service, "--iox-prefix", &rig.prefix])
            .arg("--out")
            .arg(&other_out)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    let o = wait_output(second_plant, Duration::from_secs(10));
    let _ = std::fs::remove_dir_all(&other_out);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("refused: another plant"),
        "second plant stderr: {err}"
    );
    // The busy plant was not disturbed.
    let o = wait_output(plant, Duration::from_secs(20));
    assert!(o.status.success(), "plant stderr: {}", stderr(&o));
    let s = rig.summary();
    assert_eq!(s["link_samples"], 1500);
    assert_eq!(s["link_reconnects"], 0);
    let o = wait_output(first, Duration::from_secs(10));
    assert!(o.status.success(), "first controller: {}", stderr(&o));
    rig.assert_clean();
}

/// A lockstep run with a fault injected on one side fails at that sample with `expect` in the
/// plant's report, and leaves nothing behind.
fn fault_run(tag: &str, controller_fault: &[&str], plant_fault: &[&str], expect: &str) {
    let rig = Rig::new(tag);
    let ctl = rig.controller(controller_fault);
    let plant = rig.plant("lockstep", "2", plant_fault);
    let o = wait_output(plant, Duration::from_secs(20));
    let err = stderr(&o);
    assert_eq!(code(o.status), Some(EXIT_LINK_FAULT), "plant stderr: {err}");
    assert!(
        err.contains(expect),
        "expected {expect:?} in plant stderr: {err}"
    );
    assert!(err.contains("at sample 300"), "plant stderr: {err}");
    let s = rig.summary();
    assert_eq!(s["link_error_at_sample"], 300);
    assert_eq!(s["link_samples"], 300);
    let _ = wait_output(ctl, Duration::from_secs(10));
    rig.assert_clean();
}

#[test]
fn corrupted_command_is_detected() {
    fault_run(
        "corcmd",
        &["--fault-corrupt-command-at", "300"],
        &[],
        "is corrupt",
    );
}

#[test]
fn replayed_command_is_detected() {
    fault_run(
        "replay",
        &["--fault-replay-command-at", "300"],
        &[],
        "duplicated or replayed command",
    );
}

#[test]
fn corrupted_sample_is_refused_by_the_controller() {
    fault_run(
        "corsmp",
        &[],
        &["--fault-corrupt-sample-at", "300"],
        "controller refused sample 300: corrupt",
    );
}

#[test]
fn out_of_order_sample_is_refused_by_the_controller() {
    fault_run(
        "skip",
        &[],
        &["--fault-skip-sample-at", "300"],
        "refused sample 301: out-of-order",
    );
}

#[test]
fn plant_killed_mid_run_the_controller_notices_and_cleans_up() {
    let rig = Rig::new("plantkill");
    let ctl = rig.controller(&[]);
    let mut plant = rig.plant("realtime", "600", &[]);
    settle();
    let t_kill = Instant::now();
    plant.get().kill().unwrap();
    plant.get().wait().unwrap();
    let o = wait_output(ctl, Duration::from_secs(10));
    let reaction = t_kill.elapsed();
    let err = stderr(&o);
    assert!(!o.status.success(), "controller stderr: {err}");
    assert!(err.contains("the plant (pid"), "controller stderr: {err}");
    assert!(err.contains("died"), "controller stderr: {err}");
    assert!(
        reaction < Duration::from_secs(1),
        "controller took {reaction:?} to stop"
    );
    rig.assert_clean();
}

#[test]
fn stalled_controller_times_out_and_nothing_hangs() {
    let rig = Rig::new("stall");
    let mut ctl = rig.controller(&[]);
    let plant = rig.plant("lockstep", "3600", &["--command-timeout-ms", "300"]);
    settle();
    let pid = ctl.get().id().to_string();
    let stop = Command::new("kill").args(["-STOP", &pid]).status().unwrap();
    assert!(stop.success());
    let t_stop = Instant::now();
    let o = wait_output(plant, Duration::from_secs(10));
    let reaction = t_stop.elapsed();
    let err = stderr(&o);
    assert_eq!(code(o.status), Some(EXIT_LINK_FAULT), "plant stderr: {err}");
    assert!(err.contains("no command for sample"), "plant stderr: {err}");
    assert!(
        reaction < Duration::from_secs(2),
        "plant took {reaction:?} to give up"
    );
    // Woken again, the node finds the session over and exits by itself.
    let cont = Command::new("kill").args(["-CONT", &pid]).status().unwrap();
    assert!(cont.success());
    let o = wait_output(ctl, Duration::from_secs(10));
    assert!(o.status.success(), "controller stderr: {}", stderr(&o));
    rig.assert_clean();
}

#[test]
fn lockstep_resynchronises_on_seq_after_a_restart() {
    let rig = Rig::new("resync");
    // The first node hangs at sample 50 (alive, silent), as a crashed board would.
    let mut first = rig.controller(&["--fault-stall-at", "50"]);
    let plant = rig.plant(
        "lockstep",
        "2",
        &["--restart-wait-s", "10", "--command-timeout-ms", "20000"],
    );
    std::thread::sleep(Duration::from_millis(1500)); // the plant waits for command 50
    first.get().kill().unwrap();
    first.get().wait().unwrap();
    let second = rig.controller(&[]);
    let o = wait_output(plant, Duration::from_secs(30));
    let err = stderr(&o);
    assert!(o.status.success(), "plant stderr: {err}");
    assert!(
        err.contains("while sample 50 was in flight"),
        "plant stderr: {err}"
    );
    assert!(
        err.contains("resynchronising at sample 50"),
        "plant stderr: {err}"
    );
    let s = rig.summary();
    assert_eq!(s["link_reconnects"], 1);
    assert_eq!(s["link_samples"], 1000);
    assert_eq!(s["last_command_seq"], 999);
    // Lockstep stands still while the controller is away: every sample is answered, the 950
    // from 50 on by the second controller.
    assert_eq!(s["link_answered"], 1000);
    assert_eq!(s["link_answered_since_reconnect"], 950);
    // The killed node's resources are cleaned by whoever opens the rig next: the plant
    // (`link_dead_nodes_cleaned`) or, when it starts first, the second node. Which one is a
    // race; that someone did is what `assert_clean` checks once both have ended.
    let o2 = wait_output(second, Duration::from_secs(10));
    assert!(o2.status.success(), "second controller: {}", stderr(&o2));
    rig.assert_clean();
}
