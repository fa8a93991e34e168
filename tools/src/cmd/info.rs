//! `backdrive info`: what a recording holds, how complete it is, and its embedded config.
//!
//! A finalised recording is answered from its summary section ([`Facts::from_summary`]),
//! without reading a message; `--verify`, a file without a summary (truncated, still being
//! written) and recordings of older versions are read in full, every chunk's CRC checked.

use crate::recording::summary::Facts;
use crate::recording::{Kind, Recording};
use backdrive_core::config::Experiment;
use std::path::Path;

/// The facts of `path`: from its summary unless `verify` or it has none.
pub fn facts(path: &Path, verify: bool) -> anyhow::Result<(Facts, &'static str)> {
    if !verify && let Some(f) = Facts::from_summary(path)? {
        return Ok((f, "summary"));
    }
    Ok((Facts::of_recording(&Recording::read(path)?), "full read"))
}

/// A metadata value as JSON: a number when it is one (counts, cycles), else the text.
fn value(s: &str) -> serde_json::Value {
    s.parse::<u64>()
        .map(serde_json::Value::from)
        .or_else(|_| s.parse::<f64>().map(serde_json::Value::from))
        .unwrap_or_else(|_| s.into())
}

/// `info`'s JSON object for `path`.
pub fn to_json(path: &Path, f: &Facts, read: &str) -> serde_json::Value {
    let [sensor, command, truth, stats] = f.cycles;
    let backdrive = f.metadata.get("backdrive");
    let config = backdrive.and_then(|m| m.get("config")).cloned();
    let exp = config
        .as_deref()
        .and_then(|c| Experiment::from_ron_str(c, "<recorded config>").ok());
    // Neither samples a driver withheld on purpose (`inject.drop_sample_every`) nor cycles the
    // loop skipped itself (real time, stale samples) are recorder losses.
    let withheld = match (exp, sensor.0) {
        (Some(e), Some((a, b))) => e.inject.dropped_between(a, b, e.cycles()),
        _ => 0,
    };
    let lost = sensor.1.saturating_sub(withheld)
        + truth.1
        + command.1.saturating_sub(f.loop_skipped)
        + stats.1.saturating_sub(f.loop_skipped);
    let recorder = f.metadata.get("backdrive.recording").map(|m| {
        m.iter()
            .map(|(k, v)| (k.clone(), value(v)))
            .collect::<serde_json::Map<_, _>>()
    });
    serde_json::json!({
        "file": path,
        "read_from": read,
        "finalized": f.finalized,
        "error": f.error,
        "version": backdrive.and_then(|m| m.get("version")),
        "instance": backdrive.and_then(|m| m.get("instance")),
        "channels": f.counts,
        "topics": f.topics,
        "duration_s": f.duration_s,
        "command_cycles": command.0,
        "command_gaps": command.1,
        "sensor_cycles": sensor.0,
        "sensor_gaps": sensor.1,
        "events": f.events,
        "signals": f.signals,
        "loop_skipped_cycles": f.loop_skipped,
        "recorder_lost_messages": lost,
        "recorder": recorder,
        "config": config,
    })
}

/// Runs `backdrive info`; returns 3 if the file is truncated or damaged, else 0.
pub fn info(path: &Path, json: bool, verify: bool) -> anyhow::Result<i32> {
    let (f, read) = facts(path, verify)?;
    let v = to_json(path, &f, read);
    if json {
        println!("{v}");
    } else {
        print_text(path, &f, &v);
    }
    Ok(if f.error.is_some() { 3 } else { 0 })
}

fn print_text(path: &Path, f: &Facts, v: &serde_json::Value) {
    println!("{}", path.display());
    match &f.error {
        None if f.finalized => println!(
            "  state      complete (finalised; read from the {})",
            v["read_from"].as_str().unwrap_or("?")
        ),
        None => println!("  state      not finalised, but every chunk read"),
        Some(e) => {
            println!("  state      TRUNCATED or damaged, read up to the last complete chunk: {e}")
        }
    }
    println!("  version    {}", v["version"].as_str().unwrap_or("?"));
    for (name, n) in &f.counts {
        println!("  channel    {:<22} {n} messages", f.topic_of(name));
    }
    println!("  duration   {:.4} s of plant time", f.duration_s);
    if let Some((a, b)) = f.cycles[Kind::Command as usize].0 {
        println!(
            "  cycles     {a}..={b}, {} missing commands, {} missing samples",
            f.cycles[Kind::Command as usize].1,
            f.cycles[Kind::Sensor as usize].1
        );
    }
    println!(
        "  gaps       recorder lost {} messages; the loop skipped {} cycles itself",
        v["recorder_lost_messages"], f.loop_skipped
    );
    println!("  events     {}", f.events);
    if !f.signals.is_empty() {
        let named: Vec<String> = f
            .signals
            .iter()
            .map(|s| format!("{} [{}] (task {})", s.name, s.unit, s.task))
            .collect();
        println!(
            "  signals    on {}: {}",
            crate::recording::signals::TOPIC,
            named.join(", ")
        );
    }
    if let Some(c) = v["config"].as_str() {
        let indented: Vec<String> = c.lines().map(|l| format!("    {l}")).collect();
        println!("  config\n{}", indented.join("\n"));
    }
}
