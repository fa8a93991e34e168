//! Recording to MCAP and reading it back: the recorder process, `info`, `export` and the data
//! behind `replay`.
//!
//! One MCAP channel per service. Sensor, command, ground-truth and loop-statistics messages are
//! `cdr` with `ros2msg` schemas (Foxglove and the ROS 2 tooling decode them without plug-ins):
//! the payload types are `#[repr(C)]` with naturally aligned fields, so their CDR body is
//! exactly their in-memory bytes after the 4-byte CDR header. Control events are `json`. The
//! resolved experiment (RON) and the software version go into a `backdrive` metadata record
//! at the start of the file; counts and gaps into `backdrive.recording` at a clean end.
//!
//! Log times are plant time (deterministic); publish times are the wall clock.

use anyhow::{Context, anyhow, bail};
use backdrive_core::config::Experiment;
use backdrive_core::control::ControlEvent;
use backdrive_core::sample::{
    ActuatorCommand, GroundTruth, LoopStats, MAX_JOINTS, RecorderProgress, SensorSample,
};
use backdrive_core::transport::{Names, node, publisher, subscriber, termination_flag};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Topics, in channel order.
pub const TOPICS: [&str; 5] = ["sensor", "command", "truth", "loop_stats", "events"];

const CDR_LE: [u8; 4] = [0, 1, 0, 0];

fn schemas() -> [(&'static str, String); 4] {
    let n = MAX_JOINTS;
    let sep = "================================================================================";
    [
        (
            "backdrive_msgs/msg/SensorSample",
            format!(
                "uint64 cycle\nfloat64 time\nuint32 joint_count\nuint32 status\nbackdrive_msgs/JointSensor[{n}] joints\n{sep}\nMSG: backdrive_msgs/JointSensor\nfloat64 motor_angle\nfloat64 load_angle\nfloat64 motor_torque\nfloat64 force\n"
            ),
        ),
        (
            "backdrive_msgs/msg/ActuatorCommand",
            format!(
                "uint64 cycle\nuint64 controller_id\nuint32 joint_count\nuint32 status\nfloat64[{n}] torque_ref\nfloat64[{}] diag\n",
                n * backdrive_core::sample::DIAG_SLOTS
            ),
        ),
        (
            "backdrive_msgs/msg/GroundTruth",
            format!(
                "uint64 cycle\nfloat64 time\nuint32 joint_count\nuint32 reserved\nbackdrive_msgs/JointTruth[{n}] joints\n{sep}\nMSG: backdrive_msgs/JointTruth\nfloat64 theta_m\nfloat64 theta_l\nfloat64 omega_m\nfloat64 omega_l\nfloat64 torque_motor\nfloat64 shaft_torque\nfloat64 d_l\nfloat64 omega_model\n"
            ),
        ),
        (
            "backdrive_msgs/msg/LoopStats",
            "uint64 cycle\nuint64 t_start_ns\nuint64 compute_ns\nuint64 lateness_ns\nuint32 flags\nuint32 skipped\n".to_string(),
        ),
    ]
}

/// Plain-old-data payloads that can be copied to and from bytes.
///
/// # Safety
/// Implementors are `#[repr(C)]`, contain only integers and floats, and have no padding, so
/// every byte pattern of their size is a valid value.
pub unsafe trait Pod: Copy + Default {}
// SAFETY: repr(C), only u64/f64/u32 fields, sizes are multiples of 8 without padding.
unsafe impl Pod for SensorSample {}
// SAFETY: as above.
unsafe impl Pod for ActuatorCommand {}
// SAFETY: as above.
unsafe impl Pod for GroundTruth {}
// SAFETY: as above.
unsafe impl Pod for LoopStats {}

/// The bytes of a POD value.
pub fn bytes_of<T: Pod>(v: &T) -> &[u8] {
    // SAFETY: T is Pod: initialised, no padding; the slice covers exactly the value.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A POD value from exactly `size_of::<T>()` bytes.
pub fn from_bytes<T: Pod>(b: &[u8]) -> Option<T> {
    if b.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: length checked; T is Pod so any bit pattern is valid; read_unaligned handles
    // the buffer's alignment.
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) })
}

