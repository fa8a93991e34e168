//! The recorder process: subscribes to a bench's services and writes every message to MCAP,
//! until SIGINT/SIGTERM, then drains what is queued and finalises the file.
//!
//! It runs beside the real-time loop, never on it: it may allocate, flush and sleep.

use super::schema::{CDR_LE, EVENT_SCHEMA, Pod, TOPICS, bytes_of, schemas};
use crate::cli::RecorderArgs;
use anyhow::Context;
use backdrive_core::config::Experiment;
use backdrive_core::control::{ControlEvent, EventKind};
use backdrive_core::sample::{
    ActuatorCommand, GroundTruth, LoopStats, RecorderProgress, SensorSample,
};
use backdrive_core::transport::{Ipc, Names, node, publisher, subscriber, termination_flag};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Channel (and track) indices, in [`TOPICS`] order.
const SENSOR: usize = 0;
const COMMAND: usize = 1;
const TRUTH: usize = 2;
const LOOP_STATS: usize = 3;
const EVENTS: usize = 4;

/// Which cycles of one topic were written.
#[derive(Default)]
struct Track {
    next: Option<u64>,
    count: u64,
    gaps: u64,
}

impl Track {
    /// Accepts cycle `c` once; counts skipped cycles as gaps.
    fn accept(&mut self, c: u64) -> bool {
        match self.next {
            Some(n) if c < n => false, // a repeat (the handshake republishes sample 0)
            Some(n) => {
                self.gaps += c - n;
                self.next = Some(c + 1);
                self.count += 1;
                true
            }
            None => {
                self.gaps += c;
                self.next = Some(c + 1);
                self.count += 1;
                true
            }
        }
    }
}

/// The recorded services of one instance.
struct Inputs {
    sensor: Subscriber<Ipc, SensorSample, ()>,
    command: Subscriber<Ipc, ActuatorCommand, ()>,
    truth: Subscriber<Ipc, GroundTruth, ()>,
    stats: Subscriber<Ipc, LoopStats, ()>,
    events: Subscriber<Ipc, ControlEvent, ()>,
}

/// The MCAP file being written: its channels and what each topic has received.
struct Sink {
    w: mcap::Writer<BufWriter<File>>,
    channels: Vec<u16>,
    tracks: [Track; 4],
    n_events: u64,
    buf: Vec<u8>,
    period_ns: u64,
}

impl Sink {
    /// Creates `out` (and its folder) with the `backdrive` metadata and one channel per topic.
    fn create(exp: &Experiment, instance: &str, out: &Path) -> anyhow::Result<Self> {
        if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        }
        let file = File::create(out)
            .with_context(|| format!("cannot create recording {}", out.display()))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(512 * 1024))
            .library(format!("backdrive {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .context("cannot start MCAP file")?;
        let mut meta = BTreeMap::new();
        meta.insert("config".to_string(), exp.to_ron()?);
        meta.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        meta.insert("instance".to_string(), instance.to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "backdrive".into(),
            metadata: meta,
        })?;
        let mut channels = Vec::new();
        for (topic, (name, text)) in TOPICS.iter().zip(schemas()) {
            let sid = w.add_schema(name, "ros2msg", text.as_bytes())?;
            channels.push(w.add_channel(sid, topic, "cdr", &BTreeMap::new())?);
        }
        let sid = w.add_schema("backdrive.ControlEvent", "jsonschema", EVENT_SCHEMA)?;
        channels.push(w.add_channel(sid, "events", "json", &BTreeMap::new())?);
        Ok(Self {
            w,
            channels,
            tracks: Default::default(),
            n_events: 0,
            buf: Vec::with_capacity(1024),
            period_ns: (exp.period_s() * 1e9).round() as u64,
        })
    }

    /// Writes one message on channel `topic`; CDR bodies get the CDR header, JSON does not.
    fn write(
        &mut self,
        topic: usize,
        cycle: u64,
        log: u64,
        body: &[u8],
        json: bool,
    ) -> anyhow::Result<()> {
        self.buf.clear();
        if !json {
            self.buf.extend_from_slice(&CDR_LE);
        }
        self.buf.extend_from_slice(body);
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channels[topic],
                sequence: cycle as u32,
                log_time: log,
                publish_time: wall_ns(),
            },
            &self.buf,
        )?;
        Ok(())
    }

    /// Writes the counts and gaps of every topic (`backdrive.recording`) and the footer.
    fn finish(mut self) -> anyhow::Result<()> {
        let mut end = BTreeMap::new();
        for (t, tr) in TOPICS.iter().zip(&self.tracks) {
            end.insert(format!("{t}.count"), tr.count.to_string());
            end.insert(format!("{t}.gaps"), tr.gaps.to_string());
        }
        end.insert("events.count".into(), self.n_events.to_string());
        self.w.write_metadata(&mcap::records::Metadata {
            name: "backdrive.recording".into(),
            metadata: end,
        })?;
        self.w.finish().context("cannot finalise the MCAP file")?;
        Ok(())
    }
}

