//! Helpers for the integration tests in this directory.

pub mod pil {
    //! Helpers of the QEMU and PIL tests: the image (built once per test binary), a generated
    //! sample sequence, and bitwise comparison of commands.

    use fip_shared::{ActuatorCommand, SensorSample, SAMPLE_PERIOD_US};
    use std::path::PathBuf;
    use std::sync::OnceLock;

    /// The PIL image, built (or reused) once for this process.
    pub fn firmware_elf() -> PathBuf {
        static ELF: OnceLock<Result<PathBuf, String>> = OnceLock::new();
        ELF.get_or_init(|| fip_host_sim::firmware_image::locate(None).map_err(|e| format!("{e:#}")))
            .clone()
            .unwrap_or_else(|e| panic!("building the firmware image: {e}"))
    }

    /// A fresh directory for one test's QEMU files, below the cargo target directory.
    pub fn scratch(name: &str) -> PathBuf {
        let dir = fip_host_sim::firmware_image::workspace_root()
            .join("target")
            .join("pil-tests")
            .join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("creating the scratch directory");
        dir
    }

    /// `n` samples that exercise the controller: smooth motion plus a few refused samples
    /// (NaN, out of range, a time jump) so fault paths run on both builds.
    pub fn samples(n: u32) -> Vec<SensorSample> {
        let mut t_us = 0u64;
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.002;
                let mut s = SensorSample {
                    seq: k,
                    t_us,
                    y1_m: (0.05 * (2.1 * t).sin()) as f32,
                    y2_rad: (0.17 * (-1.3 * t).exp() * (5.0 * t).cos()) as f32,
                    y3_m_s2: (0.8 * (31.0 * t).sin() + 0.1 * (97.0 * t).cos()) as f32,
                    ..Default::default()
                };
                match k {
                    300 => s.y2_rad = f32::NAN,
                    301 => s.y3_m_s2 = f32::INFINITY,
                    450 => s.y1_m = 1.0e6,
                    _ => {}
                }
                t_us += if k == 600 {
                    3 * SAMPLE_PERIOD_US
                } else {
                    SAMPLE_PERIOD_US
                };
                s
            })
            .collect()
    }

    /// Every field of a command as raw bits (so NaN equals NaN and -0 differs from +0).
    pub fn bits(c: &ActuatorCommand) -> Vec<u64> {
        let t = &c.telemetry;
        let f = &t.faults;
        let mut v = vec![c.seq as u64, c.status as u64, c.t_us];
        v.extend(
            [
                c.u1_v,
                c.u2_n,
                t.x_ref_m,
                t.theta_ref_rad,
                t.y3_ref_m_s2,
                t.u_ad1,
                t.u_ad2,
                t.norm_m,
                t.norm_n,
                t.reserved,
            ]
            .map(|x| x.to_bits() as u64),
        );
        v.extend([f.non_finite, f.out_of_range, f.time_jump, f.time_repeat].map(u64::from));
        v
    }
}
