//! Core's schema end to end: parse, positions, validation, overrides, round trips.

use super::*;

const MIN: &str = r#"(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
        plant: (encoder_bits: Some(20), force_sensor: (seed: 3)), disturbance: (step: None),
    controller: (plugin: "pd_torsional", params: (k_p: 31.2, k_d: 0.243)))"#;

#[test]
fn parses_params_as_json_object() {
    let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
    assert_eq!(e.controller.params["k_p"], serde_json::json!(31.2));
    assert_eq!(e.cycles(), 100);
}

#[test]
fn unknown_field_of_a_core_struct_names_file_position_and_field() {
    let text = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,\n controller: (plugin: \"none\", prams: ()))";
    let err = Experiment::from_ron_str(text, "bad.ron")
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("bad.ron:2:"), "{err}");
    assert!(err.contains("prams"), "{err}");
}

#[test]
fn other_top_level_keys_are_kept_unread_as_driver_sections() {
    let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
    assert_eq!(
        e.driver.keys().collect::<Vec<_>>(),
        ["disturbance", "plant"]
    );
    assert_eq!(e.driver["plant"]["encoder_bits"], serde_json::json!(20));
    assert_eq!(e.driver["disturbance"]["step"], serde_json::Value::Null);
    let err = Experiment::from_ron_str("(rate_hz: 1.0, mode: Lockstep, duration_s: 1.0)", "m.ron")
        .unwrap_err()
        .to_string();
    assert!(err.contains("m.ron") && err.contains("controller"), "{err}");
    let dup = "(rate_hz: 1.0, rate_hz: 2.0, mode: Lockstep, duration_s: 1.0, controller: (plugin: \"none\"))";
    let err = Experiment::from_ron_str(dup, "d.ron")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("duplicate") && err.contains("rate_hz"),
        "{err}"
    );
}

#[test]
fn type_errors_name_the_field() {
    let text = "(\n  rate_hz: \"fast\",\n  mode: Lockstep, duration_s: 0.1,\n  controller: (plugin: \"none\"))";
    let err = Experiment::from_ron_str(text, "t.ron")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("t.ron:2:") && err.contains("`rate_hz`"),
        "{err}"
    );
}

#[test]
fn validation_names_field() {
    let text = MIN.replace("duration_s: 0.1", "duration_s: -1.0");
    let err = Experiment::from_ron_str(&text, "x.ron")
        .unwrap_err()
        .to_string();
    assert!(err.contains("x.ron") && err.contains("duration_s"), "{err}");
}

#[test]
fn overrides_apply_and_validate() {
    let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
    let o: Vec<Override> = [
        "rate_hz=10000",
        "mode=Realtime",
        "wait=SpinThenWait(spin_us: 5)",
        "controller.params.k_p=40",
        "disturbance.step=(amplitude: 0.03, start_s: 0.0, end_s: 1.0)",
    ]
    .iter()
    .map(|s| s.parse().unwrap())
    .collect();
    let e2 = e.with_overrides(&o).unwrap();
    assert_eq!(e2.rate_hz, 10000.0);
    assert_eq!(e2.mode, Mode::Realtime);
    assert_eq!(e2.wait, WaitStrategy::SpinThenWait { spin_us: 5 });
    assert_eq!(e2.controller.params["k_p"], serde_json::json!(40));
    assert_eq!(e2.driver["disturbance"]["step"]["amplitude"], 0.03);
    let e3 = e
        .with_overrides(&[
            r#"schedule=[(cycle: 5, change: Switch((plugin: "none", params: ()))), (cycle: 9, change: Set((k_p: 2)))]"#.parse().unwrap(),
            r#"plugin_dirs=["/a", "/b"]"#.parse().unwrap(),
            "plant.encoder_bits=None".parse().unwrap(),
        ])
        .unwrap();
    assert_eq!(e3.schedule.len(), 2);
    assert_eq!(
        e3.schedule[0].change,
        Change::Switch(ControllerConfig {
            plugin: "none".into(),
            params: serde_json::json!({})
        })
    );
    assert_eq!(
        e3.schedule[1].change,
        Change::Set(serde_json::json!({"k_p": 2}))
    );
    assert_eq!(e3.plugin_dirs.len(), 2);
    assert_eq!(e3.driver["plant"]["encoder_bits"], serde_json::Value::Null);
    let bad = e
        .with_overrides(&["plant.nope=1".parse().unwrap()])
        .unwrap_err()
        .to_string();
    assert!(bad.contains("nope") && bad.contains("plant"), "{bad}");
    let bad = e
        .with_overrides(&["rate_hz=-5".parse().unwrap()])
        .unwrap_err()
        .to_string();
    assert!(bad.contains("rate_hz"), "{bad}");
    let bad = e
        .with_overrides(&["mode=Sideways".parse().unwrap()])
        .unwrap_err()
        .to_string();
    assert!(bad.contains("Sideways"), "{bad}");
}

#[test]
fn json_round_trip_is_lossless() {
    let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
    let back = Experiment::from_json_str(&e.to_json().unwrap(), "j").unwrap();
    assert_eq!(e, back);
    let ron = e.to_ron().unwrap();
    let ron_back = Experiment::from_ron_str(&ron, "r").unwrap();
    assert_eq!(e, ron_back);
    // Driver sections are written as RON structs, readable by the driver's typed structs.
    assert!(
        ron.contains("force_sensor: (") && ron.contains("seed: 3"),
        "{ron}"
    );
}

