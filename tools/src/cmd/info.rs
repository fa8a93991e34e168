//! `backdrive info`: what a recording holds, how complete it is, and its embedded config.

use crate::recording::{Recording, gaps};
use std::path::Path;

/// Runs `backdrive info`; returns 3 if the file is truncated or damaged, else 0.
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
    // Nor are samples a driver withheld on purpose (`inject.drop_sample_every`).
    let withheld = match (r.experiment(), srange) {
        (Ok(e), Some((a, b))) => e.inject.dropped_between(a, b, e.cycles()),
        _ => 0,
    };
    let lost = smissing.saturating_sub(withheld)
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
