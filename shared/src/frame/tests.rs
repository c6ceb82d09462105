//! The codec's tests: every message round-trips bit-exactly, every single-byte corruption is
//! refused, a broken frame does not hide the next one, and a period fits a real line.

use super::*;
use crate::{ActuatorCommand, ControllerMode, FaultCounters, SensorSample};

fn sample(seq: u32) -> SensorSample {
    SensorSample {
        seq,
        reserved: 0,
        t_us: seq as u64 * 2000 + (1 << 40),
        y1_m: -0.125,
        y2_rad: f32::from_bits(0x3DCC_CCCD),
        y3_m_s2: f32::MIN_POSITIVE,
        cart_setpoint_m: 0.25,
    }
}

fn command() -> ActuatorCommand {
    let mut c = ActuatorCommand {
        seq: 7,
        status: 3,
        t_us: 14_000,
        u1_v: 1.5,
        u2_n: -0.0,
        ..Default::default()
    };
    c.telemetry.norm_m = 2.5;
    c.telemetry.faults.time_jump = 9;
    c
}

fn all_messages() -> [Message; 10] {
    [
        Message::Hello(Hello {
            board: board::STM32F405,
            uart_baud: 2_000_000,
            full_scale: OutputFullScale {
                u1_v: 10.0,
                u2_n: 1.0,
            },
            reset_cause: reset_cause::WATCHDOG | reset_cause::PIN,
            clock: clock_source::HSI_PLL_FALLBACK,
        }),
        Message::Config {
            mode: ControllerMode::Integral,
            link: LinkMode::FreeRunning,
            status_every: 50,
            budget_instructions: 0,
            settings: ControllerSettings {
                u1_max_v: 10.0,
                u2_max_n: 2.5,
                observer: 1,
                y1_max_m: 1.0,
                y2_max_rad: 1.6,
                y3_max_m_s2: 5000.0,
                time_tolerance_us: 500,
                hold_limit: 3,
                flags: 0b10,
            },
        },
        Message::ConfigAck {
            mode: ControllerMode::Lqg,
            link: LinkMode::Lockstep,
            budget_instructions: 336_000,
            refused: 2,
        },
        Message::Sample(sample(0)),
        Message::Command(CommandFrame::of(&command(), 1234)),
        Message::StatsRequest,
        Message::Status(FirmwareStats {
            last_seq: 9,
            faults: FaultCounters {
                non_finite: 1,
                out_of_range: 2,
                time_jump: 3,
                time_repeat: 4,
            },
            ticks: 10,
            steps: 1,
            stale: 11,
            overruns: 3,
            bad_frames: 2,
            repeats: 7,
            max_step_instructions: 4,
            stack_peak_bytes: 5,
            stack_painted_bytes: 6,
            host_lost: 12,
            host_lost_after_ns: 13,
            host_lost_after_ticks: 15,
            config_refused: 14,
            tx_dropped: 16,
            tick_span_ns: 1 << 40,
        }),
        Message::Stop,
        Message::Nack { bad_frames: 0 },
        Message::SampleRequest { tick: 0x0102_0304 },
    ]
}

fn feed(d: &mut Deframer, bytes: &[u8]) -> Option<Result<Message, FrameError>> {
    let mut last = None;
    for &b in bytes {
        if let Some(r) = d.push(b) {
            last = Some(r);
        }
    }
    last
}

#[test]
fn a_compact_sample_decodes_to_the_sample_and_others_go_in_full() {
    let mut out = [0u8; MAX_FRAME];
    let s = SensorSample {
        seq: 7,
        t_us: 7 * crate::SAMPLE_PERIOD_US,
        y1_m: 0.25,
        y2_rad: -0.0,
        y3_m_s2: f32::from_bits(0x7fc0_0001),
        ..Default::default()
    };
    let m = SampleCompact::of(&s);
    assert!(matches!(m, Message::SampleCompact(_)));
    let n = encode(&m, &mut out);
    assert_eq!((n, wire_len(&Message::Sample(s))), (23, 35));
    match feed(&mut Deframer::new(), &out[..n]) {
        Some(Ok(Message::Sample(d))) => {
            assert_eq!((d.seq, d.t_us), (s.seq, s.t_us));
            assert_eq!(d.y2_rad.to_bits(), s.y2_rad.to_bits());
            assert_eq!(d.y3_m_s2.to_bits(), s.y3_m_s2.to_bits());
        }
        other => panic!("{other:?}"),
    }
    // Off the period grid, or a field the compact frame does not carry: the full frame.
    let off = SensorSample { t_us: 1, ..s };
    assert!(matches!(SampleCompact::of(&off), Message::Sample(_)));
    let extra = SensorSample { reserved: 1, ..s };
    assert!(matches!(SampleCompact::of(&extra), Message::Sample(_)));
    let setpoint = SensorSample {
        cart_setpoint_m: 0.1,
        ..s
    };
    assert!(matches!(SampleCompact::of(&setpoint), Message::Sample(_)));
}