/// Arguments of the recorder process.
#[derive(Debug, clap::Parser)]
#[command(
    name = "backdrive-recorder",
    about = "Records a bench's services to MCAP"
)]
pub struct RecorderArgs {
    /// Resolved experiment (JSON from the launcher, or RON).
    #[arg(long)]
    pub config: PathBuf,
    /// Instance to record.
    #[arg(long)]
    pub instance: String,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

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

/// Runs the recorder until SIGINT/SIGTERM, then drains what is queued and finalises the file.
pub fn recorder_main(a: RecorderArgs) -> anyhow::Result<()> {
    let exp = backdrive_plant_sim::load_experiment(&a.config)?;
    let names = Names::new(&a.instance);
    let node = node(&format!("backdrive-recorder-{}", a.instance))?;
    let sensor = subscriber::<SensorSample>(&node, &names.service("sensor"))?;
    let command = subscriber::<ActuatorCommand>(&node, &names.service("command"))?;
    let truth = subscriber::<GroundTruth>(&node, &names.service("truth"))?;
    let stats = subscriber::<LoopStats>(&node, &names.service("loop_stats"))?;
    let events = subscriber::<ControlEvent>(&node, &names.service("events"))?;
    let progress = publisher::<RecorderProgress>(&node, &names.service("recorder_progress"))?;
    let stop = termination_flag();

    if let Some(d) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let file = std::fs::File::create(&a.out)
        .with_context(|| format!("cannot create recording {}", a.out.display()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Lz4))
        .chunk_size(Some(512 * 1024))
        .library(format!("backdrive {}", env!("CARGO_PKG_VERSION")))
        .create(std::io::BufWriter::new(file))
        .context("cannot start MCAP file")?;
    let mut meta = BTreeMap::new();
    meta.insert("config".to_string(), exp.to_ron()?);
    meta.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
    meta.insert("instance".to_string(), a.instance.clone());
    w.write_metadata(&mcap::records::Metadata {
        name: "backdrive".into(),
        metadata: meta,
    })?;
    let mut ch = Vec::new();
    for (topic, (name, text)) in TOPICS.iter().zip(schemas()) {
        let sid = w.add_schema(name, "ros2msg", text.as_bytes())?;
        ch.push(w.add_channel(sid, topic, "cdr", &BTreeMap::new())?);
    }
    let ev_schema = br#"{"type":"object","properties":{"cycle":{"type":"integer"},"kind":{"type":"string"},"detail":{"type":"object"}}}"#;
    let sid = w.add_schema("backdrive.ControlEvent", "jsonschema", ev_schema)?;
    ch.push(w.add_channel(sid, "events", "json", &BTreeMap::new())?);

    let period_ns = (exp.period_s() * 1e9).round() as u64;
    let wall = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    };
    let mut tracks: Vec<Track> = (0..4)
        .map(|_| Track {
            next: None,
            count: 0,
            gaps: 0,
        })
        .collect();
    let mut n_events = 0u64;
    let mut buf = Vec::with_capacity(1024);
    let mut write = |w: &mut mcap::Writer<_>,
                     chan: u16,
                     cycle: u64,
                     log: u64,
                     body: &[u8],
                     json: bool|
     -> anyhow::Result<()> {
        buf.clear();
        if !json {
            buf.extend_from_slice(&CDR_LE);
        }
        buf.extend_from_slice(body);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: chan,
                sequence: cycle as u32,
                log_time: log,
                publish_time: wall(),
            },
            &buf,
        )?;
        Ok(())
    };
    println!("ready");
    std::io::stdout().flush().ok();
    let mut last_flush = Instant::now();
    let mut idle_since: Option<Instant> = None;
    let mut reported = 0u64;
    loop {
        let mut got = false;
        while let Ok(Some(s)) = sensor.receive() {
            got = true;
            if tracks[0].accept(s.cycle) {
                write(
                    &mut w,
                    ch[0],
                    s.cycle,
                    (s.time * 1e9).round() as u64,
                    bytes_of(&*s),
                    false,
                )?;
            }
        }
        while let Ok(Some(s)) = truth.receive() {
            got = true;
            if tracks[2].accept(s.cycle) {
                write(
                    &mut w,
                    ch[2],
                    s.cycle,
                    (s.time * 1e9).round() as u64,
                    bytes_of(&*s),
                    false,
                )?;
            }
        }
        while let Ok(Some(s)) = command.receive() {
            got = true;
            if tracks[1].accept(s.cycle) {
                write(
                    &mut w,
                    ch[1],
                    s.cycle,
                    s.cycle * period_ns,
                    bytes_of(&*s),
                    false,
                )?;
            }
        }
        while let Ok(Some(s)) = stats.receive() {
            got = true;
            if tracks[3].accept(s.cycle) {
                write(
                    &mut w,
                    ch[3],
                    s.cycle,
                    s.cycle * period_ns,
                    bytes_of(&*s),
                    false,
                )?;
            }
        }
        while let Ok(Some(e)) = events.receive() {
            got = true;
            n_events += 1;
            let kind = match e.kind {
                1 => "switch",
                2 => "set",
                3 => "refused",
                4 => "fault",
                _ => "unknown",
            };
            let detail: serde_json::Value =
                serde_json::from_str(&e.detail_text()).unwrap_or_default();
            let j =
                serde_json::json!({"cycle": e.cycle, "kind": kind, "detail": detail}).to_string();
            write(
                &mut w,
                ch[4],
                e.cycle,
                e.cycle * period_ns,
                j.as_bytes(),
                true,
            )?;
        }
        // Every command below this cycle is in the file (or counted as a gap).
        let done = tracks[1].next.unwrap_or(0);
        if done != reported {
            let _ = progress.send_copy(RecorderProgress {
                cycles_recorded: done,
            });
            reported = done;
        }
        if last_flush.elapsed() > Duration::from_millis(100) {
            // Bounds what a crash can lose to ~0.1 s: completed chunks survive a SIGKILL.
            w.flush()?;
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
    let mut end = BTreeMap::new();
    for (t, tr) in TOPICS.iter().zip(&tracks) {
        end.insert(format!("{t}.count"), tr.count.to_string());
        end.insert(format!("{t}.gaps"), tr.gaps.to_string());
    }
    end.insert("events.count".into(), n_events.to_string());
    w.write_metadata(&mcap::records::Metadata {
        name: "backdrive.recording".into(),
        metadata: end,
    })?;
    w.finish().context("cannot finalise the MCAP file")?;
    Ok(())
}

/// Everything read back from a recording.
#[derive(Debug, Default)]
pub struct Recording {
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Sensor samples in cycle order.
    pub sensor: Vec<SensorSample>,
    /// Commands in cycle order.
    pub command: Vec<ActuatorCommand>,
    /// Ground truth in cycle order.
    pub truth: Vec<GroundTruth>,
    /// Loop statistics.
    pub stats: Vec<LoopStats>,
    /// Control events.
    pub events: Vec<serde_json::Value>,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Why reading stopped early (truncated or corrupted file), if it did.
    pub error: Option<String>,
    /// The file was finalised (footer present).
    pub finalized: bool,
}

impl Recording {
    /// Reads `path`; a truncated or damaged file gives what was complete plus `error`.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let data =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        if data.len() < 8 || &data[..8] != mcap::MAGIC {
            bail!(
                "{} is not an MCAP file (no MCAP magic at its start)",
                path.display()
            );
        }
        let mut r = Recording::default();
        // A damaged record or chunk header can claim terabytes; find the first one before
        // handing anything to the MCAP reader, and read only what precedes it.
        let (cut, damage) = sane_prefix(&data);
        let data = &data[..cut];
        let opts = enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic);
        if let Ok(lin) = mcap::read::LinearReader::new_with_options(data, opts) {
            for rec in lin {
                match rec {
                    Ok(mcap::records::Record::Metadata(m)) => {
                        r.metadata.insert(m.name, m.metadata);
                    }
                    Ok(mcap::records::Record::Footer(_)) => r.finalized = true,
                    Ok(_) => {}
                    Err(_) => break, // the message pass below reports it
                }
            }
        }
        // Chunk sizes and CRCs were checked by `sane_prefix`.
        let stream = mcap::MessageStream::new_with_options(data, opts)
            .map_err(|e| anyhow!("{}: {e}", path.display()))?;
        for (i, m) in stream.enumerate() {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    r.error = Some(format!("stopped after {i} messages: {e}"));
                    break;
                }
            };
            let topic = m.channel.topic.clone();
            *r.counts.entry(topic.clone()).or_default() += 1;
            if let Err(e) = r.decode(&topic, &m.data) {
                r.error = Some(format!("message {i} on `{topic}`: {e}"));
                break;
            }
        }
        if let Some(d) = damage {
            r.finalized = false;
            r.error = Some(match r.error.take() {
                Some(e) => format!("{d}; {e}"),
                None => d,
            });
        }
        Ok(r)
    }

    fn decode(&mut self, topic: &str, data: &[u8]) -> Result<(), String> {
        fn pod<T: Pod>(d: &[u8], what: &str) -> Result<T, String> {
            if d.len() < 4 || d[..4] != CDR_LE {
                return Err("not little-endian CDR".into());
            }
            from_bytes(&d[4..]).ok_or_else(|| format!("wrong size for {what}"))
        }
        match topic {
            "sensor" => self.sensor.push(pod(data, "SensorSample")?),
            "command" => self.command.push(pod(data, "ActuatorCommand")?),
            "truth" => self.truth.push(pod(data, "GroundTruth")?),
            "loop_stats" => self.stats.push(pod(data, "LoopStats")?),
            "events" => self
                .events
                .push(serde_json::from_slice(data).map_err(|e| format!("bad event JSON: {e}"))?),
            _ => {}
        }
        Ok(())
    }

    /// The embedded experiment.
    pub fn experiment(&self) -> anyhow::Result<Experiment> {
        let text = self
            .metadata
            .get("backdrive")
            .and_then(|m| m.get("config"))
            .ok_or_else(|| anyhow!("recording has no `backdrive` metadata with the config"))?;
        Ok(Experiment::from_ron_str(text, "<recorded config>")?)
    }
}

