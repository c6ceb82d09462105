//! Processor-in-the-loop: the image under QEMU against the host build of the same firmware.
//! Bit-identical commands, repeatable instruction counts within the budget, overruns reported,
//! corrupted frames counted and survived, the defmt log decoded.

use fip_host_sim::firmware_image::Sizes;
use fip_host_sim::pil::link::PilLink;
use fip_host_sim::pil::qemu::Qemu;
use fip_host_sim::pil::{default_settings, PilReport, PilSession, CONNECT_TIMEOUT, REPLY_TIMEOUT};
use fip_host_sim::sim::link::{ControllerLink, ControllerSpec, InProcess, LinkError};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use fip_tests::pil::{bits, firmware_elf, samples, scratch};
use std::io::{Read, Write};
use std::time::Duration;

/// The 2 ms period at 168 MHz, one instruction per cycle.
const BUDGET_168MHZ: u32 = 336_000;
const STEPS: u32 = 1500;

fn in_process(mode: ControllerMode, samples: &[SensorSample]) -> Vec<ActuatorCommand> {
    let mut link = InProcess::new(mode);
    samples.iter().map(|s| link.exchange(s).unwrap()).collect()
}

fn on_target(
    name: &str,
    mode: ControllerMode,
    samples: &[SensorSample],
    budget: u32,
) -> (Vec<ActuatorCommand>, PilReport) {
    let mut pil = PilSession::start_with_budget(
        &firmware_elf(),
        &scratch(name),
        mode,
        default_settings(),
        samples.len(),
        budget,
    )
    .unwrap();
    let commands = samples
        .iter()
        .map(|s| pil.link.exchange(s).unwrap())
        .collect();
    (commands, pil.finish().unwrap())
}

fn assert_bit_identical(
    mode: ControllerMode,
    host: &[ActuatorCommand],
    target: &[ActuatorCommand],
) {
    assert_eq!(host.len(), target.len());
    for (h, t) in host.iter().zip(target) {
        assert_eq!(
            bits(h),
            bits(t),
            "{mode:?} seq {}: host {h:?} target {t:?}",
            h.seq
        );
    }
}

#[test]
fn target_commands_are_bit_identical_and_step_counts_repeat_within_budget() {
    let samples = samples(STEPS);
    for mode in ControllerMode::ALL {
        let host = in_process(mode, &samples);
        let (first, a) = on_target(&format!("ident-{}-a", mode.name()), mode, &samples, 0);
        let (second, b) = on_target(&format!("ident-{}-b", mode.name()), mode, &samples, 0);
        assert_bit_identical(mode, &host, &first);
        assert_bit_identical(mode, &host, &second);

        assert_eq!(a.budget_instructions, BUDGET_168MHZ);
        assert_eq!(a.instructions.len(), STEPS as usize);
        assert_eq!(
            a.instructions, b.instructions,
            "{mode:?}: counts differ between runs"
        );
        let (mean, max) = a.instructions_mean_max();
        println!(
            "{}: instructions per step mean {mean:.1} max {max}; stack peak {} B",
            mode.name(),
            a.firmware.stack_peak_bytes
        );
        assert!(max > 0, "{mode:?}: no instructions measured");
        assert!(
            max < BUDGET_168MHZ,
            "{mode:?}: {max} instructions exceed the budget"
        );
        assert_eq!(a.firmware.overruns, 0);
        assert_eq!(a.firmware.max_step_instructions, max);
        assert_eq!(a.firmware.steps, STEPS);
        assert!(a.firmware.stack_peak_bytes > 0);
        assert!(a.firmware.stack_peak_bytes < a.firmware.stack_painted_bytes);
        let static_ram = Sizes::of(&firmware_elf()).unwrap().static_ram_bytes();
        let ram = static_ram + a.firmware.stack_peak_bytes as u64;
        assert!(ram < 16 * 1024, "static RAM + stack: {ram} B");
        assert_eq!((a.firmware.bad_frames, a.counters.host_bad_frames), (0, 0));
    }
}

#[test]
fn a_step_over_the_budget_is_reported_as_an_overrun() {
    let samples = samples(20);
    // A budget of one instruction: every step overruns.
    let (_, r) = on_target("overrun", ControllerMode::Coordinated, &samples, 1);
    assert_eq!(r.budget_instructions, 1);
    assert_eq!(r.firmware.overruns, 20);
    let warned = r
        .log
        .iter()
        .filter(|l| l.level == "WARN" && l.message.contains("overrun"))
        .count();
    assert_eq!(warned, 20, "{:?}", r.log);
}

#[test]
fn the_defmt_log_arrives_decoded() {
    let (_, r) = on_target("defmt", ControllerMode::Decentralized, &samples(5), 0);
    assert_eq!(r.log_malformed, 0);
    let text: Vec<String> = r.log.iter().map(|l| l.to_string()).collect();
    println!("{}", text.join("\n"));
    assert!(
        text.iter()
            .any(|l| l.starts_with("[INFO] fip-firmware start: budget 336000 instructions")),
        "{text:?}"
    );
    assert!(
        text.iter()
            .any(|l| l.contains("config: mode decentralized, budget 336000")),
        "{text:?}"
    );
    assert!(
        text.iter()
            .any(|l| l.contains("stop: 5 steps, 0 refused frames")),
        "{text:?}"
    );
}

/// Flips the first byte of every `every`-th frame from the target (never into a zero). QEMU
/// sends the UART's bytes one by one, so frames are counted by their closing zeros.
struct CorruptReads<S> {
    inner: S,
    every: u32,
    frames: u32,
    flipped: u32,
    done_this_frame: bool,
}

