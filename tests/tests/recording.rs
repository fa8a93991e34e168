//! Record and replay through real processes.

use backdrive_e2e::*;
use std::time::Duration;

fn info(file: &std::path::Path) -> (Option<i32>, serde_json::Value) {
    info_with(file, &[])
}

fn info_with(file: &std::path::Path, extra: &[&str]) -> (Option<i32>, serde_json::Value) {
    let mut args = vec!["info", file.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    let v = serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("{e}: {} {}", out.stdout, out.stderr));
    (out.status.code(), v)
}

/// Every message of a recording in file order: topic, log time after the recording's
/// `log_time_origin_ns`, body.
fn messages(file: &std::path::Path) -> Vec<(String, u64, Vec<u8>)> {
    let data = std::fs::read(file).unwrap();
    let origin: u64 = mcap::read::LinearReader::new(&data)
        .unwrap()
        .find_map(|r| match r.unwrap() {
            mcap::records::Record::Metadata(m) if m.name == "backdrive" => {
                Some(m.metadata["log_time_origin_ns"].parse().unwrap())
            }
            _ => None,
        })
        .expect("backdrive metadata");
    mcap::MessageStream::new(&data)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.log_time - origin,
                m.data.to_vec(),
            )
        })
        .collect()
}

fn replay(file: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["replay", file.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    serde_json::from_str(out.stdout.trim()).unwrap()
}

#[test]
fn recording_has_every_cycle_export_matches_trace_and_replay_is_bit_identical() {
    let dir = scratch("rec");
    // `--out` records and writes the trace with the observer columns, as export does.
    let (rec, trace, csv) = (
        dir.join("proposed.mcap"),
        dir.join("proposed.csv"),
        dir.join("e.csv"),
    );
    run_json("paper/proposed.ron", &["--out", dir.to_str().unwrap()]);
    let (code, v) = info(&rec);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["finalized"], true);
    assert_eq!(
        v["read_from"], "summary",
        "a finalised file needs no full read"
    );
    for ch in ["sensor", "command", "truth", "loop_stats", "joint_states"] {
        assert_eq!(v["channels"][ch], 5000, "{ch}: {v}");
    }
    assert_eq!(v["topics"]["/backdrive/sensor"], 5000, "{v}");
    assert_eq!(v["topics"]["/joint_states"], 5000, "{v}");
    assert_eq!(v["command_cycles"], serde_json::json!([0, 4999]));
    assert_eq!(v["command_gaps"], 0);
    assert_eq!(v["recorder_lost_messages"], 0);
    assert_eq!(
        v["recorder"]["sensor.count"], 5000,
        "numbers are numbers: {v}"
    );
    assert!(v["config"].as_str().unwrap().contains("pd_torsional"));
    // The summary's answer is the full read's, field for field.
    let (vcode, mut full) = info_with(&rec, &["--verify"]);
    assert_eq!((vcode, &full["read_from"]), (Some(0), &"full read".into()));
    full["read_from"] = v["read_from"].clone();
    assert_eq!(full, v);

    // In log-time order across every channel, as stored.
    let msgs = messages(&rec);
    assert_eq!(msgs.len(), 5 * 5000);
    assert!(
        msgs.windows(2).all(|w| w[0].1 <= w[1].1),
        "messages out of log-time order"
    );

    let out = export(&rec, &csv);
    assert!(out.status.success(), "{}", out.stderr);
    let exported = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(exported, std::fs::read_to_string(&trace).unwrap());
    // The documented columns whatever the controller: pd_torsional has no observer.
    assert!(
        exported.starts_with(
            "t,theta_m,theta_l,omega_m,omega_l,dtheta,torque_ref,torque_motor,shaft_torque,d_l,omega_model,d_hat,omega_l_ref\n"
        ),
        "{}",
        &exported[..200]
    );
    assert!(column(&csv, "d_hat").iter().all(|x| x.is_nan()));

    let same = replay(&rec, &[]);
    assert_eq!(same["cycles"], 5000);
    assert_eq!(same["identical"], true, "{same}");
    assert!(same["first_difference_cycle"].is_null());
    assert_eq!(same["max_abs_difference"], 0.0);

    let changed = replay(
        &rec,
        &[
            "--params",
            "(k_p: 40.0, k_d: 0.243, derivative_cutoff_hz: 1000.0)",
        ],
    );
    assert_eq!(changed["identical"], false);
    let first = changed["first_difference_cycle"].as_u64().unwrap();
    // Nothing moves before the load step at 0.05 s (cycle 500), so neither can the gain matter.
    assert!((500..600).contains(&first), "first difference at {first}");
    assert!(changed["max_abs_difference"].as_f64().unwrap() > 1e-4);
}

