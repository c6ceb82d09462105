//! What the plant refuses to trust, from outside: the limits given on the command line reach
//! the plant and the controller alike (a HIL run.csv with binding limits is byte for byte
//! `run`'s); a non-finite command is a controller fault (counted, the safe output applied, the
//! verdict failed); a command beyond the plant's limit is clipped and counted; a hello answered
//! with another session, or by no process (pid 0), gets a refusal frame; a command whose record
//! time is not its sample's ends the run. In-process through a fault-injecting link
//! ([`fip_tests::faults::Faulty`]), over HIL with `fip-test-node`.

use fip_host_sim::cli::common::ScenarioArgs;
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_shared::ControllerMode;
use fip_tests::faults::{Fault, Faulty};
use fip_tests::{
    host_sim, host_sim_bin, iox_leftovers, out_dir, summary, test_node_bin, unique_rig, Watched,
};
use std::process::Command;
use std::time::Duration;

/// Hang guard of a process (not a speed bound).
const HANG: Duration = Duration::from_secs(60);

/// `mode` from the command line's defaults, `duration` s, the IP02's 10 V amplifier and a
/// 0.5 N thruster.
fn scenario(mode: ControllerMode, duration: f64) -> Scenario {
    let args = ScenarioArgs {
        duration,
        u1_max_v: Some(10.0),
        u2_max_n: Some(0.5),
        ..ScenarioArgs::default()
    };
    Scenario::from_args(mode, &args).unwrap()
}