#[test]
fn every_message_round_trips_bit_exactly() {
    let mut d = Deframer::new();
    for m in all_messages() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&m, &mut out);
        assert_eq!(out[n - 1], 0);
        assert!(out[..n - 1].iter().all(|&b| b != 0));
        assert_eq!(feed(&mut d, &out[..n]), Some(Ok(m)));
    }
    // -0.0 keeps its sign bit.
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&all_messages()[4], &mut out);
    match feed(&mut d, &out[..n]) {
        Some(Ok(Message::Command(c))) => assert_eq!(c.u2_n.to_bits(), 0x8000_0000),
        other => panic!("{other:?}"),
    }
}

#[test]
fn every_single_byte_corruption_is_refused() {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&Message::Sample(sample(3)), &mut out);
    for i in 0..n - 1 {
        for flip in [0x01u8, 0x80, 0xFF] {
            let mut bad = out;
            bad[i] ^= flip;
            if bad[i] == 0 {
                continue; // a zero splits the frame: covered below
            }
            let mut d = Deframer::new();
            let r = feed(&mut d, &bad[..n]);
            assert!(matches!(r, Some(Err(_))), "byte {i} ^ {flip:#x}: {r:?}");
        }
    }
}

#[test]
fn a_broken_frame_does_not_hide_the_next_one() {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&Message::Sample(sample(5)), &mut out);
    let mut d = Deframer::new();
    // Truncated frame (a lost tail), then line noise with a zero inside, then a good frame.
    let mut r = feed(&mut d, &out[..n / 2]);
    assert_eq!(r, None);
    r = feed(&mut d, &[0x00]);
    assert!(matches!(r, Some(Err(_))));
    r = feed(&mut d, &[0x55, 0x02, 0x00, 0x00, 0x00]);
    assert!(matches!(r, Some(Err(_))));
    assert_eq!(
        feed(&mut d, &out[..n]),
        Some(Ok(Message::Sample(sample(5))))
    );
}

#[test]
fn overlong_garbage_is_refused_and_forgotten() {
    let mut d = Deframer::new();
    let garbage = [0xA5u8; 3 * MAX_FRAME];
    assert_eq!(feed(&mut d, &garbage), None);
    assert_eq!(d.push(0), Some(Err(FrameError::TooLong)));
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&Message::Stop, &mut out);
    assert_eq!(feed(&mut d, &out[..n]), Some(Ok(Message::Stop)));
}

/// A raw frame (kind, payload, a good CRC), COBS-encoded, without the closing zero.
fn raw_frame(kind: u8, payload: &[u8], enc: &mut [u8; 128]) -> usize {
    let mut raw = [0u8; 100];
    raw[0] = kind;
    raw[1..1 + payload.len()].copy_from_slice(payload);
    let crc = crc32(&raw[..1 + payload.len()]);
    raw[1 + payload.len()..5 + payload.len()].copy_from_slice(&crc.to_le_bytes());
    cobs::encode(&raw[..5 + payload.len()], enc)
}

#[test]
fn wrong_length_kind_and_mode_are_refused() {
    let mut enc = [0u8; 128];
    let n = raw_frame(kind::SAMPLE, &[1, 2, 3], &mut enc);
    assert_eq!(
        decode(&mut enc[..n]),
        Err(FrameError::Length {
            kind: kind::SAMPLE,
            len: 3
        })
    );
    let n = raw_frame(99, &[], &mut enc);
    assert_eq!(decode(&mut enc[..n]), Err(FrameError::UnknownKind(99)));
    let mut payload = [0u8; config::CONFIG_LEN];
    payload[0] = 9;
    let n = raw_frame(kind::CONFIG, &payload, &mut enc);
    assert_eq!(decode(&mut enc[..n]), Err(FrameError::BadMode(9)));
}

#[test]
fn the_longest_message_fits() {
    for k in 1..=kind::SAMPLE_COMPACT {
        assert!(payload_len(k).unwrap() <= MAX_PAYLOAD, "kind {k}");
    }
    assert_eq!(payload_len(kind::STATUS), Ok(MAX_PAYLOAD));
}

/// The per-period bytes of a real line: sample + command every period, plus a status
/// frame in the worst period; at 2 Mbaud (10 bits a byte) within half a 2 ms period.
#[test]
fn a_period_fits_half_a_period_at_2_mbaud() {
    let msgs = all_messages();
    let sample = wire_len(&msgs[3]);
    let command = wire_len(&msgs[4]);
    let status = wire_len(&msgs[6]);
    assert_eq!((sample, command, status), (35, 59, 91));
    let worst = (sample + command + status) as f64;
    assert!(worst * 10.0 / 2.0e6 <= 0.001, "{worst} B");
    // ...while 115,200 baud would not carry even the steady-state pair.
    assert!((sample + command) as f64 * 10.0 / 115_200.0 > 0.002);
}
