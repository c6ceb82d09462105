//! `host-sim rig --controller MODE --duration S --out DIR [--firmware ELF | --connect ADDR]`: a
//! board that reads its own sensors (the STM32F405's `rig` build) runs the controller on them;
//! this command only configures it (free-running, limits checked against the board's full
//! scale) and logs its stream. Without `--connect` the rig image runs under QEMU netduinoplus2
//! (its ADC is QEMU's generated sequence and its encoders read 0: a check of the path, not a
//! rig); with `--connect HOST:PORT` the link is a TCP byte stream to a board's USART (for
//! example `ser2net` on the board's serial adapter at 2 Mbaud 8N1).
//!
//! Writes `rig.csv` (one row a period: the reading, the command, its telemetry and its cost) and
//! `summary.json` (the verdict, the host's and the board's counters, the board's `Hello`, the
//! command line). A period whose reading or command was lost, a frame refused on either side, or
//! one the board could not send (`tx_dropped`), fails the verdict (exit 3). SIGINT or SIGTERM ends
//! the run with the rows so far, the board stopped, `"interrupted": true`, exit 128 + signal.

use super::common::ControllerArg;
use crate::firmware_image::{self, Sizes};
use crate::pil::link::PilLink;
use crate::pil::qemu::{Machine, Qemu};
use crate::pil::rig::{self, RigCounters, RigPeriod};
use crate::pil::{settings_of, PilOptions, CONNECT_TIMEOUT, EXIT_TIMEOUT, REPLY_TIMEOUT};
use crate::sim::interrupt;
use fip_shared::frame::{FirmwareStats, Hello, LinkMode};
use fip_shared::{ControllerMode, SAMPLE_PERIOD_S};
use serde_json::json;
use std::io::{BufWriter, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Controller configuration run on the board.
    #[arg(long, value_enum)]
    pub controller: ControllerArg,
    /// How long to log (s of the board's time).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Output directory for rig.csv and summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// The rig image to run under QEMU (default: built with feature `rig`).
    #[arg(long, conflicts_with = "connect")]
    pub firmware: Option<PathBuf>,
    /// A board's link as a TCP byte stream (HOST:PORT) instead of QEMU.
    #[arg(long)]
    pub connect: Option<String>,
    /// |u1| limit (V); at most the board's full scale (its Hello), which is the default.
    #[arg(long = "u1-max-v")]
    pub u1_max_v: Option<f32>,
    /// |u2| limit (N); at most the board's full scale, which is the default.
    #[arg(long = "u2-max-n")]
    pub u2_max_n: Option<f32>,
}

/// The columns of rig.csv.
const HEADER: &str = "seq,t_s,y1_m,y2_rad,y3_m_s2,u1_v,u2_n,status,x_ref_m,theta_ref_rad,\
                      y3_ref_m_s2,u_ad1,u_ad2,norm_m,norm_n,faults,instructions";

fn row(out: &mut impl Write, p: &RigPeriod) -> std::io::Result<()> {
    let (s, c, t) = (&p.sample, &p.command, &p.command.telemetry);
    writeln!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        s.seq,
        s.t_us as f64 * 1e-6,
        s.y1_m,
        s.y2_rad,
        s.y3_m_s2,
        c.u1_v,
        c.u2_n,
        c.status,
        t.x_ref_m,
        t.theta_ref_rad,
        t.y3_ref_m_s2,
        t.u_ad1,
        t.u_ad2,
        t.norm_m,
        t.norm_n,
        t.faults.total(),
        p.instructions
    )
}

/// The controller's settings: its defaults within the board's full scale, or the limits asked.
fn settings_for(args: &Args, hello: &Hello) -> fip_shared::frame::ControllerSettings {
    let mut config = fip_firmware::settings::default_for(&hello.full_scale);
    if let Some(v) = args.u1_max_v {
        config.u1_max_v = v;
    }
    if let Some(n) = args.u2_max_n {
        config.u2_max_n = n;
    }
    settings_of(&config)
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0) {
        anyhow::bail!(
            "--duration {} must be positive (at most a day)",
            args.duration
        );
    }
    interrupt::install()?;
    let mode = ControllerMode::from(args.controller);
    let periods = (args.duration / SAMPLE_PERIOD_S).round() as usize;
    std::fs::create_dir_all(&args.out)?;
    let csv_path = args.out.join("rig.csv");
    let mut csv = BufWriter::new(std::fs::File::create(&csv_path)?);
    writeln!(csv, "{HEADER}")?;
    let mut write_error = None;
    let mut on_period = |p: &RigPeriod| {
        if let Err(e) = row(&mut csv, p) {
            write_error = Some(e);
            return false;
        }
        if p.sample.seq.is_multiple_of(500) {
            eprint!(
                "\rrig: {:.0} / {:.0} s",
                p.sample.t_us as f64 * 1e-6,
                args.duration
            );
        }
        interrupt::requested().is_none()
    };
    let (image, logged) = match &args.connect {
        None => {
            let elf = firmware_image::locate_rig(args.firmware.as_deref())?;
            println!(
                "rig image {} (QEMU netduinoplus2): {}",
                elf.display(),
                Sizes::of(&elf)?
            );
            let files = args.out.join("qemu");
            let (mut qemu, stream) = Qemu::start_on(
                Machine::Stm32f405,
                PilOptions::rig().clock,
                &elf,
                &files,
                CONNECT_TIMEOUT,
                &[],
            )?;
            stream.set_read_timeout(Some(REPLY_TIMEOUT))?;
            let logged = log(
                &mut PilLink::new(stream, 0),
                mode,
                &args,
                periods,
                &mut on_period,
            )
            .map_err(|e| anyhow::anyhow!("{e}; QEMU console:\n{}", qemu.console()))?;
            let exit = qemu.wait(EXIT_TIMEOUT)?;
            if !exit.success() {
                anyhow::bail!("QEMU ended with {exit}; console:\n{}", qemu.console());
            }
            (elf.display().to_string(), logged)
        }
        Some(addr) => {
            let logged = log(&mut connect(addr)?, mode, &args, periods, &mut on_period)?;
            (format!("tcp:{addr}"), logged)
        }
    };
    eprintln!();
    csv.flush()?;
    if let Some(e) = write_error {
        anyhow::bail!("writing {}: {e}", csv_path.display());
    }
    let (hello, counters, firmware) = logged;
    write_summary(&args.out, mode, &image, &hello, &counters, &firmware)
}

