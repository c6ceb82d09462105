//! The hello that binds a controller to its run: two runs started at once on one rig are never
//! answered by each other's controller, a node of another mode, limits or session is refused,
//! and every controller setting reaches the node as it reaches the in-process controller.

use fip_host_sim::hil::services::ROLE_TAKEN;
use fip_tests::{host_sim_bin, iox_leftovers, out_dir, summary, unique_rig, Proc};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

fn hil(mode: &str, service: &str, prefix: &str, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(host_sim_bin());
    c.args(["hil", "--controller", mode, "--duration", "2"])
        .args(["--service", service, "--iox-prefix", prefix])
        .arg("--out")
        .arg(out)
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn spawn(mut c: Command) -> Proc {
    Proc(Some(c.spawn().unwrap()))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Checks one run of a race: it was refused because the other run holds the rig (exit code 1,
/// its last line the rig's refusal, no run data written), or it ran with its own controller
/// (the LQG never uses u2; the coordinated controller does). Returns whether it ran. A run that
/// failed in any other way (a link fault, a crash, another error) fails the test.
fn judge_race_run(mode: &str, o: &Output, out: &Path, trial: u32) -> bool {
    let err = stderr(o);
    if !o.status.success() {
        let last = err
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("");
        assert!(
            o.status.code() == Some(1)
                && last.starts_with("host-sim: error: ")
                && last.contains(ROLE_TAKEN)
                && last.contains("already running on HIL service"),
            "trial {trial}: {mode} failed, and not because the other run holds the rig \
             ({:?}): {err}",
            o.status
        );
        assert!(
            !out.join("summary.json").exists(),
            "trial {trial}: a refused {mode} run wrote a summary"
        );
        return false;
    }
    let s = summary(out);
    assert_eq!(s["controller"], mode, "trial {trial}");
    assert_ne!(s["verdict"], "aborted", "trial {trial}: {s}");
    let u2 = s["max_abs_u2_n"].as_f64().unwrap();
    match mode {
        "lqg" => assert_eq!(u2, 0.0, "trial {trial}: the lqg run used u2: {err}"),
        _ => assert!(
            u2 > 0.1,
            "trial {trial}: the coordinated run had no u2: {err}"
        ),
    }
    true
}

#[test]
fn two_runs_at_once_on_one_rig_are_never_answered_by_the_other_controller() {
    let (service, prefix) = unique_rig("race");
    let base: PathBuf = out_dir("race");
    let mut ran = 0;
    const TRIALS: u32 = 10;
    for trial in 0..TRIALS {
        let lqg_out = base.join(format!("lqg{trial}"));
        let co_out = base.join(format!("co{trial}"));
        let a = spawn(hil("lqg", &service, &prefix, &lqg_out, &[]));
        let b = spawn(hil("coordinated", &service, &prefix, &co_out, &[]));
        let (oa, ob) = (
            a.wait(Duration::from_secs(60)),
            b.wait(Duration::from_secs(60)),
        );
        ran += u32::from(judge_race_run("lqg", &oa, &lqg_out, trial));
        ran += u32::from(judge_race_run("coordinated", &ob, &co_out, trial));
    }
    // Not all refused: the rig serves one run at a time, and that run is served rightly.
    assert!(ran >= TRIALS, "only {ran} of {} runs ran", 2 * TRIALS);
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&base);
}

fn controller(service: &str, prefix: &str, args: &[&str]) -> Proc {
    let mut c = Command::new(host_sim_bin());
    c.args(["controller", "--service", service, "--iox-prefix", prefix])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    spawn(c)
}

#[test]
fn an_attached_node_of_another_mode_limit_or_session_is_refused() {
    let (service, prefix) = unique_rig("attach");
    let out = out_dir("attach");
    let token = "00000000feedbeef";
    let node = controller(&service, &prefix, &["--mode", "lqg", "--session", token]);
    let attach = |mode: &str, extra: &[&str]| {
        let mut args = vec!["--attach", "--connect-timeout-s", "2"];
        args.extend_from_slice(extra);
        spawn(hil(mode, &service, &prefix, &out, &args)).wait(Duration::from_secs(30))
    };
    // Another mode.
    let o = attach("coordinated", &["--session", token]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("mode lqg (this run needs coordinated)"),
        "{}",
        stderr(&o)
    );
    // Another |u2| limit.
    let o = attach("lqg", &["--session", token, "--u2-max-n", "0.5"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("|u2| limit 1000 N (this run needs 0.5 N)"),
        "{}",
        stderr(&o)
    );
    // Another session (none given: a fresh one).
    let o = attach("lqg", &[]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("started for session 00000000feedbeef"),
        "{}",
        stderr(&o)
    );
    // A run asking for an external controller (docs/protocol.md): the firmware's node refuses.
    let o = attach("lqg", &["--session", token, "--external"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("origin firmware (this run needs external)"),
        "{}",
        stderr(&o)
    );
    // The right one: served, with the node's LQG behaviour; summary.json names the node.
    let o = attach("lqg", &["--session", token]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["controller_origin"], "firmware", "{s}");
    assert_eq!(s["controller_node"], "fip-controller", "{s}");
    assert_eq!(
        s["controller_pid"].as_u64(),
        node.0.as_ref().map(|c| u64::from(c.id())),
        "{s}"
    );
    assert_eq!(s["max_abs_u2_n"], 0.0);
    assert!(s["link_samples"].as_u64().unwrap() > 500, "{s}");
    assert_eq!(s["link_samples"], s["link_answered"]);
    // A standalone node stopped by SIGINT exits 0.
    node.signal("-INT");
    let o = node.wait(Duration::from_secs(10));
    assert!(o.status.success(), "node: {}", stderr(&o));
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Both limits bind (params with |u1| <= 5 V, |u2| <= 0.3 N): the HIL run (the node started
/// with the run's limits) writes the same run.csv as the in-process run, byte for byte.
#[test]
fn binding_limits_reach_the_node_as_they_reach_the_in_process_controller() {
    let (service, prefix) = unique_rig("limits");
    let out = out_dir("limits");
    let nominal = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../host-sim/params/nominal.toml"),
    )
    .unwrap();
    let params = nominal
        .replace("u1_max_v = 1000.0", "u1_max_v = 5.0")
        .replace("u2_max_n = 1000.0", "u2_max_n = 0.3");
    assert_ne!(params, nominal);
    let pfile = out.join("limits.toml");
    std::fs::write(&pfile, params).unwrap();
    let pf = pfile.to_str().unwrap();
    let hil_out = out.join("hil");
    let o = spawn(hil(
        "coordinated",
        &service,
        &prefix,
        &hil_out,
        &["--params", pf],
    ))
    .wait(Duration::from_secs(60));
    assert!(o.status.success(), "{}", stderr(&o));
    let run_out = out.join("run");
    let o = Command::new(host_sim_bin())
        .args([
            "run",
            "--controller",
            "coordinated",
            "--duration",
            "2",
            "--params",
            pf,
        ])
        .arg("--out")
        .arg(&run_out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&hil_out);
    assert!(
        (s["max_abs_u2_n"].as_f64().unwrap() - 0.3).abs() < 1e-6,
        "{s}"
    );
    assert!(
        (s["max_abs_u1_v"].as_f64().unwrap() - 5.0).abs() < 1e-6,
        "{s}"
    );
    let a = std::fs::read(hil_out.join("run.csv")).unwrap();
    let b = std::fs::read(run_out.join("run.csv")).unwrap();
    assert!(a == b, "run.csv of hil and run differ");
    assert!(iox_leftovers(&prefix).is_empty());
    let _ = std::fs::remove_dir_all(&out);
}
