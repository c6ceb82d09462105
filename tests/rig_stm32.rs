//! The STM32F405's rig build (QEMU netduinoplus2): the board reads its own sensors at the tick
//! and steps on them, the host only configures and logs. Under QEMU the ADC path runs (QEMU's
//! ADC answers each software-started conversion with the previous value plus 7, 12-bit), and
//! TIM1/TIM8 are not modelled (they read 0: the encoder path is compiled, not exercised). The
//! test shows that every tick took a new conversion, that the readings are converted in the
//! simulator's units, that the commands are the in-process controller's on the same readings
//! bit for bit, and that the rig board refuses a host's samples and a PIL session.

use fip_firmware::sensors::{accel_m_s2, ACCEL_M_S2_PER_LSB};
use fip_host_sim::firmware_image;
use fip_host_sim::pil::qemu::Machine;
use fip_host_sim::pil::rig::{self, RigPeriod};
use fip_host_sim::pil::{settings_of, PilOptions, PilSession};
use fip_host_sim::sim::link::{ControllerLink, InProcess};
use fip_shared::frame::{board, Message};
use fip_shared::{ControllerMode, SensorSample};
use fip_tests::pil::{bits, scratch};
use std::path::PathBuf;
use std::sync::OnceLock;

/// The rig image (copied aside) and the PIL image, built once in this order: the two builds
/// share one output path, and the PIL image must be the one left there.
fn images() -> &'static (PathBuf, PathBuf) {
    static ELFS: OnceLock<Result<(PathBuf, PathBuf), String>> = OnceLock::new();
    ELFS.get_or_init(|| {
        let rig = firmware_image::locate_rig(None).map_err(|e| format!("{e:#}"))?;
        let pil =
            firmware_image::locate_for(Machine::Stm32f405, None).map_err(|e| format!("{e:#}"))?;
        Ok((rig, pil))
    })
    .as_ref()
    .unwrap_or_else(|e| panic!("building the STM32 images: {e}"))
}

fn rig_elf() -> PathBuf {
    images().0.clone()
}

fn pil_elf() -> PathBuf {
    images().1.clone()
}

/// The controller's defaults at the board's 10 V / 1 N full scale.
fn board_config() -> fip_firmware::Config {
    fip_firmware::Config {
        u1_max_v: 10.0,
        u2_max_n: 1.0,
        ..Default::default()
    }
}

#[test]
fn the_rig_board_reads_its_adc_at_every_tick_and_commands_what_the_host_build_would() {
    let mode = ControllerMode::Coordinated;
    let mut pil = PilSession::start_with(
        &PilOptions::rig(),
        &rig_elf(),
        &scratch("stm32-rig"),
        mode,
        settings_of(&board_config()),
        0,
    )
    .unwrap();
    assert_eq!(pil.hello.board, board::STM32F405_RIG);
    let periods = 600;
    let mut log: Vec<RigPeriod> = Vec::with_capacity(periods);
    let counters = rig::record(&mut pil.link, periods, |p| {
        log.push(*p);
        true
    })
    .unwrap();
    assert_eq!(counters.periods, periods);
    assert_eq!((counters.unpaired, counters.host_bad_frames), (0, 0));
    // Every 50 periods a status frame (the link's STATUS_EVERY).
    assert!(counters.status_frames >= 11, "{counters:?}");
    let mut host = InProcess::with_config(mode, board_config());
    for (k, p) in log.iter().enumerate() {
        let s = p.sample;
        assert_eq!(
            s.seq as usize, k,
            "one reading a tick, numbered from the run's start"
        );
        // Timed on the board's clock at the tick: the run's first tick at 0, the others one
        // period apart to the microsecond (no host traffic delays them). The first may be
        // entered a few microseconds late, when the Config's own handling (the tick task,
        // pended by the receive interrupt) still ran at its timer update.
        match k {
            0 => assert_eq!(s.t_us, 0),
            1 => assert!(s.t_us.abs_diff(2_000) < 100, "seq 1 at {} us", s.t_us),
            _ => assert_eq!(
                s.t_us - log[1].sample.t_us,
                (k as u64 - 1) * fip_shared::SAMPLE_PERIOD_US,
                "seq {k}"
            ),
        }
        // A new conversion each tick: QEMU's k-th conversion is 7 (k + 1), 12-bit.
        let raw = ((7 * (k + 1)) % 4096) as u16;
        assert_eq!(s.y3_m_s2, accel_m_s2(raw), "seq {k}: ADC reading {raw}");
        // TIM1 and TIM8 read 0 under QEMU: both encoders at their zero.
        assert_eq!((s.y1_m, s.y2_rad), (0.0, 0.0));
        let expect = host.exchange(&s).unwrap();
        assert_eq!(bits(&p.command), bits(&expect), "seq {k}");
    }
    // The readings cover the ADC's range (the wrap at 4096 included), so the conversion is
    // checked at both ends: about -5 g to +5 g.
    let (lo, hi) = log.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(p.sample.y3_m_s2), hi.max(p.sample.y3_m_s2))
    });
    assert!(
        lo <= -2040.0 * ACCEL_M_S2_PER_LSB && hi >= 2040.0 * ACCEL_M_S2_PER_LSB,
        "{lo} {hi}"
    );
    // The commands moved: the controller acts on the readings.
    assert!(log.iter().any(|p| p.command.u2_n != 0.0));
    // A sample from the host is refused (a Nack), and the board's figures say so.
    pil.link
        .send(&Message::Sample(SensorSample::default()))
        .unwrap();
    let st = pil.link.stats().unwrap();
    assert_eq!(st.bad_frames, 1, "{st:?}");
    assert!(st.steps as usize >= periods && st.stale == 0, "{st:?}");
    println!(
        "rig under QEMU: {} periods logged, {} status frames; board: {} steps, {} stale, max {} instructions a step",
        counters.periods, counters.status_frames, st.steps, st.stale, st.max_step_instructions
    );
    pil.finish().unwrap();
}

