//! Property-based fuzzing of the parameter-file loader (`fip_host_sim::params`):
//!
//! - any text (TOML or not): `Params::from_toml_str` never panics;
//! - override files built from the nominal file's own keys (read from it at run time, so new
//!   keys are covered as they come), each value replaced by a number of any kind (NaN, inf,
//!   huge, negative, subnormal, integers out of range), a string, a boolean, an array or a
//!   table, with unknown keys and tables among them: never a panic; an accepted file is
//!   physical (every value finite, the positive ones above zero) and round-trips through
//!   `to_toml_string`; an unknown key or a wrong type is refused naming the key;
//! - `Params::load` of such a file on disk says what `from_toml_str` says of its text.
//!
//! Cases per property: `PROPTEST_CASES` (default 10,000); failures are kept in
//! `tests/proptest-regressions/fuzz_params.txt`.

use fip_host_sim::params::{Params, NOMINAL_TOML};
use fip_tests::fuzz::{config, uniform_f64};
use proptest::prelude::*;
use std::sync::OnceLock;

/// Every key of the nominal file as (table, key, value), "" for the top level.
fn nominal_keys() -> &'static [(String, String, toml::Value)] {
    static KEYS: OnceLock<Vec<(String, String, toml::Value)>> = OnceLock::new();
    KEYS.get_or_init(|| {
        let t: toml::Table = NOMINAL_TOML.parse().unwrap();
        let mut v = Vec::new();
        for (k, val) in &t {
            match val {
                toml::Value::Table(inner) => {
                    for (ik, iv) in inner {
                        v.push((k.clone(), ik.clone(), iv.clone()));
                    }
                }
                _ => v.push((String::new(), k.clone(), val.clone())),
            }
        }
        assert!(v.len() > 20, "{v:?}");
        v
    })
}

/// A TOML value as written in a file.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop_oneof![
            Just("nan".to_string()),
            Just("-nan".to_string()),
            Just("inf".to_string()),
            Just("-inf".to_string()),
            Just("1e308".to_string()),
            Just("1e309".to_string()),
            Just("-1e30".to_string()),
            Just("0.0".to_string()),
            Just("-0.0".to_string()),
            Just("5e-324".to_string()),
            Just("2.2250738585072014e-308".to_string()),
        ],
        6 => any::<f64>().prop_map(|v| format!("{v:?}")),
        3 => uniform_f64(-10.0, 10.0).prop_map(|v| format!("{v:?}")),
        3 => any::<i64>().prop_map(|v| v.to_string()),
        2 => (0i64..20).prop_map(|v| v.to_string()),
        1 => Just("18446744073709551615".to_string()),
        1 => "[a-z0-9]{0,6}".prop_map(|s| format!("\"{s}\"")),
        1 => prop_oneof![Just("\"rk4\""), Just("\"dp5\""), Just("\"etd2\""), Just("\"etd4\""), Just("\"RK4\"")].prop_map(String::from),
        1 => any::<bool>().prop_map(|b| b.to_string()),
        1 => Just("[1.0, 2.0]".to_string()),
        1 => Just("{ a = 1 }".to_string()),
        1 => Just("1979-05-27T07:32:00Z".to_string()),
    ]
}

/// One line of an override file: a nominal key with a fuzzed value, or an unknown key.
#[derive(Clone, Debug)]
enum Line {
    Known(usize, String),
    Unknown(String, String, String),
}

fn line() -> impl Strategy<Value = Line> {
    prop_oneof![
        8 => (0..nominal_keys().len(), value()).prop_map(|(i, v)| Line::Known(i, v)),
        1 => (
            prop_oneof![Just(String::new()), Just("beam".to_string()), "[a-z]{1,6}"],
            "[a-z_]{1,10}",
            value(),
        )
            .prop_map(|(t, k, v)| Line::Unknown(t, k, v)),
    ]
}

