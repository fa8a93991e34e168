//! Property tests (bounded fuzzing) of the parsers that read user and peer input: the RON value
//! parser behind `--set` and `--params`, `--set` overrides applied to an experiment, whole
//! experiment files, and the control-request decoder. Each runs a fixed number of cases so
//! the suite takes seconds: inputs never panic, errors are errors, and what is accepted is
//! consistent (valid after overriding, equal after a round trip).

use backdrive_core::config::{ConfigError, Experiment, Override, ron_to_json};
use backdrive_core::control::{Answer, CONTROL_MSG_BYTES, ControlMsg, Request};
use proptest::prelude::*;
use serde_json::Value;

const BASE: &str = r#"(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
    plant: (k: 99.0, force_sensor: (seed: 3)),
    controller: (plugin: "pd_torsional", params: (k_p: 31.2, k_d: 0.243)),
    schedule: [(cycle: 50, change: Set((k_p: 3.0)))])"#;

/// Pieces of RON (and of things that are almost RON), glued in any order.
fn ron_ish() -> impl Strategy<Value = String> {
    let piece = prop_oneof![
        Just("(".to_string()),
        Just(")".to_string()),
        Just("[".to_string()),
        Just("]".to_string()),
        Just("{".to_string()),
        Just("}".to_string()),
        Just(",".to_string()),
        Just(":".to_string()),
        Just("\"".to_string()),
        Just("'".to_string()),
        Just("\\".to_string()),
        Just("r#\"".to_string()),
        Just("/*".to_string()),
        Just("*/".to_string()),
        Just("//".to_string()),
        Just("\n".to_string()),
        Just("Some".to_string()),
        Just("None".to_string()),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("-".to_string()),
        Just("0x".to_string()),
        Just("1e".to_string()),
        Just("_".to_string()),
        Just("é".to_string()),
        Just("\\u{".to_string()),
        "[a-z_]{1,6}",
        "[0-9.eE+-]{1,8}",
        any::<char>().prop_map(String::from),
    ];
    proptest::collection::vec(piece, 0..24).prop_map(|v| v.concat())
}

/// JSON values with finite numbers, as configs hold them (no `null`: RON writes it as `()`,
/// which reads back as "no parameters", `{}`).
fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(Value::from),
        (-1e12f64..1e12).prop_map(Value::from),
        "[ -~é\n\t\"\\\\]{0,8}".prop_map(Value::String),
    ];
    leaf.prop_recursive(3, 24, 4, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            proptest::collection::btree_map("[a-z_][a-z0-9_]{0,5}", inner, 0..4)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

fn base() -> Experiment {
    Experiment::from_ron_str(BASE, "base.ron").unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    #[test]
    fn ron_value_parser_never_panics(text in ron_ish()) {
        match ron_to_json(&text) {
            Ok(_) => {}
            Err(ConfigError::NonFinite(t)) => prop_assert!(!t.is_empty()),
            Err(ConfigError::Syntax(m)) => prop_assert!(!m.is_empty()),
            Err(e) => prop_assert!(false, "unexpected error kind: {e}"),
        }
    }

    #[test]
    fn ron_value_parser_never_panics_on_any_text(text in any::<String>()) {
        let _ = ron_to_json(&text);
    }

    #[test]
    fn whole_experiment_files_never_panic(cut in 0..BASE.len(), insert in ron_ish()) {
        // A valid file with something spliced in at a random place.
        let at = (0..=cut).rev().find(|&i| BASE.is_char_boundary(i)).unwrap_or(0);
        let text = format!("{}{insert}{}", &BASE[..at], &BASE[at..]);
        if let Ok(e) = Experiment::from_ron_str(&text, "fuzz.ron") {
            prop_assert!(e.validate("again").is_ok());
        }
    }

    #[test]
    fn overrides_never_panic_and_what_they_accept_is_valid(
        path in prop_oneof![
            Just("rate_hz".to_string()),
            Just("duration_s".to_string()),
            Just("controller.params.k_p".to_string()),
            Just("plant.k".to_string()),
            Just("schedule".to_string()),
            Just("mode".to_string()),
            "[a-z_.]{0,20}",
        ],
        value in ron_ish(),
    ) {
        let spec = format!("{path}={value}");
        if let Ok(o) = spec.parse::<Override>()
            && let Ok(e) = base().with_overrides(&[o])
        {
            prop_assert!(e.validate("again").is_ok(), "{spec}");
            prop_assert!(e.cycles() <= backdrive_core::config::MAX_CYCLES);
        }
    }

    #[test]
    fn non_finite_override_values_are_named(
        token in prop_oneof![Just("NaN"), Just("inf"), Just("-inf"), Just("+inf"), Just("1e999")],
        path in prop_oneof![Just("rate_hz"), Just("controller.params.k_p"), Just("plant.k")],
    ) {
        let o: Override = format!("{path}={token}").parse().unwrap();
        let err = base().with_overrides(&[o]).unwrap_err().to_string();
        prop_assert!(err.contains(&format!("`{token}` is not a finite number")), "{err}");
    }

    /// Finite values written by the `ron` crate read back unchanged.
    #[test]
    fn ron_written_values_read_back_equal(v in json_value()) {
        let text = ron::to_string(&v).unwrap();
        prop_assert_eq!(ron_to_json(&text).unwrap(), v, "{}", text);
    }

    #[test]
    fn control_messages_of_any_bytes_decode_or_fail(
        bytes in proptest::collection::vec(any::<u8>(), 0..256),
        len in prop_oneof![Just(None), any::<u32>().prop_map(Some)],
    ) {
        let mut m = ControlMsg::new("").unwrap();
        m.data[..bytes.len()].copy_from_slice(&bytes);
        m.len = len.unwrap_or(bytes.len() as u32);
        let text = m.text();
        prop_assert!(text.len() <= CONTROL_MSG_BYTES * 3, "lossy text stays bounded");
        let _ = serde_json::from_str::<Request>(&text);
        let _ = Answer::from_json(&text);
    }

    #[test]
    fn control_requests_decode_or_fail_and_round_trip(
        op in prop_oneof![
            Just("status"), Just("list"), Just("switch"), Just("set"), Just("Switch"), Just(""),
        ],
        plugin in prop_oneof![Just(None), json_value().prop_map(Some)],
        params in prop_oneof![Just(None), json_value().prop_map(Some)],
        extra in prop_oneof![Just(None), json_value().prop_map(Some)],
    ) {
        let mut m = serde_json::Map::new();
        m.insert("op".into(), Value::from(op));
        for (k, v) in [("plugin", plugin), ("params", params), ("extra", extra)] {
            if let Some(v) = v {
                m.insert(k.into(), v);
            }
        }
        let text = Value::Object(m).to_string();
        if let Ok(req) = serde_json::from_str::<Request>(&text) {
            let again = serde_json::to_string(&req).unwrap();
            prop_assert_eq!(serde_json::from_str::<Request>(&again).unwrap(), req);
        }
    }
}