#[test]
fn a_pil_session_refuses_the_rig_image_and_a_rig_session_the_pil_image() {
    for (opts, elf, name, why) in [
        (
            PilOptions::lockstep(Machine::Stm32f405),
            rig_elf(),
            "stm32-rig-as-pil",
            "is a rig build",
        ),
        (
            PilOptions::rig(),
            pil_elf(),
            "stm32-pil-as-rig",
            "is not a rig build",
        ),
    ] {
        let session = PilSession::start_with(
            &opts,
            &elf,
            &scratch(name),
            ControllerMode::Lqg,
            settings_of(&board_config()),
            0,
        );
        let e = format!("{:#}", session.err().expect(name));
        assert!(e.contains(why), "{name}: {e}");
    }
}

#[test]
fn host_sim_rig_logs_every_period_and_refuses_what_it_cannot_log() {
    let out = fip_tests::out_dir("rig-cli");
    let elf = rig_elf();
    let elf_arg = elf.to_str().unwrap();
    let dir = out.to_str().unwrap();
    fip_tests::host_sim_ok(&[
        "rig",
        "--controller",
        "coordinated",
        "--duration",
        "0.5",
        "--out",
        dir,
        "--firmware",
        elf_arg,
    ]);
    let csv = std::fs::read_to_string(out.join("rig.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 250, "one row a period of 0.5 s");
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], k.to_string());
        let y3: f32 = r[4].parse().unwrap();
        assert_eq!(y3, accel_m_s2(((7 * (k + 1)) % 4096) as u16), "row {k}");
    }
    let s = fip_tests::summary(&out);
    assert_eq!(s["verdict"], "completed", "{s}");
    assert_eq!(s["periods"], 250);
    // The board runs on until the host's stats request: at least the periods logged.
    assert!(s["firmware"]["steps"].as_u64().unwrap() >= 250, "{s}");
    assert_eq!(s["firmware"]["stale"], 0);
    assert_eq!(s["hello"]["board"], board::STM32F405_RIG);
    // `host-sim rig` of the LQG for 0.1 s with `args` fails, saying `why`.
    let refused = |args: &[&str], why: &str| {
        let common = ["rig", "--out", dir, "--controller", "lqg", "--duration"];
        let o = fip_tests::host_sim(&[&common[..], args].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(why), "{args:?}: {err}");
    };
    // A limit above the board's full scale is refused before the run, naming the board's figure.
    let limit = ["0.1", "--firmware", elf_arg, "--u1-max-v", "24"];
    refused(&limit, "full scale of 10 V");
    // The PIL image is not a rig build.
    let pil = pil_elf();
    refused(
        &["0.1", "--firmware", pil.to_str().unwrap()],
        "not a rig build",
    );
    // A duration that is not a time is refused.
    refused(&["NaN"], "--duration");
}
