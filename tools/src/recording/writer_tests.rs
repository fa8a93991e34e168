//! The file a [`Sink`] writes, read back by the reader: contents, order, profile, and what
//! survives a crash or damage.

use super::sink::Sink;
use super::{Kind, Recording};
use backdrive_core::config::Experiment;
use backdrive_core::control::{ControlEvent, EventKind};
use backdrive_core::sample::{ActuatorCommand, GroundTruth, SensorSample};
use std::path::Path;

const N: u64 = 20_000;

/// A recording of `N` sensor samples and truths, one command and one event, written by
/// [`Sink`]; the truths are handed over one batch after the samples, as the recorder does.
fn write_recording(path: &Path) -> Experiment {
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/proposed.ron");
    let exp = Experiment::load(&cfg).unwrap();
    let mut sink = Sink::create(&exp, "writer-test", path).unwrap();
    let mut batch = Vec::new();
    for k in 0..N {
        let mut s = SensorSample {
            cycle: k,
            time: k as f64 * exp.period_s(),
            joint_count: 1,
            ..Default::default()
        };
        // Values that do not compress away, so the file has several chunks.
        s.joints[0].motor_angle = (k as f64 * 0.37).sin();
        s.joints[0].load_angle = (k as f64 * 0.11).cos();
        sink.sensor(&s).unwrap();
        let mut g = GroundTruth {
            cycle: k,
            time: s.time,
            joint_count: 1,
            ..Default::default()
        };
        g.joints[0].omega_l = (k as f64 * 0.05).sin();
        batch.push(g);
        if batch.len() == 50 {
            for g in batch.drain(..) {
                sink.truth(&g).unwrap();
            }
        }
    }
    for g in batch.drain(..) {
        sink.truth(&g).unwrap();
    }
    sink.command(&ActuatorCommand {
        cycle: 3,
        ..Default::default()
    })
    .unwrap();
    sink.event(&ControlEvent::new(
        5,
        EventKind::Set as u32,
        r#"{"plugin":"pd","params":{"k_p":1.0}}"#,
    ))
    .unwrap();
    sink.finish().unwrap();
    exp
}

/// A fresh temp path `…<name>.mcap`, removed when dropped.
fn temp_file(name: &str) -> tempfile::TempPath {
    tempfile::Builder::new()
        .prefix(&format!("backdrive-{name}-"))
        .suffix(".mcap")
        .tempfile()
        .unwrap()
        .into_temp_path()
}

#[test]
fn the_reader_reads_back_what_the_writer_wrote() {
    let path = temp_file("writer-roundtrip");
    let exp = write_recording(&path);
    let r = Recording::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(r.finalized);
    assert_eq!(r.error, None);
    assert_eq!(r.sensor.len() as u64, N);
    assert_eq!(r.sensor[7].cycle, 7);
    assert_eq!(r.sensor[7].joints[0].motor_angle, (7.0f64 * 0.37).sin());
    assert_eq!(r.command.len(), 1);
    assert_eq!(r.command[0].cycle, 3);
    assert_eq!(r.events[0]["kind"], "set");
    assert_eq!(r.counts["sensor"], N);
    assert_eq!(r.counts["joint_states"], N);
    assert_eq!(r.truth.len() as u64, N);
    assert_eq!(r.events[0]["detail"]["params"]["k_p"], 1.0);
    let meta = &r.metadata["backdrive"];
    assert_eq!(meta["instance"], "writer-test");
    assert_eq!(
        r.metadata["backdrive.recording"]["sensor.count"],
        N.to_string()
    );
    assert_eq!(r.metadata["backdrive.recording"]["events.count"], "1");
    assert_eq!(r.experiment().unwrap().rate_hz, exp.rate_hz);
    assert_eq!(r.path, *path, "kept for the errors of the embedded config");
}

