//! Property-based fuzzing of the PIL link's frame codec and deframer (`fip_shared::frame`),
//! through its public API only: `encode`, `decode`, `Deframer`, `wire_len`, `MAX_PAYLOAD`.
//!
//! - Random byte streams: the deframer never panics, and every frame it accepts re-encodes to
//!   the very bytes it was read from.
//! - Random valid-CRC frames of every kind code (0..=255) and every payload length (0 to one past
//!   [`MAX_PAYLOAD`]), built here with a COBS encoder and a CRC-32 of this file's own: accepted
//!   or refused, never a panic; an accepted one re-encodes to the same bytes.
//! - Valid frames among garbage and idle zeros: each is recovered, in order, after any garbage.
//!
//! Cases per property: `PROPTEST_CASES` (default 10,000: the gate; `bash .ci/fuzz N` runs more).
//! A failure is kept in `tests/proptest-regressions/fuzz_frame.txt` (replayed first on every
//! run; commit it) and, once understood, as an explicit case below.

use fip_shared::frame::{decode, encode, wire_len, Deframer, FrameError, Message, SampleCompact};
use fip_shared::frame::{MAX_FRAME, MAX_PAYLOAD};
use fip_tests::fuzz::config;
use proptest::prelude::*;
use std::sync::OnceLock;

/// CRC-32 (IEEE 802.3, reflected), bit by bit: an implementation apart from the codec's table.
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// COBS (Cheshire and Baker 1999) of `raw` with the closing zero: written from the paper's
/// description, apart from the codec's.
fn cobs(raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(raw.len() + raw.len() / 254 + 2);
    for block in raw.split(|&b| b == 0) {
        // Runs of more than 254 non-zero bytes become 0xFF blocks without an implied zero.
        let mut rest = block;
        while rest.len() >= 254 {
            out.push(0xFF);
            out.extend_from_slice(&rest[..254]);
            rest = &rest[254..];
        }
        out.push(rest.len() as u8 + 1);
        out.extend_from_slice(rest);
    }
    out.push(0);
    out
}

/// The wire bytes of a frame `kind | payload | CRC-32 (LE)`.
fn frame(kind: u8, payload: &[u8]) -> Vec<u8> {
    let mut raw = vec![kind];
    raw.extend_from_slice(payload);
    raw.extend_from_slice(&crc32(&raw).to_le_bytes());
    cobs(&raw)
}

/// The codec's encoding of `msg`.
fn encoded(msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(msg, &mut out);
    out[..n].to_vec()
}

/// Whether `msg`, read from `bytes` (closing zero included), encodes back to `bytes`. A compact
/// sample frame decodes as the sample it stands for; its encoding is the compact one the codec
/// chooses for that sample.
fn re_encodes_to(msg: &Message, bytes: &[u8]) -> bool {
    let again = encoded(msg);
    if again == bytes {
        return wire_len(msg) == bytes.len();
    }
    match msg {
        Message::Sample(s) => encoded(&SampleCompact::of(s)) == bytes,
        _ => false,
    }
}

/// A verdict in a comparable form: the message's encoding (a NaN field equals itself bit for
/// bit, which `PartialEq` on the message would deny) or the refusal.
fn verdict(r: &Result<Message, FrameError>) -> Result<Vec<u8>, FrameError> {
    r.as_ref().map(encoded).map_err(|e| *e)
}

/// Feeds `stream` to a fresh deframer; for every frame it answers, the bytes it read (closing
/// zero included) and what it made of them.
fn deframe(stream: &[u8]) -> Vec<(Vec<u8>, Result<Message, FrameError>)> {
    let mut d = Deframer::new();
    let mut current = Vec::new();
    let mut out = Vec::new();
    for &b in stream {
        current.push(b);
        let r = d.push(b);
        if b == 0 {
            let bytes = std::mem::take(&mut current);
            if let Some(r) = r {
                out.push((bytes, r));
            }
        } else {
            assert!(r.is_none(), "an answer before the closing zero");
        }
    }
    out
}

/// The (kind, payload length) pairs the codec accepts, found by trying every one with a zero
/// payload and with a 0x01 payload (a kind whose fields refuse zeros would show with the other).
fn accepted_shapes() -> &'static [(u8, usize)] {
    static SHAPES: OnceLock<Vec<(u8, usize)>> = OnceLock::new();
    SHAPES.get_or_init(|| {
        let mut v = Vec::new();
        for kind in 0..=255u8 {
            for len in 0..=MAX_PAYLOAD + 1 {
                let ok = |fill: u8| {
                    let mut f = frame(kind, &vec![fill; len]);
                    f.pop();
                    decode(&mut f).is_ok()
                };
                if ok(0) || ok(1) {
                    v.push((kind, len));
                }
            }
        }
        v
    })
}

/// A byte stream biased toward zeros (frame ends) so that short frames are common.
fn stream() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![1 => Just(0u8), 6 => any::<u8>(), 1 => 1u8..4],
        0..400,
    )
}

/// A kind code: mostly the codes in use and their neighbours, sometimes any byte.
fn kind() -> impl Strategy<Value = u8> {
    prop_oneof![4 => 0u8..16, 1 => any::<u8>()]
}

/// A payload length: mostly within the longest payload plus one, sometimes longer.
fn payload() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        8 => prop::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD + 1),
        1 => prop::collection::vec(any::<u8>(), MAX_PAYLOAD + 2..MAX_FRAME + 8),
    ]
}