/// The wall clock in ns since the Unix epoch (the MCAP publish time).
fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Plant time [s] as an MCAP log time [ns].
fn plant_ns(time: f64) -> u64 {
    (time * 1e9).round() as u64
}

/// Writes every queued sample of `sub` whose cycle is new on `topic`; true if any arrived.
fn drain_pod<T: Pod + Debug + ZeroCopySend + 'static>(
    sub: &Subscriber<Ipc, T, ()>,
    sink: &mut Sink,
    topic: usize,
    cycle: impl Fn(&T) -> u64,
    log_time: impl Fn(&T, u64) -> u64,
) -> anyhow::Result<bool> {
    let mut got = false;
    while let Ok(Some(s)) = sub.receive() {
        got = true;
        let c = cycle(&s);
        if sink.tracks[topic].accept(c) {
            let log = log_time(&s, sink.period_ns);
            sink.write(topic, c, log, bytes_of(&*s), false)?;
        }
    }
    Ok(got)
}

/// Writes every queued control event as JSON; true if any arrived.
fn drain_events(sub: &Subscriber<Ipc, ControlEvent, ()>, sink: &mut Sink) -> anyhow::Result<bool> {
    let mut got = false;
    while let Ok(Some(e)) = sub.receive() {
        got = true;
        sink.n_events += 1;
        // An unknown kind (a newer scheduler) is kept as "unknown" rather than dropped.
        let kind = EventKind::try_from(e.kind).map_or("unknown", EventKind::name);
        let detail: serde_json::Value = serde_json::from_str(&e.detail_text()).unwrap_or_default();
        let j = serde_json::json!({"cycle": e.cycle, "kind": kind, "detail": detail}).to_string();
        let log = e.cycle * sink.period_ns;
        sink.write(EVENTS, e.cycle, log, j.as_bytes(), true)?;
    }
    Ok(got)
}

/// One pass over every input; true if anything arrived.
fn drain(inputs: &Inputs, sink: &mut Sink) -> anyhow::Result<bool> {
    let mut got = drain_pod(
        &inputs.sensor,
        sink,
        SENSOR,
        |s| s.cycle,
        |s, _| plant_ns(s.time),
    )?;
    got |= drain_pod(
        &inputs.truth,
        sink,
        TRUTH,
        |s| s.cycle,
        |s, _| plant_ns(s.time),
    )?;
    got |= drain_pod(
        &inputs.command,
        sink,
        COMMAND,
        |s| s.cycle,
        |s, period_ns| s.cycle * period_ns,
    )?;
    got |= drain_pod(
        &inputs.stats,
        sink,
        LOOP_STATS,
        |s| s.cycle,
        |s, period_ns| s.cycle * period_ns,
    )?;
    got |= drain_events(&inputs.events, sink)?;
    Ok(got)
}