#[test]
fn a_cut_recording_keeps_its_complete_chunks() {
    let path = temp_file("writer-cut");
    write_recording(&path);
    let data = std::fs::read(&path).unwrap();
    std::fs::write(&path, &data[..data.len() / 2]).unwrap();
    let r = Recording::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(!r.finalized);
    assert!(r.error.is_some());
    let n = r.sensor.len() as u64;
    assert!(n > 0 && n < N, "{n} of {N} samples survive");
    assert!(
        r.sensor
            .iter()
            .enumerate()
            .all(|(k, s)| s.cycle == k as u64)
    );
}

#[test]
fn a_file_that_ends_after_a_complete_record_is_incomplete() {
    let path = temp_file("writer-no-footer");
    write_recording(&path);
    let data = std::fs::read(&path).unwrap();
    // Cut at the Data End record (opcode 0x0F): every record before it is whole, as when
    // a recorder is SIGKILLed right after a chunk flush.
    let mut at = mcap::MAGIC.len();
    while data[at] != 0x0f {
        at += 9 + u64::from_le_bytes(data[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    std::fs::write(&path, &data[..at]).unwrap();
    let r = Recording::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(!r.finalized);
    let e = r.error.expect("an unfinished file is reported");
    assert!(e.contains("no footer"), "{e}");
    assert_eq!(r.sensor.len() as u64, N, "every complete chunk is kept");
}

#[test]
fn a_damaged_chunk_is_reported_and_what_precedes_it_kept() {
    let path = temp_file("writer-damaged");
    write_recording(&path);
    let mut data = std::fs::read(&path).unwrap();
    // The last byte of the second chunk's compressed records: covered by its CRC.
    let mut at = mcap::MAGIC.len();
    let mut chunks = 0;
    let end = loop {
        let len = u64::from_le_bytes(data[at + 1..at + 9].try_into().unwrap()) as usize;
        if data[at] == 0x06 {
            chunks += 1;
            if chunks == 2 {
                break at + 9 + len;
            }
        }
        at += 9 + len;
    };
    data[end - 1] ^= 0xff;
    std::fs::write(&path, &data).unwrap();
    let r = Recording::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(!r.finalized);
    let e = r.error.expect("the damage is reported");
    assert!(e.contains("damaged"), "{e}");
    let n = r.sensor.len() as u64;
    assert!(
        n > 0 && n < N,
        "{n} of {N} samples kept: the first chunk, not the damaged one"
    );
}

#[test]
fn messages_are_in_log_time_order_across_channels_on_a_real_timeline() {
    let path = temp_file("writer-order");
    write_recording(&path);
    let data = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    let header = mcap::read::LinearReader::new(&data)
        .unwrap()
        .find_map(|r| match r.unwrap() {
            mcap::records::Record::Header(h) => Some(h),
            _ => None,
        })
        .unwrap();
    assert_eq!(header.profile, "ros2");
    let mut last = 0;
    let mut topics = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&data).unwrap() {
        let m = m.unwrap();
        assert!(
            m.log_time >= last,
            "{} after {last} on {}",
            m.log_time,
            m.channel.topic
        );
        last = m.log_time;
        assert_eq!(m.channel.message_encoding, "cdr");
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert!(m.channel.metadata["offered_qos_profiles"].contains("reliability"));
        topics.insert(m.channel.topic.clone());
    }
    // Cycle 0 of a run started after 2020 is no earlier than 2020 on the timeline.
    assert!(last > 1_577_836_800_000_000_000, "{last}");
    let want: std::collections::BTreeSet<String> = [
        "/backdrive/sensor",
        "/backdrive/truth",
        "/backdrive/command",
        "/backdrive/events",
        "/joint_states",
    ]
    .map(String::from)
    .into();
    assert_eq!(topics, want);
    assert!(Kind::of_topic("/backdrive/loop_stats").is_some());
}

/// A recording as versions before the ROS 2 layout wrote it: no profile, bare topic names,
/// `json` events, plant time from 0 as log time, no cycle ranges in the end metadata.
fn write_old_format(path: &Path) {
    use super::schema::{CDR_LE, bytes_of};
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/proposed.ron");
    let exp = Experiment::load(&cfg).unwrap();
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().create(f).unwrap();
    let none = std::collections::BTreeMap::new();
    let meta = [("config".to_string(), exp.to_ron().unwrap())].into();
    w.write_metadata(&mcap::records::Metadata {
        name: "backdrive".into(),
        metadata: meta,
    })
    .unwrap();
    let sid = w
        .add_schema(
            "backdrive_msgs/msg/SensorSample",
            "ros2msg",
            b"uint64 cycle\n",
        )
        .unwrap();
    let sensor = w.add_channel(sid, "sensor", "cdr", &none).unwrap();
    let eid = w
        .add_schema("backdrive.ControlEvent", "jsonschema", b"{}")
        .unwrap();
    let events = w.add_channel(eid, "events", "json", &none).unwrap();
    for k in 0..10u64 {
        let s = SensorSample {
            cycle: k,
            time: k as f64 * 1e-4,
            ..Default::default()
        };
        let body = [&CDR_LE[..], bytes_of(&s)].concat();
        let h = mcap::records::MessageHeader {
            channel_id: sensor,
            sequence: k as u32,
            log_time: k * 100_000,
            publish_time: 0,
        };
        w.write_to_known_channel(&h, &body).unwrap();
    }
    let ev = br#"{"cycle":5,"kind":"set","detail":{"plugin":"pd","params":{"k_p":1.0}}}"#;
    let h = mcap::records::MessageHeader {
        channel_id: events,
        sequence: 5,
        log_time: 500_000,
        publish_time: 0,
    };
    w.write_to_known_channel(&h, ev).unwrap();
    let end = [("sensor.count".to_string(), "10".to_string())].into();
    w.write_metadata(&mcap::records::Metadata {
        name: "backdrive.recording".into(),
        metadata: end,
    })
    .unwrap();
    w.finish().unwrap();
}

#[test]
fn a_recording_in_the_old_layout_still_reads() {
    let path = temp_file("old-layout");
    write_old_format(&path);
    let r = Recording::read(&path).unwrap();
    let (facts, read) = crate::cmd::info::facts(&path, false).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(r.finalized && r.error.is_none(), "{:?}", r.error);
    assert_eq!(r.sensor.len(), 10);
    assert_eq!(r.sensor[9].cycle, 9);
    assert_eq!(r.counts["sensor"], 10);
    assert_eq!(r.topics["sensor"], 10);
    assert_eq!(r.events.len(), 1);
    assert_eq!(r.events[0]["detail"]["params"]["k_p"], 1.0);
    // Its summary lacks the cycle ranges: info reads it in full instead.
    assert_eq!(read, "full read");
    assert_eq!(facts.counts["events"], 1);
    assert_eq!(facts.cycles[Kind::Sensor as usize], (Some((0, 9)), 0));
    assert_eq!(facts.topic_of("sensor"), "sensor");
}

#[test]
fn info_from_the_summary_equals_the_full_read() {
    let path = temp_file("summary-facts");
    write_recording(&path);
    let (summary, how) = crate::cmd::info::facts(&path, false).unwrap();
    let (full, _) = crate::cmd::info::facts(&path, true).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(how, "summary");
    assert_eq!(summary, full);
    assert_eq!(summary.counts["sensor"], N);
    assert_eq!(summary.counts["joint_states"], N);
    assert_eq!(summary.cycles[Kind::Command as usize], (Some((3, 3)), 0));
    assert_eq!(summary.topic_of("sensor"), "/backdrive/sensor");
}

#[test]
fn a_write_error_names_the_recording_file() {
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/proposed.ron");
    let exp = Experiment::load(&cfg).unwrap();
    // /dev/full opens, then refuses every write: once the header outgrows the write buffer,
    // or at the latest on finishing.
    let full = Path::new("/dev/full");
    let err = Sink::create(&exp, "writer-test", full)
        .and_then(Sink::finish)
        .unwrap_err();
    let err = format!("{err:#}");
    assert!(
        err.contains("/dev/full") && err.contains("No space left"),
        "{err}"
    );
}