#[test]
fn the_command_lines_limits_bind_in_hil_as_in_run() {
    for (mode, limits) in [
        ("lqg", &["--u1-max-v", "10"][..]),
        (
            "coordinated",
            &["--u1-max-v", "12.5", "--u2-max-n", "0.02"][..],
        ),
    ] {
        let hil = out_dir(&format!("limits-hil-{mode}"));
        let run = out_dir(&format!("limits-run-{mode}"));
        let (service, prefix) = unique_rig(&format!("limits{mode}"));
        let common = ["--controller", mode, "--duration", "2"];
        let o = host_sim(
            &[
                &[
                    "hil",
                    "--mode",
                    "lockstep",
                    "--service",
                    &service,
                    "--iox-prefix",
                    &prefix,
                    // A hang guard: the machine running the tests is shared, and no timing is
                    // judged here.
                    "--command-timeout-ms",
                    "30000",
                ][..],
                &common,
                limits,
                &["--no-telemetry", "--out", hil.to_str().unwrap()],
            ]
            .concat(),
        );
        assert!(
            o.status.success(),
            "hil: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let o = host_sim(
            &[
                &["run"][..],
                &common,
                limits,
                &["--out", run.to_str().unwrap()],
            ]
            .concat(),
        );
        assert!(
            o.status.success(),
            "run: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let a = std::fs::read(hil.join("run.csv")).unwrap();
        let b = std::fs::read(run.join("run.csv")).unwrap();
        assert!(a == b, "{mode}: the HIL run.csv differs from run's");
        // The limits bound (else the test would not show they reached both sides).
        let s = summary(&hil);
        // The controller saturates at its own limit, the f32 of the rig's.
        let f32_of = |v: &str| f64::from(v.parse::<f32>().unwrap());
        assert_eq!(
            s["max_abs_u1_v"].as_f64().unwrap(),
            f32_of(limits[1]),
            "{s}"
        );
        assert_eq!(
            s["u1_max_v"].as_f64().unwrap(),
            limits[1].parse::<f64>().unwrap()
        );
        if limits.len() == 4 {
            assert_eq!(
                s["max_abs_u2_n"].as_f64().unwrap(),
                f32_of(limits[3]),
                "{s}"
            );
        }
        assert_eq!(
            s["commands_clipped"], 0,
            "the controller had the plant's limits"
        );
        assert!(iox_leftovers(&prefix).is_empty());
        let _ = std::fs::remove_dir_all(&hil);
        let _ = std::fs::remove_dir_all(&run);
    }
}

#[test]
fn a_non_finite_command_is_a_controller_fault_with_the_safe_output() {
    let scn = scenario(ControllerMode::Coordinated, 1.0);
    let mut link = Faulty {
        inner: scn.in_process_link(),
        faults: vec![(100, Fault::U1(f32::NAN)), (150, Fault::U2(f32::INFINITY))],
    };
    let r = closed_loop::run(&scn, &mut link).unwrap();
    assert_eq!(r.bad_commands, 2);
    assert_eq!(r.commands_clipped, 0);
    assert_eq!(r.verdict(), "controller_fault");
    for k in [100, 150] {
        let row = &r.rows[k];
        assert_eq!(
            (row.u1_v, row.u2_n),
            (0.0, 0.0),
            "period {k}: the safe output"
        );
    }
    assert_ne!(r.rows[101].u1_v, 0.0);
    let s = r.summary_json(&scn, &Default::default());
    assert_eq!(s["controller_bad_commands"], 2);
    assert_eq!(s["verdict"], "controller_fault");
}

#[test]
fn a_command_beyond_the_limit_is_clipped_and_counted() {
    let scn = scenario(ControllerMode::Coordinated, 1.0);
    let mut link = Faulty {
        inner: scn.in_process_link(),
        faults: vec![(200, Fault::U1(5000.0)), (300, Fault::U2(-5000.0))],
    };
    let r = closed_loop::run(&scn, &mut link).unwrap();
    assert_eq!(r.commands_clipped, 2);
    assert_eq!(r.bad_commands, 0);
    assert_eq!(r.rows[200].u1_v, 10.0);
    assert_eq!(r.rows[300].u2_n, -0.5);
    assert_eq!(r.verdict(), "completed");
    assert_eq!(
        r.summary_json(&scn, &Default::default())["commands_clipped"],
        2
    );
}

/// `fip-test-node` with `faults` attached to `host-sim hil --attach` (lockstep, 1 s, the full
/// plant): (the plant's status and stderr, the node's, the summary).
fn hil_with(
    tag: &str,
    faults: &[&str],
    plant: &[&str],
) -> (i32, String, i32, String, serde_json::Value) {
    // One rig at a time: on a loaded machine, rigs started side by side by this binary's
    // threads took more than the connect timeout to find each other.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (service, prefix) = unique_rig(tag);
    let out = out_dir(tag);
    let node = Watched::spawn(
        Command::new(test_node_bin!())
            .args(["--mode", "coordinated", "--once", "--idle-exit-s", "30"])
            .args(["--service", &service, "--iox-prefix", &prefix])
            .args(faults),
    );
    let p = Watched::spawn(
        Command::new(host_sim_bin())
            .args([
                "hil",
                "--controller",
                "coordinated",
                "--attach",
                "--duration",
                "1",
            ])
            .args([
                "--service",
                &service,
                "--iox-prefix",
                &prefix,
                "--no-telemetry",
            ])
            .arg("--out")
            .arg(&out)
            .args(plant),
    );
    let (ps, perr) = p.wait(HANG);
    let (ns, nerr) = node.wait(HANG);
    let s = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .map_or(serde_json::Value::Null, |t| {
            serde_json::from_str(&t).unwrap()
        });
    let _ = std::fs::remove_dir_all(&out);
    assert!(
        iox_leftovers(&prefix).is_empty(),
        "{:?}",
        iox_leftovers(&prefix)
    );
    (
        ps.code().unwrap_or(-1),
        perr,
        ns.code().unwrap_or(-1),
        nerr,
        s,
    )
}

#[test]
fn over_hil_a_non_finite_command_fails_the_verdict() {
    let (code, err, _, _, s) = hil_with("nan", &["--nan-command-at", "100"], &[]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("1 non-finite command"), "{err}");
    assert_eq!(s["controller_bad_commands"], 1, "{s}");
    assert_eq!(s["verdict"], "controller_fault");
    assert_eq!(s["completed"], true);
}

#[test]
fn over_hil_a_command_beyond_the_limit_is_counted() {
    let (code, err, _, _, s) = hil_with("over", &["--over-limit-command-at", "100"], &[]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(s["commands_clipped"], 1, "{s}");
    assert_eq!(s["controller_bad_commands"], 0);
}

#[test]
fn a_hello_answered_with_another_session_gets_a_refusal() {
    let (code, err, ncode, nerr, _) = hil_with(
        "wrongsess",
        &["--wrong-session-hello"],
        &["--connect-timeout-s", "20"],
    );
    // The node was told (a refusal frame) and gave up; the plant named why.
    assert_eq!(ncode, 3, "node: {nerr}");
    assert!(nerr.contains("refused by the plant"), "node: {nerr}");
    assert!(nerr.contains("another run"), "node: {nerr}");
    assert!(
        err.contains("answered the hello with session"),
        "plant: {err}"
    );
    assert_eq!(code, 1, "plant: {err}");
}

#[test]
fn a_hello_answered_by_pid_0_gets_a_refusal() {
    let (code, err, ncode, nerr, _) =
        hil_with("pidzero", &["--pid-zero"], &["--connect-timeout-s", "20"]);
    assert_eq!(ncode, 3, "node: {nerr}");
    assert!(nerr.contains("refused by the plant"), "node: {nerr}");
    assert!(err.contains("pid 0"), "plant: {err}");
    assert_eq!(code, 1, "plant: {err}");
}

#[test]
fn a_command_with_another_record_time_ends_the_run() {
    let (code, err, _, _, s) = hil_with("tus", &["--wrong-t-us-at", "100"], &[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("carries t_us 202000, the sample's is 200000"),
        "{err}"
    );
    assert!(
        s["link_error"].as_str().unwrap().contains("at sample 100"),
        "{s}"
    );
}

#[test]
fn hil_refuses_a_setting_the_hello_cannot_carry() {
    use fip_host_sim::hil::spawn::NodeCommand;
    use fip_host_sim::hil::{HilLink, LinkOptions, Wake};
    use fip_host_sim::sim::link::{ControllerLink, ControllerSpec, LinkError};
    let (service, prefix) = unique_rig("unsent");
    let mode = ControllerMode::Coordinated;
    let mut cmd = NodeCommand::this_exe(&service, &prefix, mode).unwrap();
    cmd.exe = host_sim_bin();
    let mut link =
        HilLink::spawn_and_connect(cmd, LinkOptions::lockstep(&service, &prefix, Wake::Event))
            .unwrap();
    let mut spec = ControllerSpec::nominal(mode);
    spec.config.observer = fip_firmware::ObserverVariant::Printed;
    spec.config.anti_windup = fip_firmware::AntiWindup::Freeze;
    match link.configure(&spec) {
        Err(LinkError::Refused(why)) => {
            assert!(why.contains("not observer, anti_windup"), "{why}")
        }
        r => panic!("not refused: {r:?}"),
    }
    // What the hello carries is still accepted.
    link.configure(&ControllerSpec::nominal(mode)).unwrap();
    let _ = link.finish();
    drop(link);
    assert!(iox_leftovers(&prefix).is_empty());
}