#[test]
fn same_config_twice_gives_identical_per_cycle_data() {
    let dir = scratch("determinism");
    let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
    for f in [&a, &b] {
        run_json("paper/conv1.ron", &["--record", f.to_str().unwrap()]);
    }
    let (ca, cb) = (dir.join("a.csv"), dir.join("b.csv"));
    for (f, c) in [(&a, &ca), (&b, &cb)] {
        let out = export(f, c);
        assert!(out.status.success(), "{}", out.stderr);
    }
    // Sensor data, commands (with observer diagnostics) and plant states, every cycle.
    assert_eq!(
        std::fs::read_to_string(&ca).unwrap(),
        std::fs::read_to_string(&cb).unwrap()
    );
    // Every message body of every topic too, and its place on the timeline after each file's
    // own origin; only wall-clock fields differ: loop statistics' timings and the joint
    // states' stamps. (Messages of one cycle share a log time; how those interleave across
    // topics depends on when each reached the recorder, so topics are compared one by one.)
    let by_topic = |f: &std::path::Path| {
        let mut m = std::collections::BTreeMap::<String, Vec<(u64, Vec<u8>)>>::new();
        for (t, l, d) in messages(f) {
            m.entry(t).or_default().push((l, d));
        }
        m
    };
    let (ma, mb) = (by_topic(&a), by_topic(&b));
    assert_eq!(ma.keys().collect::<Vec<_>>(), mb.keys().collect::<Vec<_>>());
    for (topic, xs) in &ma {
        let ys = &mb[topic];
        assert_eq!(xs.len(), ys.len(), "{topic}");
        for ((la, da), (lb, db)) in xs.iter().zip(ys) {
            assert_eq!(la, lb, "{topic}");
            match topic.as_str() {
                "/backdrive/loop_stats" => {}
                // CDR header, then the stamp (i32 sec, u32 nanosec), then the rest.
                "/joint_states" => assert_eq!(da[12..], db[12..], "{topic} at {la}"),
                _ => assert_eq!(da, db, "{topic} at {la}"),
            }
        }
    }
    // And the replay of one against the other's controller is bit-identical too.
    assert_eq!(replay(&a, &[])["identical"], true);
}

#[test]
fn a_recording_with_a_live_swap_replays_the_swap_at_the_same_cycle() {
    let dir = scratch("recswap");
    let rec = dir.join("r.mcap");
    // A sine load keeps the bench moving for the whole run: at rest every controller outputs
    // the same command, so a swap that a loaded machine delays past the paper's step load (a
    // full test run once applied it at cycle 92 706) would not show in the commands.
    let bench = Bench::start(
        "paper/proposed.ron",
        &[
            "--duration",
            "36000",
            "--set",
            SINE_LOAD,
            "--record",
            rec.to_str().unwrap(),
        ],
    );
    // Swap once the load moves the bench: before it every controller outputs exactly zero,
    // so a swap there would not show in the commands.
    let t0 = std::time::Instant::now();
    while bench.status().cycle < 1000 {
        assert!(t0.elapsed() < TIMEOUT, "the bench did not reach cycle 1000");
        std::thread::sleep(Duration::from_millis(20));
    }
    let a = bench.call(switch("impedance_force", serde_json::json!({"k_p": 3.0})));
    assert_eq!(a["ok"], true, "{a}");
    let b = bench.call(set(serde_json::json!({"k_p": 2.0})));
    assert_eq!(b["ok"], true, "{b}");
    std::thread::sleep(Duration::from_millis(200));
    bench.stop();
    let (_, v) = info(&rec);
    assert_eq!(v["events"], 2, "{v}");
    let r = replay(&rec, &[]);
    assert_eq!(r["replayed_changes"], 2, "{r}");
    assert_eq!(r["identical"], true, "{r}");
    assert_eq!(r["scheduler"]["swaps"], 1);
    assert_eq!(r["scheduler"]["final_controller"], "impedance_force");
    // Without the recorded swap the commands differ right after it: at the swap cycle itself
    // the bumpless blend still outputs the old controller's command.
    let plain = replay(
        &rec,
        &[
            "--controller",
            "pd_torsional",
            "--params",
            "(k_p: 31.2, k_d: 0.243, derivative_cutoff_hz: 1000.0)",
        ],
    );
    assert_eq!(
        plain["first_difference_cycle"].as_u64(),
        a["active_cycle"].as_u64().map(|c| c + 1),
        "{plain}"
    );
}

