//! The graph-signals channel of a recording, `/backdrive/signals`: one `cdr` message per
//! cycle with the values of a controller graph's named signals (an observer's d̂_L, an outer
//! loop's ω_L*, …), present only in recordings of a graph that publishes some
//! ([`backdrive_core::scheduler::signals_out`]).
//!
//! Its `ros2msg` schema is made for the recording: `uint64 cycle`, `uint32 joint_count`,
//! `uint32 count`, then one `float64[MAX_JOINTS]` field per signal, named after it, with its
//! unit and task in a comment. The channel's metadata `signals` holds the same layout as JSON
//! (`[{"name","unit","task"}]`), and so does `signals.layout` of the `backdrive.recording`
//! metadata at a clean end (what `info` reads). The CDR body is the message's in-memory bytes
//! up to its last used signal.

use super::schema::CDR_LE;
use anyhow::{Context, bail};
use backdrive_core::sample::MAX_JOINTS;
use backdrive_core::scheduler::signals_out::{SignalInfo, SignalsSample};
use std::io::Write;
use std::path::Path;

/// The topic.
pub const TOPIC: &str = "/backdrive/signals";
/// Short name (in `info` and metadata keys).
pub const NAME: &str = "signals";
/// The `ros2msg` schema name.
pub const SCHEMA: &str = "backdrive_msgs/msg/Signals";
/// Channel metadata key (and, prefixed `signals.`, recording metadata key) of the layout.
pub const LAYOUT_KEY: &str = "signals";
/// Bytes before the values: cycle, joint_count, count.
const HEAD: usize = 16;

/// One recorded cycle of signals.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalsRow {
    /// The cycle (that of its command).
    pub cycle: u64,
    /// Joints of the bench.
    pub joint_count: u32,
    /// Per signal of the layout, per joint.
    pub values: Vec<[f64; MAX_JOINTS]>,
}

/// A signal name as a `ros2msg` field name (lower case letters, digits and single
/// underscores, starting with a letter).
fn field_name(name: &str) -> String {
    let mut f = String::new();
    for c in name.chars() {
        let c = if c.is_ascii_alphanumeric() {
            c.to_ascii_lowercase()
        } else {
            '_'
        };
        if !(c == '_' && (f.is_empty() || f.ends_with('_'))) {
            f.push(c);
        }
    }
    let f = f.trim_end_matches('_').to_string();
    match f.chars().next() {
        Some(c) if c.is_ascii_alphabetic() => f,
        _ => format!("s_{f}"),
    }
}

/// The `ros2msg` schema of `layout`.
pub fn schema_text(layout: &[SignalInfo]) -> String {
    let mut s = String::from(
        "# Named signals of a controller graph, one field per signal, per joint.\nuint64 cycle\nuint32 joint_count\nuint32 count\n",
    );
    for i in layout {
        s.push_str(&format!(
            "float64[{MAX_JOINTS}] {} # {} [{}] from task {}\n",
            field_name(&i.name),
            i.name,
            i.unit,
            i.task
        ));
    }
    s
}