/// The file: keys grouped under their tables (a key given twice is left once: TOML refuses a
/// duplicate, which the text property covers).
fn file_of(lines: &[Line]) -> String {
    let mut tables: Vec<(String, Vec<(String, String)>)> = Vec::new();
    for l in lines {
        let (t, k, v) = match l {
            Line::Known(i, v) => {
                let (t, k, _) = &nominal_keys()[*i];
                (t.clone(), k.clone(), v.clone())
            }
            Line::Unknown(t, k, v) => (t.clone(), k.clone(), v.clone()),
        };
        let pos = tables.iter().position(|(name, _)| *name == t);
        let entries = match pos {
            Some(p) => &mut tables[p].1,
            None => {
                tables.push((t, Vec::new()));
                &mut tables.last_mut().unwrap().1
            }
        };
        if !entries.iter().any(|(key, _)| *key == k) {
            entries.push((k, v));
        }
    }
    // Top-level keys first, then each table.
    tables.sort_by_key(|(t, _)| !t.is_empty());
    let mut s = String::new();
    for (t, entries) in tables {
        if !t.is_empty() {
            s.push_str(&format!("[{t}]\n"));
        }
        for (k, v) in entries {
            s.push_str(&format!("{k} = {v}\n"));
        }
    }
    s
}

/// Every numeric field finite, as `validate` promises (through the serialised form, so that
/// fields added later are covered too).
fn all_finite(p: &Params) -> bool {
    let t: toml::Table = p.to_toml_string().parse().unwrap();
    fn walk(v: &toml::Value) -> bool {
        match v {
            toml::Value::Float(f) => f.is_finite(),
            toml::Value::Table(t) => t.values().all(walk),
            toml::Value::Array(a) => a.iter().all(walk),
            _ => true,
        }
    }
    t.values().all(walk)
}

proptest! {
    #![proptest_config(config("fuzz_params"))]

    #[test]
    fn any_text_is_judged_without_panic(text in prop_oneof![
        "\\PC{0,200}",
        "([a-z_\\[\\]=. \"0-9]{0,30}\n){0,8}",
    ]) {
        if let Ok(p) = Params::from_toml_str(&text) {
            prop_assert!(p.validate().is_ok());
        }
    }

    #[test]
    fn fuzzed_override_files_are_refused_or_physical(lines in prop::collection::vec(line(), 0..8)) {
        let text = file_of(&lines);
        match Params::from_toml_str(&text) {
            Ok(p) => {
                prop_assert!(p.validate().is_ok());
                prop_assert!(all_finite(&p), "{:?}", p);
                prop_assert!(p.beam.ei_nm2 > 0.0 && p.cart.mass_kg > 0.0 && p.beam.length_m > 0.0);
                let again = Params::from_toml_str(&p.to_toml_string());
                prop_assert_eq!(again.as_ref().ok(), Some(&p), "{:?}", again.as_ref().err());
                // No unknown key got through.
                for l in &lines {
                    if let Line::Unknown(t, k, _) = l {
                        prop_assert!(
                            nominal_keys().iter().any(|(nt, nk, _)| nt == t && nk == k),
                            "unknown key {}.{} accepted in\n{}", t, k, text
                        );
                    }
                }
            }
            Err(e) => {
                let msg = format!("{e:#}");
                prop_assert!(!msg.is_empty());
                // A file of one unknown key is refused naming it (or its unknown table).
                if let [Line::Unknown(t, k, _)] = lines.as_slice() {
                    if !nominal_keys().iter().any(|(nt, nk, _)| nt == t && nk == k) {
                        prop_assert!(
                            msg.contains(k.as_str()) || (!t.is_empty() && msg.contains(t.as_str())),
                            "{} not named in: {}\n{}", k, msg, text
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn loading_a_file_says_what_the_text_says(lines in prop::collection::vec(line(), 0..6)) {
        let text = file_of(&lines);
        let dir = std::env::temp_dir().join(format!("fip-fuzz-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{:?}.toml", std::thread::current().id()).replace(['(', ')'], ""));
        std::fs::write(&path, &text).unwrap();
        let from_file = Params::load(&path);
        let from_text = Params::from_toml_str(&text);
        prop_assert_eq!(from_file.as_ref().ok(), from_text.as_ref().ok());
        prop_assert_eq!(from_file.is_ok(), from_text.is_ok());
    }
}

/// The nominal file, given as an override of itself, loads as the nominal plant.
#[test]
fn the_nominal_file_overrides_to_itself() {
    assert_eq!(
        Params::from_toml_str(NOMINAL_TOML).unwrap(),
        Params::nominal()
    );
    let lines: Vec<Line> = nominal_keys()
        .iter()
        .enumerate()
        .map(|(i, (_, _, v))| Line::Known(i, v.to_string()))
        .collect();
    assert_eq!(
        Params::from_toml_str(&file_of(&lines)).unwrap(),
        Params::nominal()
    );
}
