//! Each case is checked against what the `ron` crate itself makes of the same text: its
//! self-describing parse where that keeps the meaning, the typed result where the value is an
//! enum (whose variant names the self-describing parse drops).

use super::*;
use crate::config::{Change, Mode, WaitStrategy};
use serde::de::DeserializeOwned;
use serde_json::json;

/// Our JSON equals ron's own `serde_json::Value` parse of `text`.
fn same_as_ron(text: &str) {
    let ours = ron_to_json(text).unwrap_or_else(|e| panic!("`{text}`: {e}"));
    let theirs: Value = ron::from_str(text).unwrap_or_else(|e| panic!("ron `{text}`: {e}"));
    assert_eq!(ours, theirs, "`{text}`");
}

/// Our JSON read as `T` equals ron's typed parse of `text`.
fn same_typed<T: DeserializeOwned + PartialEq + std::fmt::Debug>(text: &str) -> T {
    let ours: T = serde_json::from_value(ron_to_json(text).unwrap()).unwrap();
    let theirs: T = ron::from_str(text).unwrap();
    assert_eq!(ours, theirs, "`{text}`");
    ours
}

#[test]
fn strings_with_every_ron_escape() {
    same_as_ron(r#""plain""#);
    same_as_ron(r#""quote \" backslash \\ newline \n tab \t cr \r nul \0""#);
    same_as_ron(r#""hex \x41 unicode \u{e9} \u{1F600} and ünïcödé""#);
    same_as_ron(r#""apostrophe \' kept""#);
    same_as_ron(r##"r#"raw "quoted" \n stays"#"##);
    same_as_ron(r#"'c'"#);
    same_as_ron(r#"'\n'"#);
    assert!(ron_to_json(r#""bad \q escape""#).is_err());
    assert!(ron::from_str::<Value>(r#""bad \q escape""#).is_err());
    assert!(ron_to_json(r#""unterminated"#).is_err());
}

#[test]
fn numbers_in_every_ron_form() {
    for text in [
        "0",
        "42",
        "-5",
        "+7",
        "1_000",
        "0x1F",
        "0o17",
        "0b101",
        "-0x10",
        "1.5",
        "-0.25",
        "1e3",
        "1.0e-3",
        "-2.5E+4",
        "1_000.5",
        "18446744073709551615",
    ] {
        same_as_ron(text);
    }
    assert_eq!(ron_to_json("1_000").unwrap(), json!(1000));
    assert_eq!(ron_to_json("0x1F").unwrap(), json!(31));
}

#[test]
fn inf_and_nan_are_ron_floats_without_a_json_form() {
    assert_eq!(ron::from_str::<f64>("inf").unwrap(), f64::INFINITY);
    assert!(ron::from_str::<f64>("NaN").unwrap().is_nan());
    for text in ["inf", "NaN", "-inf"] {
        assert!(ron_to_json(text).is_err(), "{text}");
    }
}

#[test]
fn comments_line_block_and_nested() {
    same_as_ron("// leading\n 5 // trailing");
    same_as_ron("/* block */ [1, /* inside */ 2]");
    same_as_ron("/* outer /* nested */ still comment */ 3");
    same_as_ron("(a: 1, // about a\n b: 2)");
    assert!(ron_to_json("/* never closed 5").is_err());
}

#[test]
fn collections_structs_and_options() {
    same_as_ron("[1, 2, 3]");
    same_as_ron("[1, 2, 3,]");
    same_as_ron("(1, \"two\", 3.0)");
    same_as_ron(r#"{"k": "v", "n": [true, false]}"#);
    same_as_ron("(amplitude: 0.03, start_s: 0.0, end_s: 1.0)");
    same_as_ron("(a: (b: (c: [1])),)");
    same_as_ron("Some(5)");
    same_as_ron("Some((amplitude: 0.1))");
    same_as_ron("None");
    same_as_ron("true");
    // `()` is "no parameters" here; ron reads it as unit (JSON null).
    assert_eq!(ron_to_json("()").unwrap(), json!({}));
    assert_eq!(ron::from_str::<Value>("()").unwrap(), Value::Null);
}

#[test]
fn enum_variants_keep_their_names() {
    assert_eq!(same_typed::<Mode>("Realtime"), Mode::Realtime);
    assert_eq!(
        same_typed::<WaitStrategy>("SpinThenWait(spin_us: 5)"),
        WaitStrategy::SpinThenWait { spin_us: 5 }
    );
    same_typed::<WaitStrategy>("Spin");
    let c = same_typed::<Change>(r#"Switch((plugin: "pd_torsional", params: (k_p: 40.0)))"#);
    assert!(matches!(c, Change::Switch(ref cc) if cc.plugin == "pd_torsional"));
    same_typed::<Change>("Set((k_p: 2, observer: \"rigid\"))");
    same_typed::<Vec<Option<Mode>>>("[Some(Lockstep), None]");
}

#[test]
fn bare_words_and_junk_become_strings() {
    assert_eq!(parse_override_value("bench-2"), json!("bench-2"));
    assert_eq!(parse_override_value(" two words "), json!("two words"));
    assert_eq!(parse_override_value("rigid"), json!("rigid"));
    assert_eq!(parse_override_value("[1, 2"), json!("[1, 2"));
    assert_eq!(parse_override_value("12"), json!(12));
}
