//! Faults of the HIL rig, each with real processes: the controller node killed mid-run,
//! restarted while the plant waits, a second controller (and a second plant) refused, corrupted,
//! replayed, refused and stalled commands (from `fip-test-node`, the node with injected faults),
//! corrupted and out-of-order samples (from this test acting as the plant on the wire). No test
//! leaves iceoryx2 files behind.
//!
//! Every wait is for an event: a line a process prints (`test-node: answered sample K` once the
//! run is under way, the plant noticing a death), a process's exit, a frame on the wire. The
//! durations below are hang guards only: they fail a test that hangs, they bound no speed.

use fip_host_sim::hil::frame::{
    reason, CommandFrame, Frame, FrameHeader, SampleFrame, WireSpec, FLAG_END, FLAG_HELLO,
    FLAG_REJECT, FLAG_RESYNC,
};
use fip_host_sim::hil::services::{self, PlantEndpoint, Services, Wake};
use fip_host_sim::sim::link::ControllerSpec;
use fip_shared::ControllerMode;
use fip_tests::{
    host_sim_bin, iox_leftovers, out_dir, summary, test_node_bin, unique_rig, Watched,
};
use std::process::{Command, ExitStatus};
use std::time::{Duration, Instant};

/// Exit code of a run the link ended early.
const EXIT_LINK_FAULT: i32 = 2;
/// Hang guards: long enough for a loaded machine, short enough to end a hung test.
const HANG: Duration = Duration::from_secs(60);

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

    /// The controller node for this rig (attach target), with `extra` options: `fip-test-node`,
    /// which reports when it has answered sample 100 (`test-node: answered sample 100`).
    fn controller(&self, extra: &[&str]) -> Watched {
        Watched::spawn(
            Command::new(test_node_bin!())
                .args(["--mode", "coordinated", "--once"])
                .args(["--idle-exit-s", "30", "--report-at", "100"])
                .args(["--service", &self.service, "--iox-prefix", &self.prefix])
                .args(extra),
        )
    }

    /// `host-sim hil --attach --link-only` for this rig.
    fn plant(&self, mode: &str, duration_s: &str, extra: &[&str]) -> Watched {
        Watched::spawn(
            Command::new(host_sim_bin())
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
                // The tests run in parallel on a shared machine: realtime runs see stalls of
                // tens of ms that are not the link's doing. A silent-but-alive controller is not
                // what these tests are about (a dead one is found by the liveness check).
                .args(["--max-consecutive-misses", "2500"])
                // Nor is the deadline verdict (tests/hil_realtime.rs is).
                .args(if mode == "realtime" {
                    &["--max-miss-rate", "1"][..]
                } else {
                    &[][..]
                })
                .arg("--out")
                .arg(&self.out)
                .args(extra),
        )
    }

    fn summary(&self) -> serde_json::Value {
        summary(&self.out)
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

fn code(s: ExitStatus) -> Option<i32> {
    s.code()
}

/// The controller is under way: it has answered sample 100 of the session.
fn under_way(ctl: &mut Watched) {
    ctl.wait_for_line("test-node: answered sample 100", HANG);
}

fn killed_mid_run(mode: &str, tag: &str) {
    let rig = Rig::new(tag);
    let mut ctl = rig.controller(&[]);
    let duration = if mode == "lockstep" { "3600" } else { "600" };
    let plant = rig.plant(mode, duration, &[]);
    under_way(&mut ctl);
    ctl.kill(); // SIGKILL: no chance to clean up
    let (status, err) = plant.wait(HANG);
    assert_eq!(code(status), Some(EXIT_LINK_FAULT), "plant stderr: {err}");
    assert!(err.contains("died"), "plant stderr: {err}");
    assert!(err.contains("safe hold"), "plant stderr: {err}");
    let s = rig.summary();
    assert!(s["link_error"].as_str().unwrap().contains("died"));
    assert!(
        s["link_samples"].as_u64().unwrap() > 100,
        "the kill was not mid-run"
    );
    assert!(s["link_dead_nodes_cleaned"].as_u64().unwrap() >= 1);
    rig.assert_clean();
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
    let mut plant = rig.plant("realtime", "3", &["--restart-wait-s", "10"]);
    under_way(&mut first);
    first.kill();
    // The plant notices and runs on with the safe output held; only then the second node.
    plant.wait_for_line("the plant runs on with the safe output held", HANG);
    let second = rig.controller(&[]);
    let (status, err) = plant.wait(HANG);
    assert!(status.success(), "plant stderr: {err}");
    assert!(err.contains("resynchronising"), "plant stderr: {err}");
    let s = rig.summary();
    assert_eq!(s["link_reconnects"], 1);
    // Who removes the killed node's resources (this plant or the second node) is a race; that
    // someone did is what `assert_clean` checks at the end.
    // The plant's time ran on while the controller was away: the periods without it were held
    // at the safe output, and the second controller answered what came after.
    let absent = s["absent_periods"].as_u64().unwrap();
    assert!(absent >= 1, "{absent} periods without a controller: {s}");
    let after = s["link_answered_since_reconnect"].as_u64().unwrap();
    assert!(after >= 1, "nothing answered after the restart: {s}");
    assert_eq!(s["link_samples"], 1500);
    assert_eq!(
        s["link_answered"].as_u64().unwrap()
            + absent
            + s["controller_misses"].as_u64().unwrap()
            + s["misses_on_overrun"].as_u64().unwrap(),
        1500
    );
    let (status, err) = second.wait(HANG);
    assert!(status.success(), "second controller: {err}");
    rig.assert_clean();
}

#[test]
fn second_controller_and_second_plant_are_refused() {
    let rig = Rig::new("busy");
    let mut first = rig.controller(&[]);
    let plant = rig.plant("realtime", "3", &[]);
    under_way(&mut first);
    let (status, err) = rig.controller(&[]).wait(HANG);
    assert!(!status.success());
    assert!(
        err.contains("refused: another controller is already attached"),
        "second controller stderr: {err}"
    );
    let other_out = out_dir("busy2");
    let second_plant = Watched::spawn(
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
            .arg(&other_out),
    );
    let (status, err) = second_plant.wait(HANG);
    let _ = std::fs::remove_dir_all(&other_out);
    assert!(!status.success());
    assert!(
        err.contains("refused: another plant"),
        "second plant stderr: {err}"
    );
    // The busy plant was not disturbed.
    let (status, err) = plant.wait(HANG);
    assert!(status.success(), "plant stderr: {err}");
    let s = rig.summary();
    assert_eq!(s["link_samples"], 1500);
    assert_eq!(s["link_reconnects"], 0);
    let (status, err) = first.wait(HANG);
    assert!(status.success(), "first controller: {err}");
    rig.assert_clean();
}

/// A lockstep run whose controller has `fault` at sample 300 fails at that sample with
/// `expect` in the plant's report, and leaves nothing behind.
fn fault_run(tag: &str, fault: &[&str], expect: &str) {
    let rig = Rig::new(tag);
    let ctl = rig.controller(fault);
    let plant = rig.plant("lockstep", "2", &[]);
    let (status, err) = plant.wait(HANG);
    assert_eq!(code(status), Some(EXIT_LINK_FAULT), "plant stderr: {err}");
    assert!(
        err.contains(expect),
        "expected {expect:?} in plant stderr: {err}"
    );
    assert!(err.contains("at sample 300"), "plant stderr: {err}");
    let s = rig.summary();
    assert_eq!(s["link_error_at_sample"], 300);
    assert_eq!(s["link_samples"], 300);
    let _ = ctl.wait(HANG);
    rig.assert_clean();
}

#[test]
fn corrupted_command_is_detected() {
    fault_run("corcmd", &["--corrupt-command-at", "300"], "is corrupt");
}

#[test]
fn replayed_command_is_detected() {
    fault_run(
        "replay",
        &["--replay-command-at", "300"],
        "duplicated or replayed command",
    );
}

#[test]
fn a_refusal_from_the_controller_ends_the_run() {
    fault_run(
        "reject",
        &["--reject-at", "300"],
        "the controller refused sample 300: corrupt",
    );
}

/// This test as the plant of a rig, on the wire: the hello, then samples it builds itself (the
/// shipped plant has no way to send a bad one).
struct WirePlant {
    ep: PlantEndpoint,
    session: u64,
    // Field order = drop order: ports, services, node, then the domain.
    _svc: Services,
    _node: iceoryx2::prelude::Node<services::Ipc>,
    _domain: services::DomainGuard,
}

impl WirePlant {
    fn open(rig: &Rig) -> Self {
        services::quiet_iceoryx2_log();
        let config = services::iox_config(&rig.prefix).unwrap();
        let domain = services::DomainGuard::new(&config);
        let node = services::create_node(&config, "fip-test-plant").unwrap();
        let svc = Services::open(&node, &rig.service).unwrap();
        let ep = PlantEndpoint::plant(&svc, &rig.service, Wake::BusyPoll)
            .map_err(|e| e.into_error())
            .unwrap();
        Self {
            ep,
            session: 0x1234_5678_9abc_def1,
            _svc: svc,
            _node: node,
            _domain: domain,
        }
    }

    fn send(&self, mut f: SampleFrame, seal: bool) {
        f.header.session = self.session;
        f.header.pid = std::process::id();
        if seal {
            f.seal();
        }
        // A controller that has not subscribed yet gets nothing: the hello is sent again.
        let _ = self.ep.send(f);
    }

    /// The next command frame of this session (hang guard [`HANG`]); answers to a hello sent
    /// again while the first answer was on its way are passed over.
    fn receive(&self) -> CommandFrame {
        let until = Instant::now() + HANG;
        loop {
            let f = self.ep.receive_until(until).unwrap();
            match f {
                Some(f) if f.header.session == self.session && f.header.flags & FLAG_HELLO == 0 => {
                    return f
                }
                Some(_) => {}
                None => panic!("no command within the hang guard"),
            }
        }
    }

    /// Says hello until the controller answers (each hello waits a moment for its answer).
    fn hello(&self) {
        let spec = WireSpec::of(&ControllerSpec::nominal(ControllerMode::Coordinated), None);
        let until = Instant::now() + HANG;
        loop {
            let mut f = SampleFrame {
                spec,
                ..SampleFrame::default()
            };
            f.header.flags = FLAG_HELLO;
            self.send(f, true);
            if let Some(a) = self
                .ep
                .receive_until(Instant::now() + Duration::from_millis(50))
                .unwrap()
            {
                assert!(a.verify(), "{a:?}");
                assert_eq!(
                    a.header.flags & (FLAG_HELLO | FLAG_REJECT),
                    FLAG_HELLO,
                    "{a:?}"
                );
                return;
            }
            assert!(Instant::now() < until, "no answer to the hello");
        }
    }

    fn sample(k: u32) -> SampleFrame {
        let mut s = fip_host_sim::hil::run::synthetic_sample(k);
        s.seq = k;
        SampleFrame {
            header: FrameHeader {
                seq: k,
                flags: if k == 0 { FLAG_RESYNC } else { 0 },
                ..FrameHeader::default()
            },
            sample: s,
            ..SampleFrame::default()
        }
    }
}

/// The test's plant says hello, sends samples 0..300 (each answered), then `bad(sample 300)`;
/// the node must refuse it with `why` (for the frame numbered `seq`), then the session ends.
fn refused_sample(
    tag: &str,
    bad: impl Fn(&mut SampleFrame) -> bool,
    why: u32,
    seq: u32,
    said: &str,
) {
    let rig = Rig::new(tag);
    let ctl = rig.controller(&[]);
    let plant = WirePlant::open(&rig);
    plant.hello();
    for k in 0..300 {
        plant.send(WirePlant::sample(k), true);
        let c = plant.receive();
        assert!(
            c.verify() && c.header.flags & FLAG_REJECT == 0,
            "{k}: {c:?}"
        );
        assert_eq!((c.header.seq, c.command.seq), (k, k));
    }
    let mut f = WirePlant::sample(300);
    let seal = bad(&mut f);
    plant.send(f, seal);
    let c = plant.receive();
    assert!(c.verify(), "{c:?}");
    assert_eq!(c.header.flags & FLAG_REJECT, FLAG_REJECT, "{c:?}");
    assert_eq!(c.header.reason, why, "{c:?}");
    assert_eq!(c.header.seq, seq);
    assert_eq!(c.command.status, fip_shared::status::SAFE_HOLD);
    let mut end = SampleFrame::default();
    end.header.flags = FLAG_END;
    end.header.seq = 301;
    plant.send(end, true);
    let (status, err) = ctl.wait(HANG);
    assert!(status.success(), "controller stderr: {err}");
    assert!(err.contains(said), "controller stderr: {err}");
    drop(plant);
    rig.assert_clean();
}

#[test]
fn corrupted_sample_is_refused_by_the_controller() {
    refused_sample(
        "corsmp",
        |f| {
            f.seal();
            f.sample.y2_rad = f32::from_bits(f.sample.y2_rad.to_bits() ^ 1);
            false
        },
        reason::CORRUPT,
        300,
        "refused sample 300: corrupt",
    );
}

#[test]
fn out_of_order_sample_is_refused_by_the_controller() {
    refused_sample(
        "skip",
        |f| {
            f.header.seq = 301;
            f.sample.seq = 301;
            true
        },
        reason::OUT_OF_ORDER,
        301,
        "refused sample 301: out-of-order",
    );
}

#[test]
fn plant_killed_mid_run_the_controller_notices_and_cleans_up() {
    let rig = Rig::new("plantkill");
    let mut ctl = rig.controller(&[]);
    let mut plant = rig.plant("realtime", "600", &[]);
    under_way(&mut ctl);
    plant.kill();
    let (status, err) = ctl.wait(HANG);
    assert!(!status.success(), "controller stderr: {err}");
    assert!(err.contains("the plant (pid"), "controller stderr: {err}");
    assert!(err.contains("died"), "controller stderr: {err}");
    rig.assert_clean();
}

#[test]
fn stalled_controller_times_out_and_nothing_hangs() {
    let rig = Rig::new("stall");
    let mut ctl = rig.controller(&[]);
    let plant = rig.plant("lockstep", "3600", &["--command-timeout-ms", "300"]);
    under_way(&mut ctl);
    ctl.signal("-STOP");
    let (status, err) = plant.wait(HANG);
    assert_eq!(code(status), Some(EXIT_LINK_FAULT), "plant stderr: {err}");
    assert!(err.contains("no command for sample"), "plant stderr: {err}");
    // Woken again, the node finds the session over and exits by itself.
    ctl.signal("-CONT");
    let (status, err) = ctl.wait(HANG);
    assert!(status.success(), "controller stderr: {err}");
    rig.assert_clean();
}

#[test]
fn lockstep_resynchronises_on_seq_after_a_restart() {
    let rig = Rig::new("resync");
    // The first node hangs at sample 50 (alive, silent), as a crashed board would.
    let mut first = rig.controller(&["--stall-at", "50"]);
    let plant = rig.plant(
        "lockstep",
        "2",
        &["--restart-wait-s", "10", "--command-timeout-ms", "20000"],
    );
    first.wait_for_line("test-node: stalling at sample 50", HANG);
    first.kill();
    let second = rig.controller(&[]);
    let (status, err) = plant.wait(HANG);
    assert!(status.success(), "plant stderr: {err}");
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
    let (status, err) = second.wait(HANG);
    assert!(status.success(), "second controller: {err}");
    rig.assert_clean();
}

#[test]
fn the_shipped_binary_knows_no_fault_flag() {
    for (cmd, flag) in [
        ("hil", "--fault-skip-sample-at"),
        ("hil", "--fault-corrupt-sample-at"),
        ("controller", "--fault-stall-at"),
        ("controller", "--fault-corrupt-command-at"),
        ("controller", "--fault-replay-command-at"),
    ] {
        let o = fip_tests::host_sim(&[cmd, flag, "5", "--help"]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd} {flag}: {err}");
        assert!(
            err.contains(&format!("unexpected argument '{flag}'")),
            "{cmd} {flag}: {err}"
        );
    }
}