/// Runs the recorder until SIGINT/SIGTERM, then drains what is queued and finalises the file.
pub fn recorder_main(a: RecorderArgs) -> anyhow::Result<()> {
    let exp = backdrive_plant_sim::load_experiment(&a.config)?;
    let names = Names::new(&a.instance);
    let node = node(&format!("backdrive-recorder-{}", a.instance))?;
    let inputs = Inputs {
        sensor: subscriber(&node, &names.service("sensor"))?,
        command: subscriber(&node, &names.service("command"))?,
        truth: subscriber(&node, &names.service("truth"))?,
        stats: subscriber(&node, &names.service("loop_stats"))?,
        events: subscriber(&node, &names.service("events"))?,
    };
    let progress = publisher::<RecorderProgress>(&node, &names.service("recorder_progress"))?;
    let stop = termination_flag();
    let mut sink = Sink::create(&exp, &a.instance, &a.out)?;
    println!("ready");
    std::io::stdout().flush().ok();
    let mut last_flush = Instant::now();
    let mut idle_since: Option<Instant> = None;
    let mut reported = 0u64;
    loop {
        let got = drain(&inputs, &mut sink)?;
        // Every command below this cycle is in the file (or counted as a gap).
        let done = sink.tracks[COMMAND].next.unwrap_or(0);
        if done != reported {
            let _ = progress.send_copy(RecorderProgress {
                cycles_recorded: done,
            });
            reported = done;
        }
        if last_flush.elapsed() > Duration::from_millis(100) {
            // Bounds what a crash can lose to ~0.1 s: completed chunks survive a SIGKILL.
            sink.w.flush()?;
            last_flush = Instant::now();
        }
        if got {
            idle_since = None;
        } else {
            if stop.load(Ordering::Relaxed) {
                let t = *idle_since.get_or_insert_with(Instant::now);
                if t.elapsed() > Duration::from_millis(50) {
                    break;
                }
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    sink.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::Recording;

    const N: u64 = 20_000;

    /// A recording of `N` sensor samples, one command and one event, written by [`Sink`].
    fn write_recording(path: &Path) -> Experiment {
        let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/proposed.ron");
        let exp = Experiment::load(&cfg).unwrap();
        let mut sink = Sink::create(&exp, "writer-test", path).unwrap();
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
            assert!(sink.tracks[SENSOR].accept(k));
            sink.write(SENSOR, k, plant_ns(s.time), bytes_of(&s), false)
                .unwrap();
        }
        let c = ActuatorCommand {
            cycle: 3,
            ..Default::default()
        };
        sink.write(COMMAND, 3, 3 * sink.period_ns, bytes_of(&c), false)
            .unwrap();
        let ev = br#"{"cycle":5,"kind":"set","detail":{"params":{"k_p":1.0}}}"#;
        sink.write(EVENTS, 5, 5 * sink.period_ns, ev, true).unwrap();
        sink.n_events += 1;
        sink.finish().unwrap();
        exp
    }

    fn temp_file(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("backdrive-{name}-{}.mcap", std::process::id()))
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
        let meta = &r.metadata["backdrive"];
        assert_eq!(meta["instance"], "writer-test");
        assert_eq!(
            r.metadata["backdrive.recording"]["sensor.count"],
            N.to_string()
        );
        assert_eq!(r.metadata["backdrive.recording"]["events.count"], "1");
        assert_eq!(r.experiment().unwrap().rate_hz, exp.rate_hz);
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
    fn a_track_counts_each_cycle_once_and_the_gaps_between() {
        let mut t = Track::default();
        assert!(t.accept(0));
        assert!(
            !t.accept(0),
            "the handshake's repeat of sample 0 is dropped"
        );
        assert!(t.accept(1));
        assert!(t.accept(4));
        assert!(!t.accept(2), "a late, older cycle is dropped");
        assert_eq!((t.count, t.gaps, t.next), (3, 2, Some(5)));
    }

    #[test]
    fn a_track_starting_late_counts_the_missed_start_as_gaps() {
        let mut t = Track::default();
        assert!(t.accept(3));
        assert_eq!((t.count, t.gaps), (1, 3));
    }
}
