//! `firmware/run`, the runner of `cargo run` for the target: each image goes where it belongs,
//! chosen from the image itself (the STM32 board's build marker): the silicon build to probe-rs,
//! the QEMU build to QEMU netduinoplus2 (and it starts there), the metering image to QEMU
//! mps2-an386 with `-icount`. One test: it builds the images one after the other into the shared
//! output paths and ends with the PIL images the other tests run.

use fip_host_sim::firmware_image::{self, STM32_BIN, STM32_PACKAGE, STM32_PIL_FEATURES};
use fip_tests::budgets::image;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    firmware_image::workspace_root()
}

/// The command `firmware/run` would start for `elf`.
fn chosen(elf: &Path) -> String {
    let o = Command::new(root().join("firmware/run"))
        .arg(elf)
        .env("FIP_RUN_PRINT", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap().trim().to_string()
}

#[test]
fn each_image_runs_where_it_belongs() {
    let silicon = image(STM32_PACKAGE, STM32_BIN, "", "runner-stm32-silicon");
    let qemu = image(
        STM32_PACKAGE,
        STM32_BIN,
        STM32_PIL_FEATURES,
        "runner-stm32-qemu",
    );
    let mps2 = image("fip-firmware", "fip-firmware", "", "runner-mps2");
    // Last: the PIL images, as the other tests find them.
    image(
        "fip-firmware",
        "fip-firmware",
        firmware_image::FEATURES,
        "mps2-pil",
    );

    let s = chosen(&silicon);
    assert!(s.starts_with("probe-rs run --chip STM32F405RGTx "), "{s}");
    let q = chosen(&qemu);
    assert!(
        q.starts_with("qemu-system-arm -machine netduinoplus2 "),
        "{q}"
    );
    let m = chosen(&mps2);
    assert!(
        m.starts_with("qemu-system-arm -machine mps2-an386 ") && m.contains("-icount shift=0"),
        "{m}"
    );

    // The QEMU build really starts under the runner: its semihosting greeting appears.
    let mut child = Command::new(root().join("firmware/run"))
        .arg(&qemu)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut text = Vec::new();
        let mut buf = [0u8; 256];
        while let Ok(n) = out.read(&mut buf) {
            if n == 0 {
                break;
            }
            text.extend_from_slice(&buf[..n]);
            if String::from_utf8_lossy(&text).contains("fip-stm32f405: start") {
                break;
            }
        }
        String::from_utf8_lossy(&text).into_owned()
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    while !reader.is_finished() && Instant::now() < deadline {
        // A poll: the deadline around it only catches a hang.
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    let text = reader.join().unwrap();
    assert!(
        text.contains("fip-stm32f405: start"),
        "QEMU printed: {text:?}"
    );
}
