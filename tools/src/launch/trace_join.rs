//! One trace for a run whose plant simulator was restarted: each plant process writes its own
//! file (its cycles from 0), and the launcher joins them into the run's `--trace` file in run
//! cycle order, so row k is run cycle k whatever happened.
//!
//! A plant's rows end where the next plant's cycle 0 begins; a killed plant loses the rows its
//! writer thread had not written yet (and possibly half a line), and those cycles are rows of
//! `NaN` (with their time), like the run's last row, which is sensed but never answered. The
//! time column of a restarted plant's rows is moved onto the run's clock.

use anyhow::Context;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Joins `parts` (each plant's trace file and the run cycle of its cycle 0, in order) into
/// `out`; returns how many rows were missing and filled with `NaN`.
pub(super) fn join_traces(
    out: &Path,
    parts: &[(PathBuf, u64)],
    period_s: f64,
) -> anyhow::Result<u64> {
    // A plant killed before it wrote anything has no file: all its rows are missing.
    let texts: Vec<String> = parts
        .iter()
        .map(|(f, _)| std::fs::read_to_string(f).unwrap_or_default())
        .collect();
    let header = texts
        .iter()
        .find_map(|t| t.lines().next().filter(|h| t.len() > h.len()))
        .context("no plant process wrote a trace header")?;
    let columns = header.split(',').count();
    let mut joined = format!("{header}\n");
    let mut missing = 0;
    for (i, (text, (_, offset))) in texts.iter().zip(parts).enumerate() {
        // Only complete lines: a killed writer may have left half of one.
        let complete = text.rfind('\n').map_or("", |n| &text[..n + 1]);
        let lines = complete.lines().skip(1);
        let end = parts.get(i + 1).map(|(_, next)| next - offset);
        let mut rows = 0u64;
        for line in lines.take(end.map_or(usize::MAX, |e| e as usize)) {
            push_row(&mut joined, line, *offset, rows, period_s);
            rows += 1;
        }
        if let Some(end) = end {
            for r in rows..end {
                let t = (offset + r) as f64 * period_s;
                joined.push_str(&t.to_string());
                joined.push_str(&",NaN".repeat(columns.saturating_sub(1)));
                joined.push('\n');
                missing += 1;
            }
        }
    }
    let tmp = out.with_extension("joining");
    let mut f = std::fs::File::create(&tmp)
        .with_context(|| format!("cannot write the trace {}", tmp.display()))?;
    f.write_all(joined.as_bytes())
        .and_then(|()| f.sync_all())
        .with_context(|| format!("cannot write the trace {}", tmp.display()))?;
    std::fs::rename(&tmp, out)
        .with_context(|| format!("cannot write the trace {}", out.display()))?;
    Ok(missing)
}

/// Appends row `r` of a plant whose cycle 0 is run cycle `offset`, its time on the run's clock.
fn push_row(joined: &mut String, line: &str, offset: u64, r: u64, period_s: f64) {
    if offset == 0 {
        joined.push_str(line);
    } else {
        let rest = line.split_once(',').map_or("", |(_, rest)| rest);
        let t = (offset + r) as f64 * period_s;
        joined.push_str(&t.to_string());
        joined.push(',');
        joined.push_str(rest);
    }
    joined.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_the_run_cycles_and_lost_ones_are_nan() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.csv");
        let b = dir.path().join("b.csv");
        // The first plant wrote cycles 0..2 and half of 3; the second started at run cycle 5.
        std::fs::write(&a, "t,x\n0,1\n0.5,2\n1,3\n1.5,").unwrap();
        std::fs::write(&b, "t,x\n0,7\n0.5,8\n").unwrap();
        let out = dir.path().join("out.csv");
        let parts = [(out.clone(), 0), (b, 5)];
        std::fs::copy(&a, &out).unwrap();
        let missing = join_traces(&out, &parts, 0.5).unwrap();
        assert_eq!(missing, 2);
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text, "t,x\n0,1\n0.5,2\n1,3\n1.5,NaN\n2,NaN\n2.5,7\n3,8\n");
    }
}