proptest! {
    #![proptest_config(config("fuzz_frame"))]

    #[test]
    fn random_streams_never_panic_and_accepted_frames_re_encode(s in stream()) {
        for (bytes, r) in deframe(&s) {
            if let Ok(msg) = r {
                prop_assert!(re_encodes_to(&msg, &bytes), "{msg:?} from {bytes:02x?}");
            }
        }
    }

    #[test]
    fn valid_crc_frames_of_any_kind_and_length_are_judged_without_panic(
        kind in kind(),
        payload in payload(),
    ) {
        let bytes = frame(kind, &payload);
        let answers = deframe(&bytes);
        prop_assert_eq!(answers.len(), 1);
        let (read, r) = &answers[0];
        prop_assert_eq!(read, &bytes);
        // decode() on the bytes without the closing zero says the same as the deframer.
        let mut direct = bytes[..bytes.len() - 1].to_vec();
        prop_assert_eq!(verdict(&decode(&mut direct)), verdict(r));
        if let Ok(msg) = r {
            prop_assert!(re_encodes_to(msg, &bytes), "{:?} from {:02x?}", msg, bytes);
            prop_assert!(accepted_shapes().contains(&(kind, payload.len())));
        }
    }

    #[test]
    fn valid_frames_among_garbage_are_each_recovered_in_order(
        items in prop::collection::vec(
            prop_oneof![
                // A frame of an accepted shape with random contents.
                3 => (0..accepted_shapes().len(), prop::collection::vec(any::<u8>(), MAX_PAYLOAD + 1))
                    .prop_map(|(i, fill)| {
                        let (kind, len) = accepted_shapes()[i];
                        (true, frame(kind, &fill[..len]))
                    }),
                // Garbage (no zero inside) ended by a zero: a refused frame or a lost one.
                1 => prop::collection::vec(1u8..=255, 0..120).prop_map(|mut g| {
                    g.push(0);
                    (false, g)
                }),
                // Idle line.
                1 => (1usize..4).prop_map(|n| (false, vec![0u8; n])),
            ],
            0..12,
        ),
    ) {
        let stream: Vec<u8> = items.iter().flat_map(|(_, b)| b.clone()).collect();
        // What each valid frame decodes to on its own.
        let expect: Vec<_> = items
            .iter()
            .filter(|(valid, _)| *valid)
            .map(|(_, b)| {
                let mut f = b[..b.len() - 1].to_vec();
                (b.clone(), verdict(&decode(&mut f)))
            })
            .collect();
        let got: Vec<_> = deframe(&stream)
            .into_iter()
            .filter(|(bytes, _)| expect.iter().any(|(e, _)| e == bytes))
            .map(|(bytes, r)| (bytes, verdict(&r)))
            .collect();
        prop_assert_eq!(got, expect);
    }
}

/// Every kind code with every payload length, once (the property above draws them at random):
/// exactly the shapes the codec accepts decode, and each re-encodes to its bytes.
#[test]
fn every_kind_and_length_once() {
    let shapes = accepted_shapes();
    // Hello, Config, ConfigAck, Sample, Command, StatsRequest, Status, Stop, Nack,
    // SampleRequest, SampleCompact: one length each (a codec that took a frame of any length
    // for its kind, or a kind it does not have, would list more).
    assert_eq!(shapes.len(), 11, "{shapes:?}");
    let mut kinds: Vec<u8> = shapes.iter().map(|s| s.0).collect();
    kinds.dedup();
    assert_eq!(kinds.len(), shapes.len(), "one length per kind: {shapes:?}");
    let mut fill = 0x9E37_79B9u32;
    for kind in 0..=255u8 {
        for len in 0..=MAX_PAYLOAD + 1 {
            let payload: Vec<u8> = (0..len)
                .map(|_| {
                    fill = fill.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (fill >> 24) as u8
                })
                .collect();
            let bytes = frame(kind, &payload);
            let mut f = bytes[..bytes.len() - 1].to_vec();
            if let Ok(msg) = decode(&mut f) {
                assert!(shapes.contains(&(kind, len)), "kind {kind} len {len}");
                assert!(re_encodes_to(&msg, &bytes), "{msg:?}");
            }
        }
    }
}

/// The test's own CRC and COBS agree with their published check values, so a fault in them
/// cannot hide one in the codec.
#[test]
fn the_tests_crc_and_cobs_match_their_references() {
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    // Examples of the COBS literature (Cheshire and Baker's encoding, its common test table).
    assert_eq!(cobs(&[0x00]), [0x01, 0x01, 0x00]);
    assert_eq!(cobs(&[0x00, 0x00]), [0x01, 0x01, 0x01, 0x00]);
    assert_eq!(
        cobs(&[0x11, 0x22, 0x00, 0x33]),
        [0x03, 0x11, 0x22, 0x02, 0x33, 0x00]
    );
    assert_eq!(
        cobs(&[0x11, 0x00, 0x00, 0x00]),
        [0x02, 0x11, 0x01, 0x01, 0x01, 0x00]
    );
    // A run of 254 non-zero bytes: an 0xFF block, then an empty one (the codec's convention
    // too; its frames are shorter than 254 bytes, so it never meets one).
    let run: Vec<u8> = (1..=254).collect();
    let mut want = vec![0xFF];
    want.extend_from_slice(&run);
    want.extend_from_slice(&[0x01, 0x00]);
    assert_eq!(cobs(&run), want);
}