/// Appends the CDR message of `m` (its used signals only) to `b`.
pub fn encode(m: &SignalsSample, b: &mut Vec<u8>) {
    let n = (m.count as usize).min(m.values.len());
    b.extend_from_slice(&CDR_LE);
    b.extend_from_slice(&m.cycle.to_le_bytes());
    b.extend_from_slice(&m.joint_count.to_le_bytes());
    b.extend_from_slice(&m.count.to_le_bytes());
    for v in &m.values[..n] {
        for x in v {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
}

/// Decodes one message of a channel whose layout has `signals` signals.
pub fn decode(d: &[u8], signals: usize) -> Result<SignalsRow, String> {
    if d.len() < 4 || d[..4] != CDR_LE {
        return Err("not little-endian CDR".into());
    }
    let d = &d[4..];
    let want = HEAD + signals * MAX_JOINTS * 8;
    if d.len() != want {
        return Err(format!(
            "{} bytes for {signals} signals, expected {want}",
            d.len()
        ));
    }
    let u64_at = |o: usize| u64::from_le_bytes(d[o..o + 8].try_into().expect("8 bytes"));
    let u32_at = |o: usize| u32::from_le_bytes(d[o..o + 4].try_into().expect("4 bytes"));
    let values = (0..signals)
        .map(|i| std::array::from_fn(|j| f64::from_bits(u64_at(HEAD + (i * MAX_JOINTS + j) * 8))))
        .collect();
    Ok(SignalsRow {
        cycle: u64_at(0),
        joint_count: u32_at(8),
        values,
    })
}

/// The layout in a channel's metadata (JSON under [`LAYOUT_KEY`]).
pub fn layout_of(metadata: &std::collections::BTreeMap<String, String>) -> Vec<SignalInfo> {
    metadata
        .get(LAYOUT_KEY)
        .and_then(|t| serde_json::from_str(t).ok())
        .unwrap_or_default()
}

/// Writes the signals CSV: `cycle,t`, then one column per signal named after it, for
/// `joints` joints (joint j's columns suffixed `_j`, joint 0's unsuffixed, as in the trace).
/// `t` is cycle × `period_s`.
pub fn write_csv(
    path: &Path,
    layout: &[SignalInfo],
    rows: &[SignalsRow],
    joints: usize,
    period_s: f64,
) -> anyhow::Result<()> {
    if layout.is_empty() {
        bail!(
            "the recording has no `{TOPIC}` channel: only a controller graph with named signals records them"
        );
    }
    let f =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    let mut head = vec!["cycle".to_string(), "t".to_string()];
    for j in 0..joints {
        for s in layout {
            head.push(if j == 0 {
                s.name.clone()
            } else {
                format!("{}_{j}", s.name)
            });
        }
    }
    writeln!(w, "{}", head.join(","))?;
    for r in rows {
        let mut line = format!("{},{}", r.cycle, r.cycle as f64 * period_s);
        for j in 0..joints {
            for v in &r.values {
                line.push_str(&format!(",{}", v[j]));
            }
        }
        writeln!(w, "{line}")?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(name: &str, unit: &str) -> SignalInfo {
        SignalInfo {
            name: name.into(),
            unit: unit.into(),
            task: "t".into(),
        }
    }

    #[test]
    fn a_message_round_trips_with_its_used_signals_only() {
        let mut m = SignalsSample {
            cycle: 9,
            joint_count: 2,
            count: 2,
            ..Default::default()
        };
        m.values[0] = [1.5, -2.0, 0.0, 0.0];
        m.values[1] = [f64::MIN_POSITIVE, 3.0, 0.0, 0.0];
        m.values[2] = [7.0; MAX_JOINTS]; // unused: not in the message
        let mut b = Vec::new();
        encode(&m, &mut b);
        assert_eq!(b.len(), 4 + HEAD + 2 * MAX_JOINTS * 8);
        let r = decode(&b, 2).unwrap();
        assert_eq!((r.cycle, r.joint_count), (9, 2));
        assert_eq!(r.values, vec![m.values[0], m.values[1]]);
        assert!(decode(&b, 3).unwrap_err().contains("expected"));
    }

    #[test]
    fn the_schema_names_each_signal_with_its_unit() {
        let s = schema_text(&[info("d_hat_l", "N*m"), info("ω-ref 2", "rad/s")]);
        assert!(
            s.contains("float64[4] d_hat_l # d_hat_l [N*m] from task t\n"),
            "{s}"
        );
        assert!(s.contains("float64[4] ref_2 # ω-ref 2 [rad/s]"), "{s}");
        assert_eq!(field_name("2x"), "s_2x");
        assert_eq!(field_name("A__b_"), "a_b");
    }
}
