//! Property-based fuzzing of the HIL frame checks (`fip_host_sim::hil::frame` and the hello's
//! judgement in `hil::handshake`), through their public API:
//!
//! - bytes of any length: `from_bytes` takes exactly a frame's size, `verify` never panics, and
//!   accepts only frames with the magic word and a checksum that this file recomputes;
//! - a sealed frame verifies, and any change confined to one 32-bit word of it is caught (the
//!   checksum's promise), wherever the word is;
//! - the hello: `mismatch`, `session_refusal` and `judge_answer` on random specs, flags and
//!   sessions never panic, and accept exactly what the protocol (docs/protocol.md) says;
//! - `parse_session` on any text: no panic, and what it accepts prints back to itself.
//!
//! Cases per property: `PROPTEST_CASES` (default 10,000); failures are kept in
//! `tests/proptest-regressions/fuzz_hil_frame.txt`.

use fip_host_sim::hil::frame::{
    reason, CommandFrame, Frame, SampleFrame, WireSpec, FLAG_HELLO, FLAG_REJECT, FRAME_MAGIC,
    ORIGIN_EXTERNAL,
};
use fip_host_sim::hil::handshake::{
    format_session, judge_answer, parse_session, session_refusal, HelloVerdict,
};
use fip_tests::fuzz::config;
use proptest::prelude::*;

/// FNV-1a over 32-bit little-endian words, as docs/protocol.md states it (written here again so
/// that the check does not use the function it checks).
fn fnv_words(bytes: &[u8]) -> u32 {
    let mut h = 0x811c_9dc5u32;
    for w in bytes.chunks_exact(4) {
        h = (h ^ u32::from_le_bytes([w[0], w[1], w[2], w[3]])).wrapping_mul(0x0100_0193);
    }
    h
}

/// Byte offset of the header's checksum word (magic, flags, session, seq, reason, checksum).
const CHECKSUM_AT: usize = 4 + 4 + 8 + 4 + 4;

fn verifies_by_the_book(bytes: &[u8]) -> bool {
    let magic = u32::from_le_bytes(bytes[0..4].try_into().unwrap());
    let sum = u32::from_le_bytes(bytes[CHECKSUM_AT..CHECKSUM_AT + 4].try_into().unwrap());
    let mut zeroed = bytes.to_vec();
    zeroed[CHECKSUM_AT..CHECKSUM_AT + 4].fill(0);
    magic == FRAME_MAGIC && fnv_words(&zeroed) == sum
}

fn check_bytes<F: Frame>(bytes: &[u8]) -> Result<(), TestCaseError> {
    let size = size_of::<F>();
    match F::from_bytes(bytes) {
        None => prop_assert_ne!(bytes.len(), size),
        Some(f) => {
            prop_assert_eq!(bytes.len(), size);
            prop_assert_eq!(f.as_bytes(), bytes);
            prop_assert_eq!(f.verify(), verifies_by_the_book(bytes));
        }
    }
    Ok(())
}

/// Bytes of about a frame's length, sometimes with the magic word and a right checksum.
fn frame_bytes(size: usize) -> impl Strategy<Value = Vec<u8>> {
    (
        prop_oneof![
            6 => Just(size),
            1 => 0..size * 2,
        ],
        prop::collection::vec(any::<u8>(), size * 2),
        0u8..3,
    )
        .prop_map(move |(len, fill, fix)| {
            let mut b = fill[..len].to_vec();
            if len == size && fix > 0 {
                b[0..4].copy_from_slice(&FRAME_MAGIC.to_le_bytes());
                if fix > 1 {
                    b[CHECKSUM_AT..CHECKSUM_AT + 4].fill(0);
                    let sum = fnv_words(&b);
                    b[CHECKSUM_AT..CHECKSUM_AT + 4].copy_from_slice(&sum.to_le_bytes());
                }
            }
            b
        })
}

fn sealed_then_one_word_changed<F: Frame>(
    fill: &[u8],
    word: usize,
    xor: u32,
) -> Result<(), TestCaseError> {
    let mut f = F::from_bytes(&fill[..size_of::<F>()]).unwrap();
    f.seal();
    prop_assert!(f.verify());
    prop_assert!(verifies_by_the_book(f.as_bytes()));
    let mut b = f.as_bytes().to_vec();
    let at = (word % (b.len() / 4)) * 4;
    let w = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) ^ xor;
    b[at..at + 4].copy_from_slice(&w.to_le_bytes());
    let g = F::from_bytes(&b).unwrap();
    prop_assert!(!g.verify(), "word {} ^ {:#x} passed", at / 4, xor);
    Ok(())
}

