//! `host-sim pil`: the image's and the run's figures end up in summary.json next to the
//! runner's own keys. The scenario runner here drives generated samples (the closed loop's
//! runner is `sim::closed_loop::run_with_link`).

use clap::Parser;
use fip_host_sim::cli::common::ScenarioArgs;
use fip_host_sim::cli::pil::{run_with, Args};
use fip_host_sim::firmware_image::Sizes;
use fip_host_sim::sim::link::ControllerLink;
use fip_shared::ControllerMode;
use fip_tests::pil::{firmware_elf, samples, scratch};
use serde_json::{json, Map, Value};
use std::process::ExitCode;

const STEPS: u32 = 50;

fn sample_runner(
    mode: ControllerMode,
    args: &ScenarioArgs,
    link: &mut dyn ControllerLink,
    extra: &mut dyn FnMut() -> Map<String, Value>,
) -> anyhow::Result<ExitCode> {
    let mut last_seq = 0;
    for s in samples(STEPS) {
        last_seq = link.exchange(&s)?.seq;
    }
    let mut summary = Map::new();
    summary.insert("mode".into(), json!(mode.name()));
    summary.insert("last_seq".into(), json!(last_seq));
    summary.extend(extra());
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(
        args.out.join("summary.json"),
        serde_json::to_string(&Value::Object(summary))?,
    )?;
    Ok(ExitCode::SUCCESS)
}

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: Args,
}

#[test]
fn pil_command_adds_the_targets_figures_to_the_summary() {
    let elf = firmware_elf();
    let out = scratch("cli");
    let cli = Cli::try_parse_from([
        "pil",
        "--controller",
        "integral",
        "--firmware",
        elf.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "0.1",
    ])
    .unwrap();
    run_with(cli.args, sample_runner).unwrap();

    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let s: Value = serde_json::from_str(&text).unwrap();
    println!("{s:#}");
    assert_eq!(s["mode"], "integral");
    assert_eq!(s["last_seq"], STEPS - 1);
    let ips = &s["instructions_per_step_by_mode"]["integral"];
    assert_eq!(ips["steps"], STEPS);
    assert_eq!(s["instructions_per_step"]["max"], ips["max"]);
    assert_eq!(s["instructions_per_step"]["mean"], ips["mean"]);
    // The link's figures: bytes per period (both directions, framing included) and the line.
    let bytes = s["uart_bytes_per_period"].as_u64().unwrap();
    assert!(bytes >= 31 + 59, "{bytes}");
    assert_eq!(s["uart_baud"], 115_200);
    assert_eq!(
        s["uart_time_per_period_s"].as_f64().unwrap(),
        bytes as f64 * 10.0 / 115_200.0
    );
    assert_eq!(s["board"], "mps2-an386");
    assert_eq!(s["target_ticks"], 0, "mps2-an386 has no control timer");
    assert_eq!(s["stale_samples"], 0);
    assert_eq!(s["overruns"], 0);
    assert!(ips["max"].as_u64().unwrap() > 0);
    assert!(ips["mean"].as_f64().unwrap() <= ips["max"].as_f64().unwrap());
    assert_eq!(ips["budget"], 336_000);
    let sizes = Sizes::of(&elf).unwrap();
    assert_eq!(s["flash_bytes"], sizes.flash_bytes());
    assert_eq!(s["static_ram_bytes"], sizes.static_ram_bytes());
    assert_eq!(s["firmware_elf"], elf.display().to_string());
    let stack = s["stack_peak_bytes"].as_u64().unwrap();
    assert!(stack > 0 && stack < 32 * 1024, "{stack}");
    assert_eq!(s["pil_link"]["target_refused_frames"], 0);
    let log = std::fs::read_to_string(out.join("pil").join("defmt.log")).unwrap();
    assert!(log.contains("config: mode integral"), "{log}");
}
