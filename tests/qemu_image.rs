//! The cross-built image runs under QEMU (mps2-an386, Cortex-M4): it starts, answers, exits with
//! success on request; a panic or a HardFault on the target ends the run with a failure status;
//! the instruction meter reads a known block right.

use fip_host_sim::firmware_image::{self, Sizes};
use fip_host_sim::pil::qemu::Qemu;
use fip_host_sim::pil::{default_settings, PilSession};
use fip_host_sim::sim::link::ControllerLink;
use fip_shared::ControllerMode;
use fip_tests::pil::{firmware_elf, samples, scratch};
use std::time::Duration;

#[test]
fn image_starts_answers_and_exits_with_success() {
    let elf = firmware_elf();
    let sizes = Sizes::of(&elf).unwrap();
    println!("{}: {sizes}", elf.display());
    assert!(sizes.text > 0 && sizes.flash_bytes() < 64 * 1024, "{sizes}");

    let mut pil = PilSession::start(
        &elf,
        &scratch("image"),
        ControllerMode::Lqg,
        default_settings(),
        3,
    )
    .unwrap();
    for s in samples(3) {
        let c = pil.link.exchange(&s).unwrap();
        assert_eq!((c.seq, c.t_us), (s.seq, s.t_us));
    }
    let report = pil.finish().unwrap();
    assert!(report.exit.success(), "{:?}", report.exit);
    assert!(
        report.console.contains("fip-firmware: start"),
        "{}",
        report.console
    );
    assert!(
        report
            .console
            .contains("fip-firmware: stop after 3 steps, 0 refused frames"),
        "{}",
        report.console
    );
    assert_eq!(report.firmware.steps, 3);
}

#[test]
fn a_panic_on_the_target_fails_the_run() {
    let elf = firmware_image::build("fip-panic").unwrap();
    let mut qemu = Qemu::start_alone(&elf, &scratch("panic")).unwrap();
    let status = qemu.wait(Duration::from_secs(30)).unwrap();
    let console = qemu.console();
    assert!(!status.success(), "a panicking image exited with {status}");
    assert_eq!(status.code(), Some(1), "{console}");
    assert!(console.contains("fip-panic: start"), "{console}");
    assert!(
        console.contains("panic") && console.contains("division by zero on the target"),
        "{console}"
    );
    assert!(!console.contains("unreachable"), "{console}");
}

#[test]
fn a_hardfault_on_the_target_fails_the_run() {
    let elf = firmware_image::build("fip-fault").unwrap();
    let mut qemu = Qemu::start_alone(&elf, &scratch("fault")).unwrap();
    let status = qemu.wait(Duration::from_secs(30)).unwrap();
    let console = qemu.console();
    assert_eq!(status.code(), Some(1), "{status}: {console}");
    assert!(console.contains("fip-fault: HardFault at pc="), "{console}");
    assert!(!console.contains("unreachable"), "{console}");
}

#[test]
fn the_instruction_meter_reads_a_known_block_within_4() {
    let mut pil = PilSession::start(
        &firmware_elf(),
        &scratch("meter"),
        ControllerMode::Lqg,
        default_settings(),
        0,
    )
    .unwrap();
    pil.link.stop().unwrap();
    pil.qemu.wait(Duration::from_secs(10)).unwrap();
    let console = pil.qemu.console();
    let line = console
        .lines()
        .find(|l| l.contains("meter self-check"))
        .unwrap_or_else(|| panic!("no self-check line in {console}"));
    let nums: Vec<i64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    let (measured, known) = (nums[nums.len() - 2], nums[nums.len() - 1]);
    assert_eq!(known, 1002, "{line}");
    assert!((measured - known).abs() <= 4, "{line}");
}