#[test]
fn the_faults_section_defaults_to_detecting_only_invalid_commands_and_is_validated() {
    let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
    assert_eq!(e.faults.torque_limit, 0.0, "no limit unless configured");
    assert_eq!(e.faults.step_budget_us, 0.0, "no budget unless configured");
    let text = MIN.replace(
        "duration_s: 0.1,",
        "duration_s: 0.1, faults: (torque_limit: 2.5, retire_after: 2),",
    );
    let e = Experiment::from_ron_str(&text, "t.ron").unwrap();
    assert_eq!((e.faults.torque_limit, e.faults.retire_after), (2.5, 2));
    assert_eq!(e.faults.retire_window, 1000);
    let back = Experiment::from_json_str(&e.to_json().unwrap(), "j").unwrap();
    assert_eq!(back.faults, e.faults);
    for (set, field) in [
        ("faults.torque_limit=-1", "faults.torque_limit"),
        ("faults.retire_after=0", "faults.retire_after"),
        ("faults.retire_after=17", "faults.retire_after"),
        ("faults.retire_window=0", "faults.retire_window"),
    ] {
        let err = e
            .with_overrides(&[set.parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{set}: {err}");
    }
}

fn with(extra: &str) -> String {
    format!(
        "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1, {extra}\n controller: (plugin: \"none\"))"
    )
}

#[test]
fn schedule_entries_must_lie_inside_the_run() {
    let last = with("schedule: [(cycle: 99, change: Set((k_p: 1.0)))],");
    assert!(Experiment::from_ron_str(&last, "t.ron").is_ok());
    let past = with(
        "schedule: [(cycle: 5, change: Set((k_p: 1.0))), (cycle: 100, change: Set((k_p: 2.0)))],",
    );
    let err = Experiment::from_ron_str(&past, "t.ron")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("schedule[1].cycle") && err.contains("cycle 100") && err.contains("99"),
        "{err}"
    );
}

#[test]
fn durations_beyond_the_cycle_limit_are_refused() {
    let e = Experiment::from_ron_str(&with(""), "t.ron").unwrap();
    let at_limit = format!("duration_s={}", MAX_CYCLES as f64 / 1000.0);
    let ok = e.with_overrides(&[at_limit.parse().unwrap()]).unwrap();
    assert_eq!(ok.cycles(), MAX_CYCLES);
    for d in ["1000000.001", "1e300"] {
        let o: Override = format!("duration_s={d}").parse().unwrap();
        let err = e.with_overrides(&[o]).unwrap_err().to_string();
        assert!(
            err.contains("`duration_s`") && err.contains(&format!("at most {MAX_CYCLES}")),
            "{err}"
        );
    }
}

#[test]
fn non_finite_numbers_in_a_file_are_named_at_their_position() {
    for (extra, field, token) in [
        (
            "fallback: Some((plugin: \"none\", params: (k: inf))),",
            "k",
            "inf",
        ),
        ("plant: (j_m: NaN),", "j_m", "NaN"),
        (
            "schedule: [(cycle: 5, change: Set((k_p: -inf)))],",
            "k_p",
            "-inf",
        ),
    ] {
        let err = Experiment::from_ron_str(&with(extra), "t.ron")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("t.ron:1:")
                && err.contains(&format!("`{field}`"))
                && err.contains(&format!("`{token}` is not a finite number")),
            "{err}"
        );
    }
}

/// Both become a `Duration` (`Duration::from_secs_f64` panics past ~1.8e19 s), so an absurd
/// value must be a validation error that names the field and the value, not a panic later.
#[test]
fn startup_timeout_and_rate_are_bounded_so_they_fit_a_duration() {
    let e = Experiment::from_ron_str(&with(""), "t.ron").unwrap();
    let set = |s: &str| e.with_overrides(&[s.parse().unwrap()]);
    let ok = set(&format!("startup_timeout_s={MAX_STARTUP_TIMEOUT_S}")).unwrap();
    assert_eq!(ok.startup_timeout_s, MAX_STARTUP_TIMEOUT_S);
    for (spec, field, value) in [
        ("startup_timeout_s=1e20", "`startup_timeout_s`", "1e20 s"),
        (
            "startup_timeout_s=3600.5",
            "`startup_timeout_s`",
            "3600.5 s",
        ),
        ("rate_hz=0.5", "`rate_hz`", "0.5 Hz"),
        ("rate_hz=1e-300", "`rate_hz`", "1e-300 Hz"),
        ("rate_hz=100001", "`rate_hz`", "100001 Hz"),
    ] {
        let err = set(spec).unwrap_err().to_string();
        assert!(
            err.contains("--set") && err.contains(field) && err.contains(value),
            "{spec}: {err}"
        );
    }
    // A file too: a tiny rate with a duration long enough for one cycle passed before.
    let text = with("startup_timeout_s: 1e20,").replace("duration_s: 0.1", "duration_s: 1.0");
    let err = Experiment::from_ron_str(&text, "f.ron")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("f.ron") && err.contains("startup_timeout_s"),
        "{err}"
    );
    let slow = with("")
        .replace("rate_hz: 1000.0", "rate_hz: 1e-300")
        .replace("duration_s: 0.1", "duration_s: 1e300");
    assert!(
        Experiment::from_ron_str(&slow, "s.ron")
            .unwrap_err()
            .to_string()
            .contains("rate_hz")
    );
    // The lowest rate and long runs stay valid (36000 s at 1 kHz is 3.6e7 cycles).
    let one_hz = e
        .with_overrides(&[
            "rate_hz=1".parse().unwrap(),
            "duration_s=5".parse().unwrap(),
        ])
        .unwrap();
    assert_eq!((one_hz.period_s(), one_hz.cycles()), (1.0, 5));
    let long = set("duration_s=36000").unwrap();
    assert_eq!(long.cycles(), 36_000_000);
}
