//! The MCAP file a recorder writes: profile `ros2`, one `cdr` channel per service plus
//! `/joint_states`, messages in log-time order ([`super::order`]), and at a clean end the
//! counts, cycle ranges and gaps that `info` answers from without reading the messages.
//!
//! Log times are on a real timeline: the wall time when the recording was created
//! (`backdrive` metadata `log_time_origin_ns`) plus plant time (sensor, truth, joint states)
//! or cycle × period (commands, loop statistics, events). In lockstep the bodies are
//! deterministic; only the log, publish and `/joint_states` header times carry the wall clock.

use super::order::Reorder;
use super::ros2::{self, EventMsg, JointState};
use super::schema::{CDR_LE, CHANNELS, Kind, OFFERED_QOS, PROFILE, Pod, bytes_of, schema_text};
use super::signals;
use anyhow::Context;
use backdrive_core::config::Experiment;
use backdrive_core::control::ControlEvent;
use backdrive_core::sample::{ActuatorCommand, GroundTruth, LoopStats, SensorSample};
use backdrive_core::scheduler::signals_out::{SignalInfo, SignalLayout, SignalsSample};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Channel index of the graph signals (after every [`Kind`]).
const SIGNALS: usize = CHANNELS.len();

/// Which cycles of one topic were accepted.
#[derive(Debug, Default)]
pub(crate) struct Track {
    pub(crate) next: Option<u64>,
    pub(crate) first: Option<u64>,
    pub(crate) count: u64,
    /// Cycles skipped, counted from cycle 0.
    pub(crate) gaps: u64,
}

impl Track {
    /// Accepts cycle `c` once; counts skipped cycles as gaps.
    pub(crate) fn accept(&mut self, c: u64) -> bool {
        let n = match self.next {
            Some(n) if c < n => return false, // a repeat (the handshake republishes sample 0)
            Some(n) => n,
            None => 0,
        };
        self.gaps += c - n;
        self.first.get_or_insert(c);
        self.next = Some(c + 1);
        self.count += 1;
        true
    }
}

/// The MCAP sequence number of a cycle: saturates rather than wrapping past `u32::MAX`
/// (the cycle itself is a `u64` in every body).
fn sequence(cycle: u64) -> u32 {
    u32::try_from(cycle).unwrap_or(u32::MAX)
}

/// The wall clock in ns since the Unix epoch.
pub(crate) fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Plant time [s] as ns.
fn plant_ns(time: f64) -> u64 {
    (time * 1e9).round() as u64
}

/// The MCAP file being written.
pub(crate) struct Sink {
    w: mcap::Writer<BufWriter<File>>,
    /// The file, for errors.
    path: PathBuf,
    channels: [u16; CHANNELS.len() + 1],
    /// Sensor, command, truth and loop statistics, in [`Kind`] order.
    pub(crate) tracks: [Track; 4],
    /// A graph's signals: their layout once it arrived (the channel exists from then on),
    /// and their cycles.
    signal_layout: Option<Vec<SignalInfo>>,
    signal_track: Track,
    n_events: u64,
    n_joint_states: u64,
    loop_skipped: u64,
    sensor_times: Option<(f64, f64)>,
    period_ns: u64,
    origin_ns: u64,
    order: Reorder,
}

