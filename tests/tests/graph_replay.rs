//! A recording of a controller graph replays bit-identically: the recorded config carries the
//! graph, and the replayed graph reproduces every recorded command.

use backdrive_e2e::*;

#[test]
fn a_graph_recording_replays_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("chained.mcap");
    let cfg = config("paper/conv1_chained.ron");
    let inst = instance("graphrec");
    let args = [
        "run",
        cfg.to_str().unwrap(),
        "--instance",
        &inst,
        "--duration",
        "0.1",
        "--record",
        rec.to_str().unwrap(),
    ];
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let out = Reaped::spawn(backdrive(&["replay", rec.to_str().unwrap(), "--json"])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(v["identical"], true, "{v}");
    assert_eq!(v["cycles"], 1000, "{v}");
}
