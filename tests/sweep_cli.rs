//! `host-sim sweep`: the rows and their bytes do not depend on the number of jobs or on
//! sharding, every (point, controller) pair is one row, and the maps are drawn.

use fip_tests::{host_sim_bin, out_dir};
use std::path::Path;
use std::process::Command;

fn sweep(out: &Path, extra: &[&str]) -> String {
    let o = Command::new(host_sim_bin())
        .args([
            "sweep",
            "--grid",
            "beam.ei_nm2=1.0:3.0:3",
            "--grid",
            "tip.mass_kg=0.05:0.2:2",
            "--theta0-deg",
            "10",
            "--duration",
            "3",
            "--controllers",
            "decentralized,coordinated,integral",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(out.join("sweep.csv")).unwrap()
}

#[test]
fn jobs_and_shards_give_the_same_bytes() {
    let d = out_dir("sweep_cli");
    let one = sweep(&d.join("j1"), &["--jobs", "1"]);
    let two = sweep(&d.join("j2"), &["--jobs", "2"]);
    assert_eq!(one, two, "--jobs 1 and --jobs 2 differ");
    // 3 x 2 points, 3 controllers each, plus the header.
    assert_eq!(one.lines().count(), 1 + 3 * 2 * 3);
    let header = one.lines().next().unwrap();
    assert!(header.starts_with("point,beam.ei_nm2,tip.mass_kg,controller,diverged"));
    // Not all alike: the softest beam (EI 1.0, half the nominal) diverges, the nominal does not.
    let soft = one
        .lines()
        .filter(|l| l.starts_with("0,1,"))
        .collect::<Vec<_>>();
    assert!(soft.iter().all(|l| l.contains(",true,")), "{soft:?}");
    assert!(
        one.lines()
            .any(|l| l.contains(",2,0.05,coordinated,false,")),
        "{one}"
    );
    for png in [
        "stability.png",
        "cuts_vs_decentralized.png",
        "cuts_vs_integral.png",
    ] {
        let bytes = std::fs::read(d.join("j1").join(png)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{png}"
        );
    }
    let s1 = sweep(&d.join("s1"), &["--shard", "1/2"]);
    sweep(&d.join("s2"), &["--shard", "2/2"]);
    assert!(s1.lines().count() < one.lines().count());
    let o = Command::new(host_sim_bin())
        .arg("sweep-merge")
        .arg(d.join("s2"))
        .arg(d.join("s1"))
        .arg("--out")
        .arg(d.join("merged"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let merged = std::fs::read_to_string(d.join("merged").join("sweep.csv")).unwrap();
    assert_eq!(merged, one, "merged shards differ from the unsharded sweep");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("j1").join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["runs"], 18);
    assert_eq!(summary["designed_for"], "nominal");
    assert!(summary["provenance"]["git_commit"].as_str().unwrap().len() >= 7);
}

#[test]
fn a_bad_key_fails_before_any_run_naming_it() {
    let d = out_dir("sweep_cli_bad");
    let o = Command::new(host_sim_bin())
        .args(["sweep", "--grid", "beam.stiffness=1:2:2", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("beam.stiffness"), "{err}");
    assert!(!d.join("sweep.csv").exists());
}
