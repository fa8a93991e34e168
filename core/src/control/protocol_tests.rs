//! Wire-form tests of the control protocol's types.

use super::*;
use serde_json::json;

fn round_trip(a: Answer) -> serde_json::Value {
    let text = a.to_json();
    assert_eq!(Answer::from_json(&text).unwrap(), a, "{text}");
    serde_json::from_str(&text).unwrap()
}

#[test]
fn requests_round_trip_in_the_wire_form_of_the_untyped_protocol() {
    let cases = [
        (Request::Status, json!({"op": "status"})),
        (Request::List, json!({"op": "list"})),
        (
            Request::Switch {
                plugin: "pd".into(),
                params: json!({"k_p": 1.5}),
            },
            json!({"op": "switch", "plugin": "pd", "params": {"k_p": 1.5}}),
        ),
        (
            Request::Set {
                params: json!({"k_d": 0.25}),
            },
            json!({"op": "set", "params": {"k_d": 0.25}}),
        ),
    ];
    for (req, wire) in cases {
        assert_eq!(serde_json::to_value(&req).unwrap(), wire);
        assert_eq!(serde_json::from_value::<Request>(wire).unwrap(), req);
    }
    // A switch without params means empty params.
    let r: Request = serde_json::from_str(r#"{"op":"switch","plugin":"x"}"#).unwrap();
    assert_eq!(
        r,
        Request::Switch {
            plugin: "x".into(),
            params: json!({})
        }
    );
}

#[test]
fn change_answers_round_trip_and_keep_the_old_keys() {
    let v = round_trip(Answer::Done(ChangeDone {
        op: ChangeOp::Set,
        plugin: "pd".into(),
        params: json!({"k_p": 2.0}),
        active_cycle: 17,
        requested_cycle: Some(15),
    }));
    assert_eq!(v["ok"], true);
    assert_eq!(v["op"], "set");
    assert_eq!(v["active_cycle"], 17);
    assert_eq!(v["requested_cycle"], 15);
    assert_eq!(v["params"]["k_p"], 2.0);
    let v = round_trip(Answer::Refused(Refusal {
        error: "k_p must be positive".into(),
        cycle: Some(3),
    }));
    assert_eq!(v["ok"], false);
    assert_eq!(v["error"], "k_p must be positive");
    let v = round_trip(Answer::refused("busy"));
    assert!(v.get("cycle").is_none(), "{v}");
}

#[test]
fn status_and_listing_round_trip() {
    let v = round_trip(Answer::Status(Box::new(Status {
        instance: "demo".into(),
        rate_hz: 1000.0,
        mode: "Lockstep".into(),
        joints: 3,
        cycle: 9,
        cycles: 10,
        missed_deadlines: 1,
        faults: 2,
        first_fault: Some((4, "panic in controller 'x': boom".into())),
        max_compute_us: 1.5,
        max_change_compute_us: 7.25,
        swaps: 3,
        param_changes: 4,
        refused: 5,
        active: ActiveStatus {
            plugin: "none (zero torque after fault)".into(),
            file: PathBuf::new(),
            params: json!({}),
            since_cycle: 4,
            state: ControllerState::Faulted,
        },
        fallback: Some(FallbackStatus {
            plugin: "pd".into(),
            params: json!({"k_p": 1.0}),
            state: ControllerState::Configured,
        }),
        tasks: vec![TaskStatus {
            name: "law".into(),
            plugin: "impedance_law".into(),
            file: "/p/libimpedance_law.so".into(),
            params: json!({"k_p": [3.0, 2.5]}),
            every: 10,
            phase: 3,
            inputs: [("d_hat".into(), "d_hat_l".into())].into(),
            outputs: [("omega_l_ref".into(), "w_ref".into())].into(),
            torque: false,
            state: ControllerState::Active,
        }],
        driver: [("plant".into(), json!({"backlash_eps": 0.006}))].into(),
    })));
    assert_eq!(v["driver"]["plant"]["backlash_eps"], 0.006);
    assert_eq!(v["active"]["state"], "faulted (zero torque)");
    assert_eq!(v["fallback"]["state"], "configured");
    assert_eq!(v["first_fault"][0], 4);
    assert_eq!(v["tasks"][0]["inputs"]["d_hat"], "d_hat_l");
    assert_eq!(v["tasks"][0]["state"], "active");
    // A status of a scheduler that predates graphs (no `tasks`) still parses.
    let mut old = v.clone();
    old.as_object_mut().unwrap().remove("tasks");
    match Answer::from_json(&old.to_string()).unwrap() {
        Answer::Status(s) => assert!(s.tasks.is_empty() && s.joints == 3),
        other => panic!("not a status: {other:?}"),
    }
    let v = round_trip(Answer::List(Listing {
        loaded: vec![LoadedPlugin {
            plugin: "pd".into(),
            file: "/p/libpd.so".into(),
            state: ControllerState::Fallback,
            task: None,
        }],
        available: vec![
            AvailablePlugin {
                name: "pd".into(),
                file: "/p/libpd.so".into(),
                controller: Some("pd".into()),
                version: Some("0.1.0".into()),
                abi: "ok".into(),
                fixture: false,
            },
            AvailablePlugin {
                name: "bad".into(),
                file: "/p/libbad.so".into(),
                controller: None,
                version: None,
                abi: "ABI version 999".into(),
                fixture: false,
            },
        ],
        dirs: vec!["/p".into()],
    }));
    assert_eq!(v["loaded"][0]["state"], "configured (fallback)");
    assert!(v["available"][1].get("controller").is_none());
}

#[test]
fn an_answer_of_the_wrong_shape_is_an_error() {
    assert!(Answer::from_json(r#"{"ok": true, "answer": "done"}"#).is_err());
    assert!(Answer::from_json(r#"{"ok": true, "answer": "nonsense"}"#).is_err());
    assert!(Answer::from_json("not json").is_err());
}
