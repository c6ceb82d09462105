//! docs/protocol.md against the Rust types: every layout table (field, offset, type, size), each
//! type's size, alignment and iceoryx2 type name, the flag and reason codes, and the worked
//! checksum example. A struct changed without the document (or the reverse) fails here.

use fip_host_sim::hil::frame::{
    self, checksum, iceoryx2_type_names, reason, CommandFrame, Frame, FrameHeader, SampleFrame,
    WireSpec, FRAME_MAGIC,
};
use fip_shared::{ActuatorCommand, FaultCounters, SensorSample, Telemetry};
use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};

const DOC: &str = include_str!("../docs/protocol.md");

/// One field as the Rust type has it: name, offset, size, type name (last path segment).
#[derive(Debug, PartialEq)]
struct Field {
    name: String,
    offset: usize,
    size: usize,
    ty: String,
}

/// Size and type name of a field, read from the field itself (not restated here).
fn probe<T, F>(_: fn(&T) -> &F) -> (usize, String) {
    let ty = std::any::type_name::<F>();
    (
        size_of::<F>(),
        ty.rsplit("::").next().unwrap_or(ty).to_string(),
    )
}

macro_rules! fields {
    ($t:ty { $($f:ident),* $(,)? }) => {
        vec![$({
            let (size, ty) = probe(|s: &$t| &s.$f);
            Field { name: stringify!($f).into(), offset: offset_of!($t, $f), size, ty }
        }),*]
    };
}

/// The Rust side: per type, (size, alignment, fields in declaration order).
fn rust_layouts() -> BTreeMap<&'static str, (usize, usize, Vec<Field>)> {
    let mut m = BTreeMap::new();
    m.insert(
        "SampleFrame",
        (
            size_of::<SampleFrame>(),
            align_of::<SampleFrame>(),
            fields!(SampleFrame {
                header,
                spec,
                sample
            }),
        ),
    );
    m.insert(
        "CommandFrame",
        (
            size_of::<CommandFrame>(),
            align_of::<CommandFrame>(),
            fields!(CommandFrame {
                header,
                spec,
                command
            }),
        ),
    );
    m.insert(
        "FrameHeader",
        (
            size_of::<FrameHeader>(),
            align_of::<FrameHeader>(),
            fields!(FrameHeader {
                magic,
                flags,
                session,
                seq,
                reason,
                checksum,
                pid
            }),
        ),
    );
    m.insert(
        "WireSpec",
        (
            size_of::<WireSpec>(),
            align_of::<WireSpec>(),
            fields!(WireSpec {
                bound_session,
                coefficients_hash,
                mode,
                u1_max_v_bits,
                u2_max_n_bits,
                origin
            }),
        ),
    );
    m.insert(
        "SensorSample",
        (
            size_of::<SensorSample>(),
            align_of::<SensorSample>(),
            fields!(SensorSample {
                seq,
                reserved,
                t_us,
                y1_m,
                y2_rad,
                y3_m_s2,
                cart_setpoint_m
            }),
        ),
    );
    m.insert(
        "ActuatorCommand",
        (
            size_of::<ActuatorCommand>(),
            align_of::<ActuatorCommand>(),
            fields!(ActuatorCommand {
                seq,
                status,
                t_us,
                u1_v,
                u2_n,
                telemetry
            }),
        ),
    );
    m.insert(
        "Telemetry",
        (
            size_of::<Telemetry>(),
            align_of::<Telemetry>(),
            fields!(Telemetry {
                x_ref_m,
                theta_ref_rad,
                y3_ref_m_s2,
                u_ad1,
                u_ad2,
                norm_m,
                norm_n,
                reserved,
                faults
            }),
        ),
    );
    m.insert(
        "FaultCounters",
        (
            size_of::<FaultCounters>(),
            align_of::<FaultCounters>(),
            fields!(FaultCounters {
                non_finite,
                out_of_range,
                time_jump,
                time_repeat
            }),
        ),
    );
    m
}