impl<S: Read> Read for CorruptReads<S> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for b in &mut buf[..n] {
            if *b == 0 {
                self.frames += 1;
                self.done_this_frame = false;
            } else if !self.done_this_frame && self.frames % self.every == self.every - 1 {
                *b = if *b == 0x80 { 0x81 } else { *b ^ 0x80 };
                self.flipped += 1;
                self.done_this_frame = true;
            }
        }
        Ok(n)
    }
}

/// Corrupts every `every`-th `Sample` frame the host writes (one payload byte flipped, never
/// into a zero): line noise on the host-to-target direction. The link writes each frame whole;
/// a COBS frame's second byte is its kind (3, `Sample`).
struct CorruptWrites<S> {
    inner: S,
    every: u32,
    samples: u32,
    injected: u32,
}

impl<S: Read> Read for CorruptWrites<S> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.inner.read(buf)
    }
}

impl<S: Write> Write for CorruptWrites<S> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if buf.len() > 3 && buf[1] == 3 {
            self.samples += 1;
            if self.samples.is_multiple_of(self.every) {
                let mut bad = buf.to_vec();
                bad[2] = if bad[2] == 0x80 { 0x81 } else { bad[2] ^ 0x80 };
                self.injected += 1;
                self.inner.write_all(&bad)?;
                return Ok(buf.len());
            }
        }
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<S: Write> Write for CorruptReads<S> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

#[test]
fn corrupted_frames_both_ways_are_counted_and_survived() {
    let mode = ControllerMode::Coordinated;
    let samples = samples(400);
    let host = in_process(mode, &samples);

    let (mut qemu, stream) =
        Qemu::start_with_link(&firmware_elf(), &scratch("corrupt"), CONNECT_TIMEOUT).unwrap();
    stream.set_read_timeout(Some(REPLY_TIMEOUT)).unwrap();
    let stream = CorruptReads {
        inner: CorruptWrites {
            inner: stream,
            every: 7,
            samples: 0,
            injected: 0,
        },
        every: 11,
        frames: 0,
        flipped: 0,
        done_this_frame: false,
    };
    let mut link = PilLink::new(stream, samples.len());
    link.configure(mode, default_settings(), 0).unwrap();
    // Line noise with no frame in it, and an overlong run, before the first sample.
    link.send_raw(&[0x00, 0x13, 0x37, 0x00]).unwrap();
    let target: Vec<ActuatorCommand> = samples.iter().map(|s| link.exchange(s).unwrap()).collect();
    assert_bit_identical(mode, &host, &target);

    let fw = link.stats().unwrap();
    link.stop().unwrap();
    let status = qemu.wait(Duration::from_secs(10)).unwrap();
    assert!(status.success(), "{status}: {}", qemu.console());

    let c = link.counters;
    let flipped = link.stream().flipped;
    let injected = link.stream().inner.injected;
    println!(
        "host {c:?}, {flipped} answers corrupted, {injected} samples corrupted; target {fw:?}"
    );
    assert!(injected >= 400 / 7, "{injected}");
    // The noise frame and every corrupted sample were refused by the target (and resent)...
    assert_eq!(fw.bad_frames, 1 + injected, "{fw:?} {c:?}");
    // Each refusal the host saw (a Nack, or a frame it could not read: a corrupted Nack or
    // command) made it send the sample again, once.
    assert_eq!(c.resends, c.nacks + c.host_bad_frames, "{c:?}");
    assert!(c.nacks + c.host_bad_frames >= injected, "{c:?}");
    // ...and every corrupted answer by the host, which resent the sample; the target then
    // answered from its last command without stepping again.
    assert!(flipped > 10, "{flipped}");
    assert_eq!(c.host_bad_frames, flipped, "{c:?}");
    assert!(
        fw.repeats >= 1 && fw.repeats <= c.host_bad_frames + 1,
        "{fw:?} {c:?}"
    );
    assert_eq!(fw.steps, 400, "a resend ran a step twice: {fw:?}");
}

/// `configure` keeps its word over PIL: the settings of a spec reach the target (every field of
/// the controller's configuration travels), another design than the image's is refused.
#[test]
fn the_link_configures_the_spec_and_refuses_a_design_the_image_does_not_have() {
    let mode = ControllerMode::Coordinated;
    let samples = samples(50);
    let mut pil = PilSession::start(
        &firmware_elf(),
        &scratch("configure"),
        ControllerMode::Lqg,
        default_settings(),
        samples.len(),
    )
    .unwrap();
    let mut spec = ControllerSpec::nominal(mode);
    spec.config.anti_windup = fip_firmware::AntiWindup::Freeze;
    spec.config.u1_max_v = 10.0;
    ControllerLink::configure(&mut pil.link, &spec).unwrap();
    let target: Vec<ActuatorCommand> = samples
        .iter()
        .map(|s| pil.link.exchange(s).unwrap())
        .collect();
    let mut host = InProcess::of(&spec);
    let host: Vec<ActuatorCommand> = samples.iter().map(|s| host.exchange(s).unwrap()).collect();
    assert_bit_identical(mode, &host, &target);
    let mut other = spec;
    other.coefficients.lqg.k[(0, 0)] += 1.0;
    match ControllerLink::configure(&mut pil.link, &other) {
        Err(LinkError::Refused(why)) => assert!(why.contains("compiled into it"), "{why}"),
        r => panic!("another design was not refused: {r:?}"),
    }
    pil.finish().unwrap();
}
