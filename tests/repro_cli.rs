//! Reproducible runs: summary.json records what made the run (parameters and their file's
//! SHA-256, seed, build, link, the design and its coefficients' hash), `rerun --check` repeats
//! it to the byte and fails on a tampered run.csv, `--design-for params` redesigns (also over
//! HIL, where the node's design is proven by the handshake), and bad input is refused before
//! anything runs, naming what is wrong.

use fip_tests::{host_sim, host_sim_bin, host_sim_ok, out_dir, summary};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The command fails with exit code 1 and its message contains every one of `words`.
fn refused(args: &[&str], words: &[&str]) -> String {
    let o = host_sim(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(1),
        "host-sim {args:?} was not refused: {err}"
    );
    for w in words {
        assert!(err.contains(w), "host-sim {args:?}: {w:?} not in: {err}");
    }
    // Refused before the run: nothing ran, nothing was written.
    assert!(
        !String::from_utf8_lossy(&o.stdout).contains("plant: "),
        "host-sim {args:?} ran"
    );
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn sha256sum(path: &Path) -> String {
    let o = Command::new("sha256sum").arg(path).output().unwrap();
    String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .next()
        .unwrap()
        .to_string()
}

#[test]
fn a_run_records_what_reproduces_it_and_rerun_check_repeats_it_to_the_byte() {
    let d = out_dir("repro_cli");
    let params = d.join("heavy.toml");
    std::fs::write(
        &params,
        "[tip]\nmass_kg = 0.2\n[sensors]\naccel_noise_m_s2 = 0.05\n",
    )
    .unwrap();
    let e = d.join("E");
    let out = host_sim_ok(&[
        "run",
        "--controller",
        "coordinated",
        "--params",
        s(&params),
        "--design-for",
        "params",
        "--seed",
        "7",
        "--duration",
        "1.5",
        "--out",
        s(&e),
    ]);
    assert!(out.contains("designed for the --params plant"), "{out}");
    let j = summary(&e);
    assert_eq!(j["params"]["tip"]["mass_kg"], 0.2);
    assert_eq!(j["params"]["sensors"]["seed"], 7);
    assert_eq!(j["seed"], 7);
    assert_eq!(j["params_file"], s(&params));
    assert_eq!(j["params_sha256"], sha256sum(&params).as_str());
    assert_eq!(j["version"], env!("CARGO_PKG_VERSION"));
    assert!(
        j["git_commit"].as_str().unwrap().len() >= 7,
        "{}",
        j["git_commit"]
    );
    assert_eq!(j["link"], "in-process");
    assert_eq!(j["designed_for"], "params");
    let coeffs = j["coefficients_sha256"].as_str().unwrap().to_string();
    assert_eq!(coeffs.len(), 64);

    // The same plant with the nominal design: another design, said on the terminal and recorded.
    let n = d.join("N");
    let out = host_sim_ok(&[
        "run",
        "--controller",
        "coordinated",
        "--params",
        s(&params),
        "--seed",
        "7",
        "--duration",
        "1.5",
        "--out",
        s(&n),
    ]);
    assert!(
        out.contains("designed for the NOMINAL plant, not for"),
        "{out}"
    );
    let jn = summary(&n);
    assert_eq!(jn["designed_for"], "nominal");
    assert_ne!(jn["coefficients_sha256"], j["coefficients_sha256"]);
    assert_ne!(
        std::fs::read(e.join("run.csv")).unwrap(),
        std::fs::read(n.join("run.csv")).unwrap()
    );
    // No file: null file and hash.
    let z = d.join("Z");
    host_sim_ok(&[
        "run",
        "--controller",
        "lqg",
        "--duration",
        "0.2",
        "--out",
        s(&z),
    ]);
    assert!(summary(&z)["params_file"].is_null() && summary(&z)["params_sha256"].is_null());
    assert_eq!(
        summary(&z)["coefficients_sha256"],
        jn["coefficients_sha256"]
    );

    // rerun --check: same bytes (the seeded noise included).
    let out = host_sim_ok(&["rerun", s(&e), "--check"]);
    assert!(out.contains("run.csv identical"), "{out}");
    assert_eq!(
        summary(&e.join("rerun"))["coefficients_sha256"],
        coeffs.as_str()
    );
    // The parameter file changed since: the recorded parameters are used, still the same bytes.
    std::fs::write(&params, "[tip]\nmass_kg = 0.3\n").unwrap();
    host_sim_ok(&["rerun", s(&e), "--check", "--out", s(&d.join("E2"))]);
    assert!(d.join("E2").join("params.toml").exists());
    // A tampered run.csv fails the check (exit 4), naming the line.
    let csv = std::fs::read_to_string(e.join("run.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    lines[100] = lines[100].replacen('0', "1", 1);
    std::fs::write(e.join("run.csv"), lines.join("\n") + "\n").unwrap();
    let o = host_sim(&["rerun", s(&e), "--check", "--out", s(&d.join("E3"))]);
    assert_eq!(o.status.code(), Some(4));
    assert!(String::from_utf8_lossy(&o.stderr).contains("first at line 101"));
}

#[test]
fn design_for_params_over_hil_is_the_in_process_run_and_pil_refuses_it() {
    let d = out_dir("repro_cli_hil");
    let params = d.join("heavy.toml");
    std::fs::write(&params, "[tip]\nmass_kg = 0.2\n").unwrap();
    let (service, prefix) = fip_tests::unique_rig("repro");
    let args = |link: &str, out: &Path| -> Vec<String> {
        let mut a: Vec<String> = [
            link,
            "--controller",
            "coordinated",
            "--params",
            s(&params),
            "--design-for",
            "params",
            "--duration",
            "1",
            "--out",
            s(out),
        ]
        .map(String::from)
        .to_vec();
        if link == "hil" {
            a.extend([
                "--service".into(),
                service.clone(),
                "--iox-prefix".into(),
                prefix.clone(),
            ]);
        }
        a
    };
    let (r, h) = (d.join("run"), d.join("hil"));
    host_sim_ok(
        &args("run", &r)
            .iter()
            .map(|x| x.as_str())
            .collect::<Vec<_>>(),
    );
    host_sim_ok(
        &args("hil", &h)
            .iter()
            .map(|x| x.as_str())
            .collect::<Vec<_>>(),
    );
    assert_eq!(
        std::fs::read(r.join("run.csv")).unwrap(),
        std::fs::read(h.join("run.csv")).unwrap(),
        "HIL with the node designed for the params plant is not the in-process run"
    );
    let (jr, jh) = (summary(&r), summary(&h));
    assert_eq!(jh["link"], "hil");
    assert_eq!(jh["designed_for"], "params");
    assert_eq!(jr["coefficients_sha256"], jh["coefficients_sha256"]);

    // A node with the nominal design does not pass the handshake of a params-designed run.
    let mut node = Command::new(host_sim_bin())
        .args([
            "controller",
            "--service",
            &service,
            "--iox-prefix",
            &prefix,
            "--mode",
            "coordinated",
            "--once",
            "--idle-exit-s",
            "20",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let o = host_sim(&[
        "hil",
        "--attach",
        "--service",
        &service,
        "--iox-prefix",
        &prefix,
        "--controller",
        "coordinated",
        "--params",
        s(&params),
        "--design-for",
        "params",
        "--duration",
        "0.2",
        "--connect-timeout-s",
        "3",
        "--out",
        s(&d.join("attach")),
    ]);
    let _ = node.kill();
    let _ = node.wait();
    assert!(!o.status.success());
    // Refused by the coefficient hash: the node offers the nominal one, the run needs its own.
    let err = String::from_utf8_lossy(&o.stderr);
    let want = format!(
        "this run needs {}",
        &jh["coefficients_sha256"].as_str().unwrap()[..16]
    );
    assert!(err.contains(&want), "{want:?} not in: {err}");

    let err = refused(
        &args("pil", &d.join("pil"))
            .iter()
            .map(|x| x.as_str())
            .collect::<Vec<_>>(),
        &["not available over PIL", "--emit", "rebuild"],
    );
    assert!(err.contains("coefficients compiled into it"), "{err}");
}

#[test]
fn bad_input_is_refused_before_the_run_naming_what_is_wrong() {
    let d = out_dir("repro_cli_bad");
    let out = d.join("out");
    let o = s(&out);
    // Tilts at or past the divergence limit (45 deg), either sign; just inside runs.
    refused(
        &[
            "run",
            "--controller",
            "lqg",
            "--theta0-deg",
            "45",
            "--out",
            o,
        ],
        &["divergence limit"],
    );
    refused(
        &[
            "run",
            "--controller",
            "lqg",
            "--theta0-deg",
            "-60",
            "--out",
            o,
        ],
        &["-60"],
    );
    host_sim_ok(&[
        "run",
        "--controller",
        "lqg",
        "--theta0-deg",
        "44.9",
        "--duration",
        "0.1",
        "--out",
        o,
    ]);
    // Negative unsigned keys, named.
    let p = d.join("modes.toml");
    std::fs::write(&p, "[beam]\nmodes = -1\n").unwrap();
    refused(
        &["run", "--controller", "lqg", "--params", s(&p), "--out", o],
        &["beam.modes = -1"],
    );
    std::fs::write(&p, "[integrator]\nsubsteps_per_period = -3\n").unwrap();
    refused(
        &["run", "--controller", "lqg", "--params", s(&p), "--out", o],
        &["integrator.substeps_per_period = -3"],
    );
    // An absurdly stiff beam: the automatic sub-step count is refused with the pole and count.
    std::fs::write(&p, "[beam]\nei_nm2 = 1e12\n").unwrap();
    let err = refused(
        &["run", "--controller", "lqg", "--params", s(&p), "--out", o],
        &["sub-step count would be", "fastest", "rad/s", "100000"],
    );
    assert!(!err.contains("panicked"), "{err}");
    // --params: a directory and a named pipe are refused without opening them (an open of a
    // FIFO with no writer would block: the command must end, quickly).
    refused(
        &["run", "--controller", "lqg", "--params", s(&d), "--out", o],
        &["a directory"],
    );
    let fifo = d.join("pipe.toml");
    let _ = std::fs::remove_file(&fifo);
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let mut child = Command::new(host_sim_bin())
        .args([
            "run",
            "--controller",
            "lqg",
            "--params",
            s(&fifo),
            "--out",
            o,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("host-sim hangs on a named pipe as --params");
        }
        // A poll: the deadline around it only catches a hang.
        std::thread::sleep(Duration::from_millis(50));
    }
    let o2 = child.wait_with_output().unwrap();
    assert_eq!(o2.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o2.stderr).contains("a named pipe"));
    // --out: under a regular file it cannot be created; refused before the run.
    let file = d.join("a-file");
    std::fs::write(&file, "x").unwrap();
    refused(
        &["run", "--controller", "lqg", "--out", s(&file.join("sub"))],
        &["--out", "cannot create"],
    );
    refused(
        &["run", "--controller", "lqg", "--out", s(&file)],
        &["not a directory"],
    );
    refused(
        &["run", "--controller", "lqg", "--csv-every", "0", "--out", o],
        &["--csv-every 0"],
    );
}

#[test]
fn csv_every_thins_the_csv_only() {
    let d = out_dir("repro_cli_csv");
    let (a, b) = (d.join("a"), d.join("b"));
    let common = ["run", "--controller", "coordinated", "--duration", "2"];
    let mut args: Vec<&str> = common.to_vec();
    args.extend(["--out", s(&a)]);
    host_sim_ok(&args);
    let mut args: Vec<&str> = common.to_vec();
    args.extend(["--csv-every", "10", "--out", s(&b)]);
    host_sim_ok(&args);
    let full = std::fs::read_to_string(a.join("run.csv")).unwrap();
    let thin = std::fs::read_to_string(b.join("run.csv")).unwrap();
    let full: Vec<&str> = full.lines().collect();
    let thin: Vec<&str> = thin.lines().collect();
    // Header plus periods 0..=1000: every 10th of them is 101 rows, the same bytes.
    assert_eq!(full.len(), 1 + 1001);
    assert_eq!(thin.len(), 1 + 101);
    assert_eq!(thin[0], full[0]);
    for (i, row) in thin.iter().enumerate().skip(1) {
        assert_eq!(*row, full[1 + 10 * (i - 1)]);
    }
    // The metrics still cover every period.
    let (ja, jb) = (summary(&a), summary(&b));
    for k in [
        "rms_x_err_m",
        "rms_theta_err_rad",
        "rms_y3_m_s2",
        "max_abs_u1_v",
    ] {
        assert_eq!(ja[k], jb[k], "{k}");
    }
    assert_eq!(jb["csv_every"], 10);
    // No progress bar when stderr is not a terminal (on a terminal every run shows one).
    let o = host_sim(&[
        "run",
        "--controller",
        "lqg",
        "--duration",
        "12",
        "--out",
        s(&d.join("c")),
    ]);
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("periods"));
}