fn spec() -> impl Strategy<Value = WireSpec> {
    (
        prop_oneof![Just(0u64), any::<u64>()],
        prop_oneof![Just(0u64), Just(42u64), any::<u64>()],
        prop_oneof![0u32..5, any::<u32>()],
        prop_oneof![Just(10f32.to_bits()), Just(1000f32.to_bits()), any::<u32>()],
        prop_oneof![Just(1000f32.to_bits()), any::<u32>()],
        prop_oneof![0u32..3, any::<u32>()],
    )
        .prop_map(
            |(bound_session, coefficients_hash, mode, u1, u2, origin)| WireSpec {
                bound_session,
                coefficients_hash,
                mode,
                u1_max_v_bits: u1,
                u2_max_n_bits: u2,
                origin,
            },
        )
}

/// A second spec: mostly `a` with one field changed (so that matches are common).
fn near(a: WireSpec) -> impl Strategy<Value = WireSpec> {
    (0u8..8, spec()).prop_map(move |(which, b)| {
        let mut c = a;
        match which {
            0 => c.mode = b.mode,
            1 => c.u1_max_v_bits = b.u1_max_v_bits,
            2 => c.u2_max_n_bits = b.u2_max_n_bits,
            3 => c.origin = b.origin,
            4 => c.coefficients_hash = b.coefficients_hash,
            5 => c.bound_session = b.bound_session,
            6 => c = b,
            _ => {}
        }
        c
    })
}

/// Whether `offered` serves a run asking for `wanted`, as docs/protocol.md says: same mode,
/// limits (bit for bit) and origin, and the same coefficients unless an external controller
/// declares its own law (hash 0).
fn matches_by_the_book(wanted: &WireSpec, offered: &WireSpec) -> bool {
    let own_law = offered.origin == ORIGIN_EXTERNAL && offered.coefficients_hash == 0;
    wanted.mode == offered.mode
        && wanted.u1_max_v_bits == offered.u1_max_v_bits
        && wanted.u2_max_n_bits == offered.u2_max_n_bits
        && wanted.origin == offered.origin
        && (wanted.coefficients_hash == offered.coefficients_hash || own_law)
}

proptest! {
    #![proptest_config(config("fuzz_hil_frame"))]

    #[test]
    fn any_bytes_are_checked_without_panic(
        s in frame_bytes(size_of::<SampleFrame>()),
        c in frame_bytes(size_of::<CommandFrame>()),
    ) {
        check_bytes::<SampleFrame>(&s)?;
        check_bytes::<CommandFrame>(&c)?;
        // Each size read as the other frame: refused by length.
        if s.len() != size_of::<CommandFrame>() {
            prop_assert!(CommandFrame::from_bytes(&s).is_none());
        }
    }

    #[test]
    fn any_change_within_one_word_of_a_sealed_frame_is_caught(
        fill in prop::collection::vec(any::<u8>(), size_of::<CommandFrame>().max(size_of::<SampleFrame>())),
        word in any::<usize>(),
        xor in 1u32..,
    ) {
        sealed_then_one_word_changed::<SampleFrame>(&fill, word, xor)?;
        sealed_then_one_word_changed::<CommandFrame>(&fill, word, xor)?;
    }

    #[test]
    fn the_hello_is_judged_as_the_protocol_says(
        (wanted, offered) in spec().prop_flat_map(|a| (Just(a), near(a))),
        session in prop_oneof![Just(0u64), Just(7u64), any::<u64>()],
        flags in prop_oneof![Just(FLAG_HELLO), Just(FLAG_HELLO | FLAG_REJECT), any::<u32>().prop_map(|f| f | FLAG_HELLO)],
        why in prop_oneof![1u32..8, any::<u32>()],
        pid in any::<u32>(),
    ) {
        prop_assert_eq!(WireSpec::mismatch(&wanted, &wanted), None);
        let matches = matches_by_the_book(&wanted, &offered);
        prop_assert_eq!(WireSpec::mismatch(&wanted, &offered).is_none(), matches);
        let bound = offered.bound_session;
        let serves = bound == 0 || bound == session;
        prop_assert_eq!(session_refusal(bound, session).is_none(), serves);
        let v = judge_answer(session, &wanted, flags, why, &offered, pid);
        let accept = flags & FLAG_REJECT == 0 && serves && matches;
        prop_assert_eq!(v == HelloVerdict::Accepted, accept, "{:?}", v);
        if let HelloVerdict::Refused(text) = &v {
            prop_assert!(text.contains(&format!("pid {pid}")), "{}", text);
        }
        // Describing any spec (NaN limits, unknown modes and origins) never panics.
        let _ = offered.describe();
        let _ = reason::describe(why);
    }

    #[test]
    fn session_tokens_parse_back_to_themselves(
        text in prop_oneof![
            any::<u64>().prop_map(|v| format!("{v:x}")),
            any::<u64>().prop_map(|v| format!("0x{v:016X}")),
            "\\PC{0,24}",
        ],
    ) {
        if let Ok(v) = parse_session(&text) {
            prop_assert_ne!(v, 0);
            prop_assert_eq!(parse_session(&format_session(v)).unwrap(), v);
        }
    }
}