/// A layout section of the document: `### `Name`: `type/name`, N bytes, alignment A`, then
/// its table.
#[derive(Debug)]
struct DocLayout {
    name: String,
    type_name: String,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

fn cells(line: &str) -> Vec<String> {
    line.trim()
        .trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect()
}

fn doc_layouts() -> Vec<DocLayout> {
    let mut out: Vec<DocLayout> = Vec::new();
    let mut current: Option<DocLayout> = None;
    for line in DOC.lines() {
        if let Some(h) = line.strip_prefix("### `") {
            if let Some(d) = current.take() {
                out.push(d);
            }
            // Name`: `type`, N bytes, alignment A
            let Some((name, rest)) = h.split_once('`') else {
                continue;
            };
            let parts: Vec<&str> = rest.split('`').collect();
            if parts.len() < 3 || !parts[2].contains("bytes") {
                continue;
            }
            let nums: Vec<usize> = parts[2]
                .split(|c: char| !c.is_ascii_digit())
                .filter_map(|s| s.parse().ok())
                .collect();
            assert_eq!(nums.len(), 2, "size and alignment in {line:?}");
            current = Some(DocLayout {
                name: name.to_string(),
                type_name: parts[1].to_string(),
                size: nums[0],
                align: nums[1],
                fields: Vec::new(),
            });
        } else if line.starts_with("## ") {
            if let Some(d) = current.take() {
                out.push(d);
            }
        } else if let Some(d) = current.as_mut() {
            let c = cells(line);
            if line.starts_with('|') && c.len() >= 4 {
                if let Ok(offset) = c[0].parse::<usize>() {
                    d.fields.push(Field {
                        name: c[1].clone(),
                        offset,
                        ty: c[2].clone(),
                        size: c[3].parse().expect("size column"),
                    });
                }
            }
        }
    }
    if let Some(d) = current {
        out.push(d);
    }
    out
}

#[test]
fn every_documented_layout_is_the_rust_one() {
    let rust = rust_layouts();
    let names: BTreeMap<_, _> = iceoryx2_type_names().into_iter().collect();
    let doc = doc_layouts();
    let documented: Vec<&str> = doc.iter().map(|d| d.name.as_str()).collect();
    let mut expected: Vec<&str> = rust.keys().copied().collect();
    let mut got = documented.clone();
    expected.sort();
    got.sort();
    assert_eq!(got, expected, "the document's layout sections");
    for d in &doc {
        let (size, align, fields) = &rust[d.name.as_str()];
        assert_eq!(d.size, *size, "size of {}", d.name);
        assert_eq!(d.align, *align, "alignment of {}", d.name);
        assert_eq!(
            d.type_name,
            names[d.name.as_str()],
            "type name of {}",
            d.name
        );
        assert_eq!(
            &d.fields, fields,
            "fields of {} (name, offset, size, type)",
            d.name
        );
        // No padding: the fields tile the type.
        let mut end = 0;
        for f in fields {
            assert_eq!(
                f.offset, end,
                "{}.{} follows the field before",
                d.name, f.name
            );
            end += f.size;
        }
        assert_eq!(end, *size, "{}: fields cover the whole type", d.name);
    }
}

#[test]
fn the_type_name_table_is_the_rust_one() {
    for (ty, name) in iceoryx2_type_names() {
        let row = format!("| `{ty}` | `{name}` |");
        assert!(DOC.contains(&row), "docs/protocol.md lacks the row {row}");
    }
}

#[test]
fn flags_and_reasons_are_the_documented_codes() {
    let flags = [
        ("FLAG_WAKE_EVENT", frame::FLAG_WAKE_EVENT),
        ("FLAG_RESYNC", frame::FLAG_RESYNC),
        ("FLAG_END", frame::FLAG_END),
        ("FLAG_REJECT", frame::FLAG_REJECT),
        ("FLAG_REALTIME", frame::FLAG_REALTIME),
        ("FLAG_HELLO", frame::FLAG_HELLO),
        ("FLAG_REFUSED", frame::FLAG_REFUSED),
    ];
    for (name, bit) in flags {
        let row = format!("| `{name}` | {bit:#04x} |");
        assert!(DOC.contains(&row), "docs/protocol.md lacks {row}");
    }
    let reasons = [
        ("CORRUPT", reason::CORRUPT),
        ("OUT_OF_ORDER", reason::OUT_OF_ORDER),
        ("DUPLICATE", reason::DUPLICATE),
        ("WRONG_SESSION", reason::WRONG_SESSION),
        ("SPEC_MISMATCH", reason::SPEC_MISMATCH),
        ("NO_HELLO", reason::NO_HELLO),
    ];
    for (name, code) in reasons {
        let row = format!("| `{name}` | {code} |");
        assert!(DOC.contains(&row), "docs/protocol.md lacks {row}");
    }
    assert!(DOC.contains(&format!("`{FRAME_MAGIC:#010x}`")));
    assert_eq!(&FRAME_MAGIC.to_le_bytes(), b"FIP2");
    assert_eq!((frame::ORIGIN_FIRMWARE, frame::ORIGIN_EXTERNAL), (0, 1));
    assert!(DOC.contains(&format!(
        "{} firmware (`fip_firmware`: the Rust node, the PIL bridge), {} external",
        frame::ORIGIN_FIRMWARE,
        frame::ORIGIN_EXTERNAL
    )));
}

/// The bytes of the worked example (the code block after `<!-- checksum-example -->`) and the
/// checksum the document gives for them.
fn checksum_example() -> (Vec<u8>, u32) {
    let (_, rest) = DOC
        .split_once("<!-- checksum-example -->")
        .expect("the checksum example marker");
    let block = rest.split("```").nth(1).expect("the example's code block");
    let bytes: Vec<u8> = block
        .split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex byte"))
        .collect();
    let after = rest.split("```").nth(2).expect("text after the block");
    let (_, v) = after
        .split_once("checksum = `0x")
        .expect("checksum = `0x...`");
    let hex: String = v.chars().take_while(|c| c.is_ascii_hexdigit()).collect();
    (bytes, u32::from_str_radix(&hex, 16).unwrap())
}

#[test]
fn the_worked_checksum_example_is_what_the_rust_function_computes() {
    let (bytes, documented) = checksum_example();
    let frame = SampleFrame::from_bytes(&bytes).expect("a SampleFrame's length");
    assert!(frame.verify(), "the example verifies");
    assert_eq!(frame.header.checksum, documented);
    let mut zeroed = frame;
    zeroed.header.checksum = 0;
    assert_eq!(checksum(zeroed.as_bytes()), documented);
    // The fields the text names.
    assert_eq!(frame.header.session, 0x0123_4567_89ab_cdef);
    assert_eq!((frame.header.seq, frame.header.pid), (7, 4242));
    assert_eq!(
        frame.header.flags,
        frame::FLAG_WAKE_EVENT | frame::FLAG_RESYNC
    );
    assert_eq!(
        (frame.sample.seq, frame.sample.t_us, frame.sample.y1_m),
        (7, 14000, 0.01)
    );
    assert_eq!((frame.sample.y2_rad, frame.sample.y3_m_s2), (0.1, -1.5));
    // Sealing the same fields again gives the same bytes.
    let mut again = frame;
    again.seal();
    assert_eq!(again.as_bytes(), &bytes[..]);
}

#[test]
fn the_documented_nominal_coefficient_hash_is_the_firmwares() {
    let h = fip_host_sim::sim::link::coefficients_hash(&fip_firmware::coefficients::COEFFICIENTS);
    let s = format!("The nominal design's hash is `{h:016x}`.");
    assert!(DOC.contains(&s), "docs/protocol.md lacks: {s}");
}

/// The rows of the table of "What the plant checks": the field paths it names.
fn checked_fields() -> Vec<String> {
    let (_, rest) = DOC
        .split_once("## What the plant checks")
        .expect("the section What the plant checks");
    let section = rest.split("\n## ").next().unwrap_or("");
    section
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| cells(l)[0].trim_matches('`').to_string())
        .collect()
}

#[test]
fn the_document_says_how_every_field_of_a_command_is_checked() {
    let rust = rust_layouts();
    let fields = |t: &str| rust[t].2.iter().map(|f| f.name.clone()).collect::<Vec<_>>();
    let mut expected = Vec::new();
    for f in fields("CommandFrame") {
        let nested = match f.as_str() {
            "header" => fields("FrameHeader"),
            "spec" => fields("WireSpec"),
            "command" => fields("ActuatorCommand"),
            other => panic!("a new field {other} of CommandFrame"),
        };
        expected.extend(nested.into_iter().map(|n| format!("{f}.{n}")));
    }
    assert_eq!(
        checked_fields(),
        expected,
        "the rows of What the plant checks"
    );
}