impl Sink {
    /// Creates `out` (and its folder) with the `backdrive` metadata and every channel.
    pub(crate) fn create(exp: &Experiment, instance: &str, out: &Path) -> anyhow::Result<Self> {
        if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        }
        let file = File::create(out)
            .with_context(|| format!("cannot create recording {}", out.display()))?;
        let mut w = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(512 * 1024))
            .library(format!("backdrive {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .with_context(|| format!("cannot start the MCAP file {}", out.display()))?;
        let header_error = || format!("cannot write the header of {}", out.display());
        let origin_ns = wall_ns();
        let meta = BTreeMap::from([
            ("config".to_string(), exp.to_ron()?),
            ("version".into(), env!("CARGO_PKG_VERSION").into()),
            ("instance".into(), instance.into()),
            ("log_time_origin_ns".into(), origin_ns.to_string()),
        ]);
        w.write_metadata(&mcap::records::Metadata {
            name: "backdrive".into(),
            metadata: meta,
        })
        .with_context(header_error)?;
        let qos = BTreeMap::from([("offered_qos_profiles".to_string(), OFFERED_QOS.to_string())]);
        let mut channels = [0u16; CHANNELS.len() + 1];
        for (id, c) in channels.iter_mut().zip(&CHANNELS) {
            let sid = w
                .add_schema(c.schema, "ros2msg", schema_text(c.kind).as_bytes())
                .with_context(header_error)?;
            *id = w
                .add_channel(sid, c.topic, "cdr", &qos)
                .with_context(header_error)?;
        }
        Ok(Self {
            w,
            path: out.to_path_buf(),
            channels,
            tracks: Default::default(),
            signal_layout: None,
            signal_track: Track::default(),
            n_events: 0,
            n_joint_states: 0,
            loop_skipped: 0,
            sensor_times: None,
            period_ns: (exp.period_s() * 1e9).round() as u64,
            origin_ns,
            order: Reorder::default(),
        })
    }

    /// Holds one message of `kind` for `cycle` at `log_ns` after the origin; `body` appends
    /// its CDR body (after the header) to the buffer.
    fn hold(
        &mut self,
        kind: Kind,
        cycle: u64,
        log_ns: u64,
        body: impl FnOnce(&mut Vec<u8>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        self.hold_at(kind as usize, cycle, log_ns, body)
    }

    /// [`Self::hold`] on channel index `channel` (a [`Kind`], or [`SIGNALS`]).
    fn hold_at(
        &mut self,
        channel: usize,
        cycle: u64,
        log_ns: u64,
        body: impl FnOnce(&mut Vec<u8>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let mut b = self.order.buffer();
        body(&mut b)?;
        let log = self.origin_ns + log_ns;
        let now = std::time::Instant::now();
        self.order
            .push(log, channel, sequence(cycle), wall_ns(), b, now);
        Ok(())
    }

    fn hold_pod<T: Pod>(
        &mut self,
        kind: Kind,
        cycle: u64,
        log_ns: u64,
        v: &T,
    ) -> anyhow::Result<()> {
        self.hold(kind, cycle, log_ns, |b| {
            b.extend_from_slice(&CDR_LE);
            b.extend_from_slice(bytes_of(v));
            Ok(())
        })
    }

    /// A sensor sample (the first of each cycle).
    pub(crate) fn sensor(&mut self, s: &SensorSample) -> anyhow::Result<()> {
        if self.tracks[Kind::Sensor as usize].accept(s.cycle) {
            let first = self.sensor_times.map_or(s.time, |t| t.0);
            self.sensor_times = Some((first, s.time));
            self.hold_pod(Kind::Sensor, s.cycle, plant_ns(s.time), s)?;
        }
        Ok(())
    }

    /// A command.
    pub(crate) fn command(&mut self, c: &ActuatorCommand) -> anyhow::Result<()> {
        if self.tracks[Kind::Command as usize].accept(c.cycle) {
            self.hold_pod(Kind::Command, c.cycle, c.cycle * self.period_ns, c)?;
        }
        Ok(())
    }

    /// Ground truth, and the `/joint_states` message made from it.
    pub(crate) fn truth(&mut self, g: &GroundTruth) -> anyhow::Result<()> {
        if self.tracks[Kind::Truth as usize].accept(g.cycle) {
            let t = plant_ns(g.time);
            self.hold_pod(Kind::Truth, g.cycle, t, g)?;
            let js = JointState::of_truth(g, self.origin_ns + t);
            self.hold(Kind::JointStates, g.cycle, t, |b| Ok(ros2::encode(&js, b)?))?;
            self.n_joint_states += 1;
        }
        Ok(())
    }

    /// Loop statistics of a stepped cycle.
    pub(crate) fn stats(&mut self, l: &LoopStats) -> anyhow::Result<()> {
        if self.tracks[Kind::LoopStats as usize].accept(l.cycle) {
            self.loop_skipped += u64::from(l.skipped);
            self.hold_pod(Kind::LoopStats, l.cycle, l.cycle * self.period_ns, l)?;
        }
        Ok(())
    }

    /// A control event.
    pub(crate) fn event(&mut self, e: &ControlEvent) -> anyhow::Result<()> {
        self.n_events += 1;
        let m = EventMsg::of(e);
        self.hold(Kind::Events, e.cycle, e.cycle * self.period_ns, |b| {
            Ok(ros2::encode(&m, b)?)
        })
    }

    /// The layout of a graph's signals: adds their channel (once; a restarted scheduler
    /// sends it again).
    pub(crate) fn signal_layout(&mut self, l: &SignalLayout) -> anyhow::Result<()> {
        if self.signal_layout.is_some() {
            return Ok(());
        }
        let layout = l.signals();
        let text = signals::schema_text(&layout);
        let error = || format!("cannot add the signals channel to {}", self.path.display());
        let sid = self
            .w
            .add_schema(signals::SCHEMA, "ros2msg", text.as_bytes())
            .with_context(error)?;
        let meta = BTreeMap::from([
            ("offered_qos_profiles".to_string(), OFFERED_QOS.to_string()),
            (
                signals::LAYOUT_KEY.to_string(),
                serde_json::to_string(&layout)?,
            ),
        ]);
        self.channels[SIGNALS] = self
            .w
            .add_channel(sid, signals::TOPIC, "cdr", &meta)
            .with_context(error)?;
        self.signal_layout = Some(layout);
        Ok(())
    }

    /// A graph's signals of one cycle (dropped before their layout arrived).
    pub(crate) fn signals(&mut self, m: &SignalsSample) -> anyhow::Result<()> {
        if self.signal_layout.is_some() && self.signal_track.accept(m.cycle) {
            let log = m.cycle * self.period_ns;
            self.hold_at(SIGNALS, m.cycle, log, |b| {
                signals::encode(m, b);
                Ok(())
            })?;
        }
        Ok(())
    }

    /// Writes the held messages that are due (every one when `all`), in log-time order.
    pub(crate) fn write_due(&mut self, all: bool) -> anyhow::Result<()> {
        while let Some(p) = self.order.pop(all, std::time::Instant::now()) {
            self.w
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: self.channels[p.channel],
                        sequence: p.sequence,
                        log_time: p.log_time,
                        publish_time: p.publish_time,
                    },
                    &p.data,
                )
                .with_context(|| format!("cannot write to {}", self.path.display()))?;
            self.order.recycle(p.data);
        }
        Ok(())
    }

    /// Ends the current chunk so that a crash cannot lose it.
    pub(crate) fn flush(&mut self) -> anyhow::Result<()> {
        self.w
            .flush()
            .with_context(|| format!("cannot flush {}", self.path.display()))
    }

    /// Writes what is held, the counts and gaps of every topic (`backdrive.recording`) and
    /// the summary.
    pub(crate) fn finish(mut self) -> anyhow::Result<()> {
        self.write_due(true)?;
        let mut end = BTreeMap::new();
        for (c, tr) in CHANNELS.iter().zip(&self.tracks) {
            end.insert(format!("{}.count", c.name), tr.count.to_string());
            end.insert(format!("{}.gaps", c.name), tr.gaps.to_string());
            if let (Some(a), Some(n)) = (tr.first, tr.next) {
                end.insert(format!("{}.first_cycle", c.name), a.to_string());
                end.insert(format!("{}.last_cycle", c.name), (n - 1).to_string());
            }
        }
        if let Some((a, b)) = self.sensor_times {
            end.insert("sensor.first_time".into(), a.to_string());
            end.insert("sensor.last_time".into(), b.to_string());
        }
        if let Some(l) = &self.signal_layout {
            let t = &self.signal_track;
            end.insert(format!("{}.count", signals::NAME), t.count.to_string());
            end.insert(format!("{}.gaps", signals::NAME), t.gaps.to_string());
            end.insert(
                format!("{}.layout", signals::NAME),
                serde_json::to_string(l)?,
            );
        }
        end.insert("events.count".into(), self.n_events.to_string());
        end.insert("joint_states.count".into(), self.n_joint_states.to_string());
        end.insert("loop_stats.skipped".into(), self.loop_skipped.to_string());
        end.insert("restamped".into(), self.order.restamped.to_string());
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: "backdrive.recording".into(),
                metadata: end,
            })
            .with_context(|| format!("cannot write the counts to {}", self.path.display()))?;
        self.w
            .finish()
            .with_context(|| format!("cannot finalise the MCAP file {}", self.path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!((t.count, t.gaps, t.next, t.first), (3, 2, Some(5), Some(0)));
    }

    #[test]
    fn a_track_starting_late_counts_the_missed_start_as_gaps() {
        let mut t = Track::default();
        assert!(t.accept(3));
        assert_eq!((t.count, t.gaps, t.first), (1, 3, Some(3)));
    }

    #[test]
    fn sequence_numbers_saturate_instead_of_wrapping() {
        assert_eq!(sequence(7), 7);
        assert_eq!(sequence(u64::from(u32::MAX)), u32::MAX);
        assert_eq!(sequence(u64::from(u32::MAX) + 5), u32::MAX);
    }
}
