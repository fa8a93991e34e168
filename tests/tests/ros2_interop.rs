//! Recordings open in the ROS 2 ecosystem's own readers: `rosbags` (`AnyReader`) and
//! `mcap_ros2` decode every message of every channel, with the values `backdrive export`
//! writes (tests/python/check_recording.py, in the venv of tests/src/venv.rs).

use backdrive_e2e::*;

#[test]
fn rosbags_and_mcap_ros2_decode_every_message_with_the_exported_values() {
    let dir = scratch("ros2");
    let (rec, csv) = (dir.join("r.mcap"), dir.join("e.csv"));
    // A parameter change, so the events channel has a message to decode too.
    run_json(
        "paper/1khz/conv1.ron",
        &[
            "--record",
            rec.to_str().unwrap(),
            "--set",
            "schedule=[(cycle: 200, change: Set((k_p: 0.8)))]",
        ],
    );
    let out = export(&rec, &csv);
    assert!(out.status.success(), "{}", out.stderr);
    let out = venv::run_script("check_recording.py", &[&rec, &csv]);
    assert!(
        out.status.success(),
        "the Python readers disagree: {}\n{}",
        out.stdout,
        out.stderr
    );
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    for topic in [
        "/backdrive/sensor",
        "/backdrive/command",
        "/backdrive/truth",
        "/backdrive/loop_stats",
        "/joint_states",
    ] {
        assert_eq!(v["counts"][topic], 500, "{topic}: {v}");
    }
    assert_eq!(v["rows"], 500);
    assert_eq!(v["counts"]["/backdrive/events"], 1, "{v}");
    let e = &v["events"][0];
    assert_eq!(
        (&e["cycle"], &e["kind"], &e["plugin"]),
        (&200.into(), &"set".into(), &"impedance_dob".into()),
        "{e}"
    );
    assert_eq!(e["detail"]["params"]["k_p"], 0.8, "{e}");
}
