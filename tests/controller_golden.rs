//! Determinism: the same sample sequence gives bit-identical commands in two runs, and the
//! same bits as when the golden hashes were recorded.
//!
//! The hash is FNV-1a (64 bit) over every command's seq, status, t_us and the bit patterns of
//! u1, u2 and the telemetry floats, for a generated sequence (f64 formula rounded to f32, with a
//! NaN, a repeat and a time jump in it). When a deliberate change to the controller or its
//! coefficients changes the outputs, print the new values with
//! `GOLDEN_PRINT=1 cargo test -p fip-tests --test controller_golden -- --nocapture`
//! (the test still fails on a changed hash) and paste them into `GOLDEN` below (say why in the
//! commit).

use fip_firmware::{ActuatorCommand, Controller, ControllerMode, SensorSample};

const GOLDEN: [(ControllerMode, u64); 4] = [
    (ControllerMode::Lqg, 0x720d66f1b5d5d412),
    (ControllerMode::Decentralized, 0xbb86b7cad46f0184),
    (ControllerMode::Coordinated, 0x91586c2d3bbb1dd6),
    (ControllerMode::Integral, 0xed319282dbb3290b),
];

fn sequence() -> Vec<SensorSample> {
    let mut out = Vec::new();
    let mut t_us = 0u64;
    for k in 0..6000u32 {
        let t = t_us as f64 * 1e-6;
        let mut s = SensorSample {
            seq: k,
            t_us,
            y1_m: (0.03 * (0.9 * t).sin() - 0.01 * t.cos()) as f32,
            y2_rad: (0.17 * (-0.8 * t).exp() * (3.0 * t).cos()) as f32,
            y3_m_s2: (4.0 * (-0.5 * t).exp() * (90.0 * t).sin() + 0.3 * (11.0 * t).cos()) as f32,
            ..Default::default()
        };
        if k == 1000 {
            s.y3_m_s2 = f32::NAN;
        }
        out.push(s);
        if k == 2000 {
            out.push(s); // a repeat
        }
        t_us += if k == 3000 { 10_000 } else { 2_000 };
    }
    out
}

fn fnv(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= *b as u64;
        *h = h.wrapping_mul(0x100_0000_01b3);
    }
}

fn hash_command(h: &mut u64, c: &ActuatorCommand) {
    fnv(h, &c.seq.to_le_bytes());
    fnv(h, &c.status.to_le_bytes());
    fnv(h, &c.t_us.to_le_bytes());
    let t = &c.telemetry;
    for v in [
        c.u1_v,
        c.u2_n,
        t.x_ref_m,
        t.theta_ref_rad,
        t.y3_ref_m_s2,
        t.u_ad1,
        t.u_ad2,
        t.norm_m,
        t.norm_n,
    ] {
        fnv(h, &v.to_bits().to_le_bytes());
    }
    fnv(h, &t.faults.total().to_le_bytes());
}

fn run(mode: ControllerMode) -> u64 {
    let mut c = Controller::new(mode);
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for s in sequence() {
        hash_command(&mut h, &c.step(&s));
    }
    h
}

#[test]
fn two_runs_are_bit_identical_and_match_the_golden_hashes() {
    let print = std::env::var_os("GOLDEN_PRINT").is_some();
    for (mode, golden) in GOLDEN {
        let (a, b) = (run(mode), run(mode));
        assert_eq!(a, b, "{mode:?}: two runs differ");
        // GOLDEN_PRINT prints the lines to paste; the comparison runs all the same (a changed
        // hash fails, printed or not).
        if print {
            println!("    (ControllerMode::{mode:?}, {a:#018x}),");
        }
        assert_eq!(
            a, golden,
            "{mode:?}: hash {a:#018x} != golden {golden:#018x}"
        );
    }
}

/// The modes really differ (a hash that ignored the outputs would pass the test above).
#[test]
fn modes_give_different_outputs() {
    let h: Vec<u64> = GOLDEN.iter().map(|(m, _)| run(*m)).collect();
    for i in 0..h.len() {
        for j in i + 1..h.len() {
            assert_ne!(h[i], h[j]);
        }
    }
}
