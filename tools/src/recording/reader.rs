//! Reading a recording back, robustly: a truncated or damaged file gives every complete chunk
//! before the damage, plus a description of it.

use super::ros2::{self, EventMsg};
use super::schema::{CDR_LE, Kind, Pod, from_bytes};
use super::signals::{self, SignalsRow};
use anyhow::{Context, anyhow, bail};
use backdrive_core::config::Experiment;
use backdrive_core::sample::{ActuatorCommand, GroundTruth, LoopStats, MAX_JOINTS, SensorSample};
use backdrive_core::scheduler::signals_out::SignalInfo;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Everything read back from a recording.
#[derive(Debug, Default)]
pub struct Recording {
    /// The file read (empty for a recording built in memory), for errors.
    pub path: PathBuf,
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
    /// Control events as `{"cycle", "kind", "detail"}` records.
    pub events: Vec<serde_json::Value>,
    /// A controller graph's signals: their names and units (empty without the channel) and
    /// their values by cycle ([`super::signals`]).
    pub signal_layout: Vec<SignalInfo>,
    /// The signals of each recorded cycle, in order.
    pub signals: Vec<SignalsRow>,
    /// Messages per channel, by short name (`sensor`, …, `joint_states`; see
    /// [`super::CHANNELS`]), whichever topic names the file uses.
    pub counts: BTreeMap<String, u64>,
    /// Messages per topic, as the file names them.
    pub topics: BTreeMap<String, u64>,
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
        let mut r = Recording {
            path: path.to_path_buf(),
            ..Recording::default()
        };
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
            *r.topics.entry(m.channel.topic.clone()).or_default() += 1;
            if m.channel.topic == signals::TOPIC {
                if let Err(e) = r.decode_signals(&m.channel.metadata, &m.data) {
                    r.error = Some(format!("message {i} on `{}`: {e}", m.channel.topic));
                    break;
                }
                continue;
            }
            let Some(kind) = Kind::of_topic(&m.channel.topic) else {
                continue; // a channel this version does not know
            };
            *r.counts.entry(kind.spec().name.to_string()).or_default() += 1;
            let json = m.channel.message_encoding == "json";
            if let Err(e) = r.decode(kind, json, &m.data) {
                r.error = Some(format!("message {i} on `{}`: {e}", m.channel.topic));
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
        if !r.finalized && r.error.is_none() {
            // A writer killed right after a chunk flush leaves only complete records: nothing
            // is damaged, but the file is still incomplete.
            r.error = Some(
                "no footer: the file ends after its last complete record (the recorder stopped before finalising it)"
                    .into(),
            );
        }
        Ok(r)
    }

    /// Decodes one message of `kind`; `json` for the events of recordings made before every
    /// channel was CDR.
    fn decode(&mut self, kind: Kind, json: bool, data: &[u8]) -> Result<(), String> {
        fn pod<T: Pod>(d: &[u8], what: &str) -> Result<T, String> {
            if d.len() < 4 || d[..4] != CDR_LE {
                return Err("not little-endian CDR".into());
            }
            from_bytes(&d[4..]).ok_or_else(|| format!("wrong size for {what}"))
        }
        match kind {
            Kind::Sensor => self.sensor.push(pod(data, "SensorSample")?),
            Kind::Command => self.command.push(pod(data, "ActuatorCommand")?),
            Kind::Truth => self.truth.push(pod(data, "GroundTruth")?),
            Kind::LoopStats => self.stats.push(pod(data, "LoopStats")?),
            Kind::Events if json => self
                .events
                .push(serde_json::from_slice(data).map_err(|e| format!("bad event JSON: {e}"))?),
            Kind::Events => self.events.push(
                ros2::decode::<EventMsg>(data)
                    .map_err(|e| format!("bad event: {e}"))?
                    .to_record(),
            ),
            // Derived from the truth, which is read already.
            Kind::JointStates => {}
        }
        Ok(())
    }

    /// Decodes one message of the signals channel, whose `metadata` names them.
    fn decode_signals(
        &mut self,
        metadata: &BTreeMap<String, String>,
        data: &[u8],
    ) -> Result<(), String> {
        if self.signal_layout.is_empty() {
            self.signal_layout = signals::layout_of(metadata);
        }
        *self.counts.entry(signals::NAME.to_string()).or_default() += 1;
        let row = signals::decode(data, self.signal_layout.len())?;
        self.signals.push(row);
        Ok(())
    }

