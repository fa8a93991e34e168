//! What a recording holds — counts, cycle ranges, gaps, duration, metadata — answered from
//! its summary section alone (memory-mapped: only the footer, the summary and two metadata
//! records are touched, so a file of any size answers at once), or, for a file without one
//! (truncated, or recorded before the recorder wrote its ranges), from a full read.

use super::reader::{Recording, gaps};
use super::schema::{CHANNELS, Kind};
use anyhow::Context;
use std::collections::BTreeMap;
use std::path::Path;

/// What `info` reports. Both ways of reading give the same facts for the same file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Facts {
    /// The file has its footer.
    pub finalized: bool,
    /// Why reading stopped early, if it did.
    pub error: Option<String>,
    /// Metadata records by name (`backdrive`, `backdrive.recording`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Messages per channel by short name (channels without messages left out).
    pub counts: BTreeMap<String, u64>,
    /// Messages per topic, as the file names them.
    pub topics: BTreeMap<String, u64>,
    /// Plant time from the first to the last sensor sample [s].
    pub duration_s: f64,
    /// First and last cycle of each of sensor, command, truth and loop statistics
    /// ([`Kind`] order), and the cycles missing between them.
    pub cycles: [(Option<(u64, u64)>, u64); 4],
    /// Control events.
    pub events: u64,
    /// Cycles the loop skipped itself (the sum of `loop_stats.skipped`).
    pub loop_skipped: u64,
    /// The names, units and tasks of a controller graph's recorded signals (none without
    /// the signals channel).
    pub signals: Vec<backdrive_core::scheduler::signals_out::SignalInfo>,
}

impl Facts {
    /// The facts of a fully read recording.
    pub fn of_recording(r: &Recording) -> Self {
        let duration_s = match (r.sensor.first(), r.sensor.last()) {
            (Some(a), Some(b)) => b.time - a.time,
            _ => 0.0,
        };
        Self {
            finalized: r.finalized,
            error: r.error.clone(),
            metadata: r.metadata.clone(),
            counts: r.counts.clone(),
            topics: r.topics.clone(),
            duration_s,
            cycles: [
                gaps(r.sensor.iter().map(|c| c.cycle)),
                gaps(r.command.iter().map(|c| c.cycle)),
                gaps(r.truth.iter().map(|c| c.cycle)),
                gaps(r.stats.iter().map(|c| c.cycle)),
            ],
            events: r.events.len() as u64,
            loop_skipped: r.stats.iter().map(|s| u64::from(s.skipped)).sum(),
            signals: r.signal_layout.clone(),
        }
    }

    /// The facts from the summary section, or `None` if the file has no usable summary
    /// (no footer, or recorded before the recorder wrote its cycle ranges).
    pub fn from_summary(path: &Path) -> anyhow::Result<Option<Self>> {
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
        // SAFETY: the map is only read. A recording is not modified once finalised; a file
        // truncated under us while mapped would fault, the same risk every MCAP reader
        // that maps files (Foxglove's, the Go CLI) takes.
        let map = unsafe { memmap2::Mmap::map(&file) }
            .with_context(|| format!("cannot map {}", path.display()))?;
        if map.len() < 8 || &map[..8] != mcap::MAGIC {
            anyhow::bail!(
                "{} is not an MCAP file (no MCAP magic at its start)",
                path.display()
            );
        }
        let Ok(Some(summary)) = mcap::Summary::read(&map) else {
            return Ok(None);
        };
        let mut metadata = BTreeMap::new();
        for ix in &summary.metadata_indexes {
            if let Ok(m) = mcap::read::metadata(&map, ix) {
                metadata.insert(m.name, m.metadata);
            }
        }
        let (Some(stats), Some(end)) = (&summary.stats, metadata.get("backdrive.recording")) else {
            return Ok(None);
        };
        if !end.contains_key("joint_states.count") {
            return Ok(None); // an older recorder: no cycle ranges
        }
        let num = |k: &str| end.get(k).and_then(|v| v.parse::<u64>().ok());
        let range = |name: &str| -> (Option<(u64, u64)>, u64) {
            let r = num(&format!("{name}.first_cycle")).zip(num(&format!("{name}.last_cycle")));
            let gaps = num(&format!("{name}.gaps")).unwrap_or(0);
            (r, gaps.saturating_sub(r.map_or(0, |r| r.0)))
        };
        let time = |k: &str| end.get(k).and_then(|v| v.parse::<f64>().ok());
        let mut facts = Self {
            finalized: true,
            duration_s: time("sensor.last_time")
                .zip(time("sensor.first_time"))
                .map_or(0.0, |(b, a)| b - a),
            cycles: [
                range(Kind::Sensor.spec().name),
                range(Kind::Command.spec().name),
                range(Kind::Truth.spec().name),
                range(Kind::LoopStats.spec().name),
            ],
            events: num("events.count").unwrap_or(0),
            loop_skipped: num("loop_stats.skipped").unwrap_or(0),
            signals: end
                .get(&format!("{}.layout", super::signals::NAME))
                .and_then(|t| serde_json::from_str(t).ok())
                .unwrap_or_default(),
            ..Self::default()
        };
        for (id, &n) in stats.channel_message_counts.iter().filter(|c| *c.1 > 0) {
            let Some(ch) = summary.channels.get(id) else {
                continue;
            };
            *facts.topics.entry(ch.topic.clone()).or_default() += n;
            if let Some(k) = Kind::of_topic(&ch.topic) {
                *facts.counts.entry(k.spec().name.to_string()).or_default() += n;
            } else if ch.topic == super::signals::TOPIC {
                *facts.counts.entry(super::signals::NAME.into()).or_default() += n;
            }
        }
        facts.metadata = metadata;
        Ok(Some(facts))
    }

    /// The topic of a channel's short name in this file (the ROS 2 name, or the bare one in
    /// older recordings).
    pub fn topic_of<'a>(&self, name: &'a str) -> &'a str {
        if name == super::signals::NAME {
            return super::signals::TOPIC;
        }
        CHANNELS
            .iter()
            .find(|c| c.name == name)
            .map(|c| c.topic)
            .filter(|t| self.topics.contains_key(*t))
            .unwrap_or(name)
    }
}