/// One rig run over `link`: the board's Hello (a rig build, or refused), the configuration
/// (free-running; the limits within its full scale), the log, its figures, and the stop.
fn log<S: Read + Write>(
    link: &mut PilLink<S>,
    mode: ControllerMode,
    args: &Args,
    periods: usize,
    on_period: impl FnMut(&RigPeriod) -> bool,
) -> anyhow::Result<(Hello, RigCounters, FirmwareStats)> {
    let hello = link.wait_hello()?;
    if !rig::is_rig(hello.board) {
        anyhow::bail!(
            "the board is not a rig build (its Hello names board {}): its samples come over \
             the link; use `host-sim pil`",
            hello.board
        );
    }
    link.link_mode = LinkMode::FreeRunning;
    link.configure(mode, settings_for(args, &hello), 0)?;
    let counters = rig::record(link, periods, on_period)?;
    let firmware = link.stats()?;
    link.stop_and_drain()?;
    Ok((hello, counters, firmware))
}

fn connect(addr: &str) -> anyhow::Result<PilLink<TcpStream>> {
    let sock = addr
        .to_socket_addrs()
        .map_err(|e| anyhow::anyhow!("--connect {addr}: {e}"))?
        .next()
        .ok_or_else(|| anyhow::anyhow!("--connect {addr}: no address"))?;
    let stream = TcpStream::connect_timeout(&sock, CONNECT_TIMEOUT)
        .map_err(|e| anyhow::anyhow!("--connect {addr}: {e}"))?;
    stream.set_read_timeout(Some(REPLY_TIMEOUT))?;
    Ok(PilLink::new(stream, 0))
}

/// Whether the run's link lost nothing: every reading paired with its command, no frame refused
/// on either side, none the board could not send.
fn link_clean(counters: &RigCounters, firmware: &FirmwareStats) -> bool {
    counters.unpaired == 0
        && counters.host_bad_frames == 0
        && firmware.bad_frames == 0
        && firmware.tx_dropped == 0
}

fn write_summary(
    out: &Path,
    mode: ControllerMode,
    image: &str,
    hello: &Hello,
    counters: &RigCounters,
    firmware: &FirmwareStats,
) -> anyhow::Result<ExitCode> {
    let interrupted = interrupt::requested();
    let clean = link_clean(counters, firmware);
    let verdict = match (interrupted, clean) {
        (_, false) => "link_errors",
        (Some(_), true) => "interrupted",
        (None, true) => "completed",
    };
    let summary = json!({
        "verdict": verdict,
        "interrupted": interrupted.is_some(),
        "controller": mode.name(),
        "link": format!("rig:{image}"),
        "periods": counters.periods,
        "unpaired_periods": counters.unpaired,
        "status_frames": counters.status_frames,
        "host_bad_frames": counters.host_bad_frames,
        "firmware": {
            "steps": firmware.steps,
            "ticks": firmware.ticks,
            "stale": firmware.stale,
            "overruns": firmware.overruns,
            "bad_frames": firmware.bad_frames,
            "tx_dropped": firmware.tx_dropped,
            "host_lost": firmware.host_lost,
            "max_step_instructions": firmware.max_step_instructions,
            "stack_peak_bytes": firmware.stack_peak_bytes,
        },
        "hello": {
            "board": hello.board,
            "uart_baud": hello.uart_baud,
            "u1_full_scale_v": hello.full_scale.u1_v,
            "u2_full_scale_n": hello.full_scale.u2_n,
            "reset_cause": hello.reset_cause,
            "clock": hello.clock,
        },
        "command_line": std::env::args().collect::<Vec<_>>().join(" "),
    });
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!(
        "rig: {verdict}: {} periods logged ({} unpaired, {} refused by the host, {} by the \
         board, {} not sent by the board); board: {} steps, {} stale, {} overruns, max {} \
         instructions a step",
        counters.periods,
        counters.unpaired,
        counters.host_bad_frames,
        firmware.bad_frames,
        firmware.tx_dropped,
        firmware.steps,
        firmware.stale,
        firmware.overruns,
        firmware.max_step_instructions
    );
    println!("wrote {} and summary.json", out.join("rig.csv").display());
    Ok(match (interrupted, clean) {
        (_, false) => ExitCode::from(3),
        (Some(sig), true) => ExitCode::from(interrupt::exit_code(sig)),
        (None, true) => ExitCode::SUCCESS,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_frame_lost_or_refused_on_either_side_fails_the_link() {
        let (c, f) = (RigCounters::default(), FirmwareStats::default());
        assert!(link_clean(&c, &f));
        let lost = [
            RigCounters { unpaired: 1, ..c },
            RigCounters {
                host_bad_frames: 1,
                ..c
            },
        ];
        for c in lost {
            assert!(!link_clean(&c, &f), "{c:?}");
        }
        for f in [
            FirmwareStats { bad_frames: 1, ..f },
            FirmwareStats { tx_dropped: 1, ..f },
        ] {
            assert!(!link_clean(&c, &f), "{f:?}");
        }
    }
}
