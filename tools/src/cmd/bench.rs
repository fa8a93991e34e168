//! `backdrive bench`: the loop's cost measured against the bare transport, side by side.
//!
//! For each wait strategy it measures, in one run on one machine:
//! 1. a ping-pong of the bench's own payloads ([`SensorSample`] out, [`ActuatorCommand`] back)
//!    between this process and a second `backdrive bench-pong` process, over the same
//!    iceoryx2 services and QoS the bench uses, with no plant and no controller;
//! 2. the full lockstep loop (plant simulator + scheduler + `none` plug-in), whose
//!    sample-to-sample cycle time is the same round trip plus plant integration and the
//!    controller call.
//!
//! The ratio of the medians is the middleware's overhead over the transport. Numbers are
//! printed, never asserted: the machine is shared.

use crate::launch::{LaunchOptions, exe_dir, launch};
use anyhow::{Context, bail};
use backdrive_core::clock::now_ns;
use backdrive_core::config::{Experiment, WaitStrategy, plugin_search_dirs};
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_core::stats::{Histogram, LatencySummary};
use backdrive_core::transport::{Inbox, Names, Outbox, Received, node};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn strategies() -> [(&'static str, WaitStrategy); 3] {
    [
        ("spin", WaitStrategy::Spin),
        (
            "spin-then-wait 20us",
            WaitStrategy::SpinThenWait { spin_us: 20 },
        ),
        ("event", WaitStrategy::Event),
    ]
}

fn strategy_arg(w: WaitStrategy) -> String {
    serde_json::to_string(&w).expect("serialisable")
}

/// The echo side of the ping-pong (`backdrive bench-pong`).
pub fn pong(instance: &str, wait_json: &str, count: u64) -> anyhow::Result<()> {
    let wait: WaitStrategy = serde_json::from_str(wait_json).context("--wait")?;
    let names = Names::new(instance);
    let node = node(&format!("backdrive-bench-pong-{instance}"))?;
    let inbox: Inbox<SensorSample> = Inbox::new(
        &node,
        &names.service("ping"),
        &names.service("ping_ready"),
        wait,
    )?;
    let outbox: Outbox<ActuatorCommand> = Outbox::new(
        &node,
        &names.service("pong"),
        &names.service("pong_ready"),
        wait,
    )?;
    let mut next = 0u64;
    while next < count {
        match inbox.wait_for(Duration::from_secs(30), |s| s.cycle >= next) {
            Received::Message(s) => {
                next = s.cycle + 1;
                outbox.publish(ActuatorCommand::answering(&s))?;
            }
            Received::Timeout => bail!("bench-pong: no ping within 30 s"),
            Received::Interrupted => break,
        }
    }
    Ok(())
}

fn ping_pong(instance: &str, wait: WaitStrategy, count: u64) -> anyhow::Result<LatencySummary> {
    let names = Names::new(instance);
    let node = node(&format!("backdrive-bench-ping-{instance}"))?;
    let outbox: Outbox<SensorSample> = Outbox::new(
        &node,
        &names.service("ping"),
        &names.service("ping_ready"),
        wait,
    )?;
    let inbox: Inbox<ActuatorCommand> = Inbox::new(
        &node,
        &names.service("pong"),
        &names.service("pong_ready"),
        wait,
    )?;
    let mut child = Command::new(exe_dir()?.join("backdrive"))
        .args(["bench-pong", "--instance", instance, "--wait"])
        .arg(strategy_arg(wait))
        .arg("--count")
        .arg(count.to_string())
        .stdin(Stdio::null())
        .spawn()
        .context("cannot start bench-pong")?;
    let result = (|| {
        // Warm-up and connection: repeat ping 0 until the echo process answers it.
        let mut s = SensorSample::default();
        loop {
            outbox.publish(s)?;
            match inbox.wait_for(Duration::from_millis(20), |c| c.cycle == 0) {
                Received::Message(_) => break,
                Received::Interrupted => bail!("interrupted"),
                Received::Timeout => {}
            }
            if let Ok(Some(st)) = child.try_wait() {
                bail!("bench-pong exited early: {st}");
            }
        }
        let mut h = Histogram::new();
        for k in 1..count {
            s.cycle = k;
            let t0 = now_ns();
            outbox.publish(s)?;
            match inbox.wait_for(Duration::from_secs(30), |c| c.cycle == k) {
                Received::Message(_) => h.record(now_ns() - t0),
                Received::Timeout => bail!("no pong for ping {k} within 30 s"),
                Received::Interrupted => bail!("interrupted"),
            }
        }
        Ok(h.summary())
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

/// Runs the benchmark and prints the table.
pub fn run(cycles: u64, scenario: &std::path::Path) -> anyhow::Result<()> {
    let base = Experiment::load(scenario)?;
    let dirs = plugin_search_dirs(&base, scenario.parent());
    let stop = AtomicBool::new(false);
    println!(
        "backdrive bench: {cycles} round trips per row, payloads SensorSample ({} B) / ActuatorCommand ({} B)",
        std::mem::size_of::<SensorSample>(),
        std::mem::size_of::<ActuatorCommand>()
    );
    println!(
        "{:<22} {:>12} {:>12} {:>12} {:>12} {:>12} {:>8}",
        "wait strategy",
        "raw p50 µs",
        "raw p99 µs",
        "loop p50 µs",
        "loop p99 µs",
        "loop max µs",
        "ratio"
    );
    for (label, w) in strategies() {
        let inst = format!("bench{}", std::process::id());
        let raw = ping_pong(&format!("{inst}-raw"), w, cycles)?;
        let mut exp = base.with_overrides(&[
            "controller.plugin=none".parse()?,
            "controller.params=()".parse()?,
            "mode=Lockstep".parse()?,
            format!("duration_s={}", cycles as f64 / base.rate_hz).parse()?,
        ])?;
        exp.wait = w;
        let r = launch(
            &exp,
            &format!("{inst}-loop"),
            &LaunchOptions {
                plugin_dirs: dirs.clone(),
                ..Default::default()
            },
            &stop,
        )?;
        let lp = &r.scheduler.cycle_time;
        println!(
            "{:<22} {:>12.1} {:>12.1} {:>12.1} {:>12.1} {:>12.1} {:>8.2}",
            label,
            raw.p50_us,
            raw.p99_us,
            lp.p50_us,
            lp.p99_us,
            lp.max_us,
            lp.p50_us / raw.p50_us.max(1e-3)
        );
    }
    // Wall time of the scenario as configured (default wait strategy).
    let mut walls = Vec::new();
    for i in 0..3 {
        let r = launch(
            &base,
            &format!("bench{}-wall{i}", std::process::id()),
            &LaunchOptions {
                plugin_dirs: dirs.clone(),
                ..Default::default()
            },
            &stop,
        )?;
        walls.push((r.scheduler.wall_s, r.wall_s));
    }
    println!(
        "scenario {} ({} cycles at {} Hz): loop wall time {} s; whole run incl. process start {} s",
        scenario.display(),
        base.cycles(),
        base.rate_hz,
        walls
            .iter()
            .map(|w| format!("{:.3}", w.0))
            .collect::<Vec<_>>()
            .join(" / "),
        walls
            .iter()
            .map(|w| format!("{:.3}", w.1))
            .collect::<Vec<_>>()
            .join(" / "),
    );
    Ok(())
}
