//! `host-sim pil`: the image's and the run's figures end up in summary.json next to the
//! runner's own keys. The scenario runner here drives generated samples (the closed loop's
//! runner is `cli::runner::run_with_link`).

use clap::Parser;
use fip_host_sim::cli::common::ScenarioArgs;
use fip_host_sim::cli::pil::{run_with, Args};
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
) -> anyhow::Result<ExitCode> {
    let mut last_seq = 0;
    for s in samples(STEPS) {
        last_seq = link.exchange(&s)?.seq;
    }
    let mut summary = Map::new();
    summary.insert("mode".into(), json!(mode.name()));
    summary.insert("last_seq".into(), json!(last_seq));
    // As the closed loop's runner: the link's keys.
    summary.extend(link.finish());
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(
        args.out.join("summary.json"),
        serde_json::to_string(&Value::Object(summary))?,
    )?;
    Ok(ExitCode::SUCCESS)
}

/// text, data and bss of `elf` as `arm-none-eabi-size` (Berkeley format) prints them.
fn binutils_size(elf: &std::path::Path) -> (u64, u64, u64) {
    let o = std::process::Command::new("arm-none-eabi-size")
        .arg(elf)
        .output()
        .expect("arm-none-eabi-size (Debian binutils-arm-none-eabi)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let nums: Vec<u64> = text
        .lines()
        .nth(1)
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .map(|w| w.parse().unwrap())
        .collect();
    (nums[0], nums[1], nums[2])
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
    // The link's figures, as the protocol fixes them: per period a sample frame (35 B on the
    // wire: kind, seq, t_us, y1..y3, the set-point, CRC-32, the COBS code byte and the closing
    // zero) and a compact command (59 B); one period of the 50 also carries the 91 B status
    // frame (every 50 periods). At 115,200 baud and 10 bits a byte (8N1) the worst period takes
    // 185 x 10 / 115,200 s.
    assert_eq!(s["uart_bytes_per_period"], 35 + 59 + 91, "{s:#}");
    let mean = s["uart_bytes_per_period_mean"].as_f64().unwrap();
    assert!(
        (mean - (50.0 * 94.0 + 91.0) / 50.0).abs() < 1e-9,
        "{mean} B"
    );
    assert_eq!(s["uart_baud"], 115_200);
    let t = s["uart_time_per_period_s"].as_f64().unwrap();
    assert!((t - 185.0 * 10.0 / 115_200.0).abs() < 1e-12, "{t} s");
    assert_eq!(s["board"], "mps2-an386");
    assert_eq!(s["target_ticks"], 0, "mps2-an386 has no control timer");
    assert_eq!(s["stale_samples"], 0);
    assert_eq!(s["overruns"], 0);
    assert!(ips["max"].as_u64().unwrap() > 0);
    assert!(ips["mean"].as_f64().unwrap() <= ips["max"].as_f64().unwrap());
    assert_eq!(ips["budget"], 336_000);
    // The image's sizes as binutils reads them (text + data of flash, data + bss of RAM).
    let (text, data, bss) = binutils_size(&elf);
    assert_eq!(s["flash_bytes"], text + data, "{s:#}");
    assert_eq!(s["static_ram_bytes"], data + bss, "{s:#}");
    assert_eq!(s["firmware_elf"], elf.display().to_string());
    let stack = s["stack_peak_bytes"].as_u64().unwrap();
    assert!(stack > 0 && stack < 32 * 1024, "{stack}");
    assert_eq!(s["pil_link"]["target_refused_frames"], 0);
    let log = std::fs::read_to_string(out.join("pil").join("defmt.log")).unwrap();
    assert!(log.contains("config: mode integral"), "{log}");
}