/// Walks the MCAP record framing (opcode u8, length u64, body) and returns the length of the
/// prefix whose records are plausible, with a description of the first damage, if any.
fn sane_prefix(data: &[u8]) -> (usize, Option<String>) {
    const CHUNK: u8 = 0x06;
    let mut at = mcap::MAGIC.len();
    while at < data.len() {
        if data[at..] == *mcap::MAGIC {
            return (data.len(), None); // the closing magic
        }
        if data.len() - at < 9 {
            // A partial record header: a truncated file.
            return (
                at,
                Some(format!("file ends inside a record header at byte {at}")),
            );
        }
        let op = data[at];
        let len = u64::from_le_bytes(data[at + 1..at + 9].try_into().expect("8 bytes"));
        let body = at + 9;
        if len > (data.len() - body) as u64 {
            return (
                at,
                Some(format!(
                    "record at byte {at} (opcode {op:#04x}) claims {len} bytes, past the end of the file: truncated or damaged"
                )),
            );
        }
        if op == CHUNK
            && let Err(why) = check_chunk(&data[body..body + len as usize])
        {
            return (at, Some(format!("chunk at byte {at} is damaged: {why}")));
        }
        at = body + len as usize;
    }
    (data.len(), None)
}

/// Checks one chunk record body: plausible sizes, and the CRC of its decompressed records
/// (the MCAP reader would otherwise parse damaged records, whose lengths can be anything).
fn check_chunk(b: &[u8]) -> Result<(), String> {
    let u64_at = |o: usize| -> Result<u64, String> {
        b.get(o..o + 8)
            .map(|x| u64::from_le_bytes(x.try_into().expect("8 bytes")))
            .ok_or_else(|| "chunk header cut short".to_string())
    };
    let uncompressed = u64_at(16)?;
    let crc = b
        .get(24..28)
        .map(|x| u32::from_le_bytes(x.try_into().expect("4 bytes")))
        .ok_or("chunk header cut short")?;
    let clen = b
        .get(28..32)
        .map(|x| u32::from_le_bytes(x.try_into().expect("4 bytes")) as usize)
        .ok_or("chunk header cut short")?;
    let compression = b.get(32..32 + clen).ok_or("chunk header cut short")?;
    let rlen = u64_at(32 + clen)? as usize;
    let records = b
        .get(40 + clen..40 + clen + rlen)
        .ok_or("chunk records cut short")?;
    if uncompressed > (256 * rlen as u64 + 4096).min(1 << 30) {
        return Err(format!(
            "claims {uncompressed} bytes uncompressed from {rlen}"
        ));
    }
    let plain = match compression {
        b"" => records.to_vec(),
        b"lz4" => {
            let mut out = Vec::with_capacity(uncompressed as usize);
            let dec = lz4::Decoder::new(records).map_err(|e| format!("lz4: {e}"))?;
            std::io::Read::read_to_end(&mut std::io::Read::take(dec, uncompressed + 1), &mut out)
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => {
            return Err(format!(
                "unsupported compression `{}`",
                String::from_utf8_lossy(other)
            ));
        }
    };
    if plain.len() as u64 != uncompressed {
        return Err(format!(
            "{} bytes decompressed, header says {uncompressed}",
            plain.len()
        ));
    }
    if crc != 0 && crc32fast::hash(&plain) != crc {
        return Err("CRC mismatch".into());
    }
    Ok(())
}

/// Missing cycle indices in a sorted cycle sequence (between its first and last).
pub fn gaps(cycles: impl Iterator<Item = u64>) -> (Option<(u64, u64)>, u64) {
    let mut range: Option<(u64, u64)> = None;
    let mut missing = 0;
    for c in cycles {
        range = Some(match range {
            None => (c, c),
            Some((a, b)) => {
                if c > b + 1 {
                    missing += c - b - 1;
                }
                (a, c.max(b))
            }
        });
    }
    (range, missing)
}

/// `backdrive info`.
pub fn info(path: &Path, json: bool) -> anyhow::Result<i32> {
    let r = Recording::read(path)?;
    let (range, missing) = gaps(r.command.iter().map(|c| c.cycle));
    let (srange, smissing) = gaps(r.sensor.iter().map(|c| c.cycle));
    let duration = match (r.sensor.first(), r.sensor.last()) {
        (Some(a), Some(b)) => b.time - a.time,
        _ => 0.0,
    };
    let config = r
        .metadata
        .get("backdrive")
        .and_then(|m| m.get("config"))
        .cloned();
    // Cycles the loop itself skipped (real time, stale samples) are not recorder losses.
    let loop_skipped: u64 = r.stats.iter().map(|s| s.skipped as u64).sum();
    let (_, truth_missing) = gaps(r.truth.iter().map(|c| c.cycle));
    let (_, stats_missing) = gaps(r.stats.iter().map(|c| c.cycle));
    let lost = smissing
        + truth_missing
        + missing.saturating_sub(loop_skipped)
        + stats_missing.saturating_sub(loop_skipped);
    let v = serde_json::json!({
        "file": path,
        "finalized": r.finalized,
        "error": r.error,
        "version": r.metadata.get("backdrive").and_then(|m| m.get("version")),
        "instance": r.metadata.get("backdrive").and_then(|m| m.get("instance")),
        "channels": r.counts,
        "duration_s": duration,
        "command_cycles": range,
        "command_gaps": missing,
        "sensor_cycles": srange,
        "sensor_gaps": smissing,
        "events": r.events.len(),
        "loop_skipped_cycles": loop_skipped,
        "recorder_lost_messages": lost,
        "recorder": r.metadata.get("backdrive.recording"),
        "config": config,
    });
    if json {
        println!("{v}");
    } else {
        println!("{}", path.display());
        match &r.error {
            None if r.finalized => println!("  state      complete (finalised)"),
            None => println!("  state      not finalised, but every chunk read"),
            Some(e) => println!(
                "  state      TRUNCATED or damaged, read up to the last complete chunk: {e}"
            ),
        }
        println!("  version    {}", v["version"].as_str().unwrap_or("?"));
        for (t, n) in &r.counts {
            println!("  channel    {t:<11} {n} messages");
        }
        println!("  duration   {duration:.4} s of plant time");
        if let Some((a, b)) = range {
            println!(
                "  cycles     {a}..={b}, {missing} missing commands, {smissing} missing samples"
            );
        }
        println!(
            "  gaps       recorder lost {lost} messages; the loop skipped {loop_skipped} cycles itself"
        );
        println!("  events     {}", r.events.len());
        if let Some(c) = config {
            println!(
                "  config\n{}",
                c.lines()
                    .map(|l| format!("    {l}"))
                    .collect::<Vec<_>>()
                    .join("\n")
            );
        }
    }
    Ok(if r.error.is_some() { 3 } else { 0 })
}

/// Joins truth and commands by cycle into trace rows.
pub fn trace_rows(r: &Recording) -> anyhow::Result<Vec<backdrive_plant_sim::TraceRow>> {
    if r.truth.is_empty() {
        bail!(
            "the recording has no ground truth (it is not from the plant simulator), so there is no trace to export"
        );
    }
    let mut cmd: BTreeMap<u64, &ActuatorCommand> = BTreeMap::new();
    for c in &r.command {
        cmd.insert(c.cycle, c);
    }
    Ok(r.truth
        .iter()
        .map(|g| {
            let j = &g.joints[0];
            let c = cmd.get(&g.cycle);
            backdrive_plant_sim::TraceRow {
                t: g.time,
                theta_m: j.theta_m,
                theta_l: j.theta_l,
                omega_m: j.omega_m,
                omega_l: j.omega_l,
                dtheta: j.theta_m - j.theta_l,
                torque_ref: c.map_or(f64::NAN, |c| c.torque_ref[0]),
                torque_motor: j.torque_motor,
                shaft_torque: j.shaft_torque,
                d_l: j.d_l,
                omega_model: j.omega_model,
                d_hat: c.map_or(f64::NAN, |c| c.diag[0][backdrive_core::sample::DIAG_D_HAT]),
                omega_l_ref: c.map_or(f64::NAN, |c| {
                    c.diag[0][backdrive_core::sample::DIAG_OMEGA_L_REF]
                }),
            }
        })
        .collect())
}

/// `backdrive export`.
pub fn export(path: &Path, csv: &Path) -> anyhow::Result<i32> {
    let r = Recording::read(path)?;
    if let (Some(e), true) = (&r.error, r.truth.is_empty()) {
        bail!(
            "{} is truncated or damaged before its first complete chunk, nothing to export ({e})",
            path.display()
        );
    }
    let rows = trace_rows(&r)?;
    let extended = rows
        .iter()
        .any(|x| x.d_hat.is_finite() || x.omega_l_ref.is_finite());
    backdrive_plant_sim::write_trace(csv, &rows, extended)
        .with_context(|| format!("cannot write {}", csv.display()))?;
    eprintln!("wrote {} rows to {}", rows.len(), csv.display());
    if let Some(e) = &r.error {
        eprintln!(
            "warning: {} is truncated; exported what was complete ({e})",
            path.display()
        );
        return Ok(3);
    }
    Ok(0)
}

/// Replay driver: publishes recorded samples in place of the plant.
pub struct ReplayBackend {
    samples: Vec<SensorSample>,
    /// Commands received, by cycle.
    pub commands: Vec<ActuatorCommand>,
}

impl ReplayBackend {
    /// A driver replaying `samples` (cycle k at index k).
    pub fn new(samples: Vec<SensorSample>) -> Self {
        let n = samples.len();
        Self {
            samples,
            commands: vec![ActuatorCommand::default(); n],
        }
    }
}

impl backdrive_core::driver::Backend for ReplayBackend {
    fn sense(&mut self, cycle: u64, _time: f64) -> (SensorSample, Option<GroundTruth>) {
        let mut s = self.samples[cycle as usize];
        s.status &= !backdrive_core::sample::SENSOR_LAST; // the driver sets it itself
        (s, None)
    }
    fn actuate(&mut self, cycle: u64, cmd: &ActuatorCommand) {
        if let Some(c) = self.commands.get_mut(cycle as usize) {
            *c = *cmd;
        }
    }
    fn advance(&mut self, _dt: f64) {}
}

/// Hidden `backdrive replay-driver`: runs the replay backend, writes the commands it got.
pub fn replay_driver(
    config: &Path,
    recording: &Path,
    instance: &str,
    commands_out: &Path,
) -> anyhow::Result<()> {
    let exp = backdrive_plant_sim::load_experiment(config)?;
    let r = Recording::read(recording)?;
    let n = exp.cycles() as usize;
    let samples: Vec<SensorSample> = r.sensor.into_iter().take(n).collect();
    if samples.len() < n {
        bail!(
            "{}: {} sensor samples, the replay needs {n}",
            recording.display(),
            samples.len()
        );
    }
    for (k, s) in samples.iter().enumerate() {
        if s.cycle != k as u64 {
            bail!(
                "{}: sensor samples are not contiguous at cycle {k} (found {}); replay needs every cycle",
                recording.display(),
                s.cycle
            );
        }
    }
    let mut b = ReplayBackend::new(samples);
    let report = backdrive_core::driver::run_driver(
        &mut b,
        &exp,
        instance,
        &format!("backdrive-replay-{instance}"),
    )?;
    let mut out =
        Vec::with_capacity(report.cycles as usize * std::mem::size_of::<ActuatorCommand>());
    for c in &b.commands[..report.cycles as usize] {
        out.extend_from_slice(bytes_of(c));
    }
    std::fs::write(commands_out, out)
        .with_context(|| format!("cannot write {}", commands_out.display()))?;
    Ok(())
}

/// Reads the commands file of a replay driver.
pub fn read_commands(path: &Path) -> anyhow::Result<Vec<ActuatorCommand>> {
    let b = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(b.chunks_exact(std::mem::size_of::<ActuatorCommand>())
        .filter_map(from_bytes)
        .collect())
}

/// Recorded swaps and parameter changes as a schedule for the replay.
pub fn schedule_from_events(
    events: &[serde_json::Value],
) -> Vec<backdrive_core::config::ScheduledChange> {
    use backdrive_core::config::{Change, ControllerConfig, ScheduledChange};
    let mut out = Vec::new();
    for e in events {
        let cycle = e["cycle"].as_u64().unwrap_or(0);
        let d = &e["detail"];
        let change = match e["kind"].as_str() {
            Some("switch") => Change::Switch(ControllerConfig {
                plugin: d["plugin"].as_str().unwrap_or("").to_string(),
                params: d["params"].clone(),
            }),
            Some("set") => Change::Set(d["params"].clone()),
            _ => continue,
        };
        if cycle > 0 {
            out.push(ScheduledChange { cycle, change });
        }
    }
    out
}

/// Compares replayed torque commands with recorded ones: (cycles compared, first cycle whose
/// value differs, max |Δ torque_ref|, every bit equal). −0.0 and +0.0 count as the same value.
pub fn compare_commands(
    recorded: &[ActuatorCommand],
    replayed: &[ActuatorCommand],
) -> (usize, Option<u64>, f64, bool) {
    let n = recorded.len().min(replayed.len());
    let mut first = None;
    let mut max = 0.0f64;
    let mut bits = true;
    for k in 0..n {
        let (a, b) = (&recorded[k], &replayed[k]);
        for (x, y) in a.torque_ref.iter().zip(&b.torque_ref) {
            bits &= x.to_bits() == y.to_bits();
            let same = x == y || (x.is_nan() && y.is_nan());
            if !same {
                first.get_or_insert(a.cycle);
                max = max.max((x - y).abs());
            }
        }
    }
    (n, first, max, bits)
}