    /// The embedded experiment; errors name the recording (`<path> (recorded config)`).
    pub fn experiment(&self) -> anyhow::Result<Experiment> {
        let file = if self.path.as_os_str().is_empty() {
            "<recording>".to_string()
        } else {
            self.path.display().to_string()
        };
        let text = self
            .metadata
            .get("backdrive")
            .and_then(|m| m.get("config"))
            .ok_or_else(|| anyhow!("{file}: no `backdrive` metadata with the config"))?;
        Ok(Experiment::from_ron_str(
            text,
            &format!("{file} (recorded config)"),
        )?)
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

/// Joins truth and commands by cycle into trace rows: the bench's joint count (of the first
/// ground-truth message) and, per cycle, one row per joint (joint 0 first), as
/// [`backdrive_plant_sim::write_trace_axes`] takes them.
pub fn trace_rows(r: &Recording) -> anyhow::Result<(usize, Vec<backdrive_plant_sim::TraceRow>)> {
    if r.truth.is_empty() {
        bail!(
            "the recording has no ground truth (it is not from the plant simulator), so there is no trace to export"
        );
    }
    let mut cmd: BTreeMap<u64, &ActuatorCommand> = BTreeMap::new();
    for c in &r.command {
        cmd.insert(c.cycle, c);
    }
    let joints = r.truth[0].joint_count.clamp(1, MAX_JOINTS as u32) as usize;
    let rows = r
        .truth
        .iter()
        .flat_map(|g| (0..joints).map(move |j| (g, j)))
        .map(|(g, i)| {
            let j = &g.joints[i];
            let c = cmd.get(&g.cycle);
            backdrive_plant_sim::TraceRow {
                t: g.time,
                theta_m: j.theta_m,
                theta_l: j.theta_l,
                omega_m: j.omega_m,
                omega_l: j.omega_l,
                dtheta: j.theta_m - j.theta_l,
                torque_ref: c.map_or(f64::NAN, |c| c.torque_ref[i]),
                torque_motor: j.torque_motor,
                shaft_torque: j.shaft_torque,
                d_l: j.d_l,
                omega_model: j.omega_model,
                d_hat: c.map_or(f64::NAN, |c| c.diag[i][backdrive_core::sample::DIAG_D_HAT]),
                omega_l_ref: c.map_or(f64::NAN, |c| {
                    c.diag[i][backdrive_core::sample::DIAG_OMEGA_L_REF]
                }),
            }
        })
        .collect();
    Ok((joints, rows))
}

#[cfg(test)]
mod tests {
    use super::{Recording, gaps};
    use std::collections::BTreeMap;

    #[test]
    fn errors_of_the_embedded_config_name_the_recording() {
        let with_config = |config: Option<&str>| Recording {
            path: "runs/r1.mcap".into(),
            metadata: BTreeMap::from([(
                "backdrive".to_string(),
                config
                    .map(|c| BTreeMap::from([("config".to_string(), c.to_string())]))
                    .unwrap_or_default(),
            )]),
            ..Recording::default()
        };
        let bad =
            "(rate_hz: -1.0, mode: Lockstep, duration_s: 1.0, controller: (plugin: \"none\"))";
        let e = with_config(Some(bad)).experiment().unwrap_err().to_string();
        assert!(
            e.contains("runs/r1.mcap (recorded config)") && e.contains("rate_hz"),
            "{e}"
        );
        let e = with_config(None).experiment().unwrap_err().to_string();
        assert!(
            e.starts_with("runs/r1.mcap:") && e.contains("config"),
            "{e}"
        );
    }

    #[test]
    fn gaps_gives_the_range_and_the_missing_cycles() {
        assert_eq!(gaps([2u64, 3, 6, 7, 9].into_iter()), (Some((2, 9)), 3));
        assert_eq!(gaps([5u64].into_iter()), (Some((5, 5)), 0));
        assert_eq!(gaps(std::iter::empty()), (None, 0));
    }

    #[test]
    fn a_file_that_is_not_mcap_is_refused_by_name() {
        let p = tempfile::Builder::new()
            .suffix(".txt")
            .tempfile()
            .unwrap()
            .into_temp_path();
        std::fs::write(&p, "hello, world").unwrap();
        let e = super::Recording::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("is not an MCAP file") && e.contains(&*p.to_string_lossy()),
            "{e}"
        );
    }
}