#[test]
fn killing_the_recorder_leaves_the_loop_running_and_the_file_readable() {
    let dir = scratch("kill");
    let rec = dir.join("r.mcap");
    let cfg = config("paper/proposed.ron");
    let inst = instance("kill");
    // Runs until stopped: a lockstep run of any fixed length may finish (and finalise its
    // file) before the recorder is killed (20 s of simulated time are under a second).
    let child = Reaped::spawn(backdrive(&[
        "run",
        cfg.to_str().unwrap(),
        "--json",
        "--instance",
        &inst,
        "--duration",
        "36000",
        "--record",
        rec.to_str().unwrap(),
    ]));
    let launcher = child.0.as_ref().unwrap().id();
    // Let it record a while (at least a couple of 100 ms chunk flushes: 20 000 cycles of five
    // channels at 10 kHz, and data in the file), then SIGKILL the recorder.
    wait_for_cycle(&inst, 20_000, TIMEOUT);
    let t = std::time::Instant::now();
    while std::fs::metadata(&rec).map(|m| m.len()).unwrap_or(0) < 2_000_000 {
        assert!(t.elapsed() < TIMEOUT, "recording never grew");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = child_process(launcher, "backdrive-recorder")
        .unwrap_or_else(|| panic!("no backdrive-recorder child of the launcher {launcher}"));
    // SAFETY: kill(2) on the recorder process this test started (through backdrive run).
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let killed_by = serving_client(&inst, TIMEOUT);
    let at_kill = match killed_by.call(
        &backdrive_core::control::Request::Status,
        Duration::from_secs(60),
    ) {
        Ok(backdrive_core::control::Answer::Status(s)) => s.cycle,
        other => panic!("status after the kill was answered {other:?}"),
    };
    drop(killed_by);
    // The loop runs on without its recorder: another 20 000 cycles, then it is stopped.
    wait_for_cycle(&inst, at_kill + 20_000, TIMEOUT);
    child.signal(libc::SIGTERM);
    let out = child.wait(TIMEOUT);
    assert_eq!(
        out.status.code(),
        Some(3),
        "a lost recorder is reported (before the interruption): {}",
        out.stderr
    );
    assert!(out.stderr.contains("recorder"), "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    let s = &v["result"]["scheduler"];
    let cycles = s["cycles"].as_u64().unwrap();
    assert!(
        cycles >= at_kill + 20_000,
        "the loop ran on after the kill (at cycle {at_kill}): {s}"
    );
    assert_eq!(s["interrupted"], true, "{s}");
    assert_eq!(s["recorder_lost"], true);
    // Stopped, the plant may have sampled one more cycle than the scheduler answered.
    let plant = v["result"]["plant"]["cycles"].as_u64().unwrap();
    assert!(
        (cycles..=cycles + 1).contains(&plant),
        "plant {plant} vs scheduler {cycles} cycles: {}",
        v["result"]
    );

    let (code, i) = info(&rec);
    assert_eq!(code, Some(3), "{i}");
    assert_eq!(i["finalized"], false);
    assert!(i["error"].is_string(), "{i}");
    let n = i["channels"]["command"].as_u64().unwrap();
    assert!(
        n > 1000 && n <= at_kill,
        "{n} commands survived of {at_kill} when the recorder was killed"
    );
    // What survived is a clean prefix of the run.
    let first = i["command_cycles"][0].as_u64().unwrap();
    assert_eq!(first, 0);
    assert_eq!(i["command_gaps"], 0);
}

#[test]
fn truncated_corrupted_and_foreign_files_give_clear_errors() {
    let dir = scratch("bad");
    let rec = dir.join("r.mcap");
    // 10 kHz: several chunks, so a file cut in half keeps complete ones.
    run_json("paper/proposed.ron", &["--record", rec.to_str().unwrap()]);
    let data = std::fs::read(&rec).unwrap();

    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &data[..data.len() / 2]).unwrap();
    let (code, v) = info(&cut);
    assert_eq!(code, Some(3));
    assert!(v["error"].is_string() && v["finalized"] == false, "{v}");

    // Damage the middle of the first chunk's body (MCAP framing: opcode, u64 length, body).
    let mut bad = data.clone();
    let mut at = 8;
    while bad[at] != 0x06 {
        at += 9 + u64::from_le_bytes(bad[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    let len = u64::from_le_bytes(bad[at + 1..at + 9].try_into().unwrap()) as usize;
    let mid = at + 9 + len / 2;
    for b in &mut bad[mid..mid + 64] {
        *b = 0xA5;
    }
    let broken = dir.join("broken.mcap");
    std::fs::write(&broken, &bad).unwrap();
    // The summary alone cannot see inside a chunk; `--verify` checks every chunk's CRC.
    let (code, v) = info(&broken);
    assert_eq!((code, &v["read_from"]), (Some(0), &"summary".into()), "{v}");
    let (code, v) = info_with(&broken, &["--verify"]);
    assert_eq!(code, Some(3), "a damaged chunk is a partial read: {v}");
    assert!(v["error"].is_string(), "{v}");
    let n = v["channels"]["sensor"].as_u64().unwrap_or(0);
    assert!(n < 1000, "stopped at the damage: {n}");

    let foreign = dir.join("foreign.mcap");
    std::fs::write(&foreign, b"definitely not mcap").unwrap();
    let out = Reaped::spawn(backdrive(&["info", foreign.to_str().unwrap()])).wait(TIMEOUT);
    assert!(!out.status.success());
    assert!(
        out.stderr.contains("not an MCAP file") && out.stderr.contains("foreign.mcap"),
        "{}",
        out.stderr
    );
    let out = export(&cut, &dir.join("c.csv"));
    assert_eq!(out.status.code(), Some(3), "{}", out.stderr);
    assert!(out.stderr.contains("truncated"), "{}", out.stderr);
}
