//! Figure 1, `loop_vs_transport`: for each wait strategy, the full lockstep loop (the
//! [`super::loop_driver`] and the `none` plug-in; its sample-to-sample cycle time at the
//! scheduler) against the raw iceoryx2 ping-pong of [`super::raw`] (its round trip), measured
//! back to back. Goal: `ratio_p50` ≤ 1.3.

use super::dist::{Dist, Goal, Ratios};
use super::{Ctx, loop_driver, raw};
use backdrive_core::config::WaitStrategy;
use serde::Serialize;

/// One wait strategy's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The wait strategy (as in the config's `wait`).
    pub wait: String,
    /// Raw iceoryx2 round trip [µs].
    pub raw_us: Dist,
    /// The loop's cycle time, sample to sample [µs].
    pub loop_us: Dist,
    /// Loop over raw, per quantile.
    #[serde(flatten)]
    pub ratios: Ratios,
    /// `ratio_p50 <= 1.3`.
    pub goal: Goal,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Round trips / cycles per measurement (fewer with event wake-ups, ≈ 75 µs each here).
    pub cycles: u64,
    /// Payloads: `SensorSample` / `ActuatorCommand` [bytes].
    pub payload_bytes: (usize, usize),
    /// The driver of the loop runs.
    pub driver: &'static str,
    /// One row per wait strategy.
    pub rows: Vec<Row>,
}

fn strategies() -> [WaitStrategy; 3] {
    [
        WaitStrategy::Spin,
        WaitStrategy::SpinThenWait { spin_us: 20 },
        WaitStrategy::Event,
    ]
}

/// The strategy as `spin`, `spin-then-wait 20us` or `event`.
fn label(w: WaitStrategy) -> String {
    match w {
        WaitStrategy::Spin => "spin".into(),
        WaitStrategy::SpinThenWait { spin_us } => format!("spin-then-wait {spin_us}us"),
        WaitStrategy::Event => "event".into(),
    }
}

/// Measures every wait strategy: raw first, then the loop, one after the other.
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let cycles = ctx.pick(20_000u64, 100_000);
    let mut rows = Vec::new();
    for w in strategies() {
        let n = if matches!(w, WaitStrategy::Event) {
            cycles / 10
        } else {
            cycles
        };
        let inst = format!("bench{}-raw{}", std::process::id(), rows.len());
        let raw_us = Dist::from_summary(&raw::ping_pong(&inst, w, n)?, 1.0);
        let mut exp = ctx.experiment(&[
            "controller.plugin=none".into(),
            "controller.params=()".into(),
            "mode=Lockstep".into(),
            format!("duration_s={}", n as f64 / ctx.base.rate_hz),
        ])?;
        exp.wait = w;
        let r = ctx.launch(&exp, loop_driver().0)?;
        let loop_us = Dist::from_summary(&r.scheduler.cycle_time, 1.0);
        let ratios = Ratios::of(&loop_us, &raw_us);
        rows.push(Row {
            wait: label(w),
            goal: Goal::at_most("ratio_p50", ratios.ratio_p50, 1.3),
            raw_us,
            loop_us,
            ratios,
        });
    }
    Ok(Figure {
        cycles,
        payload_bytes: (
            std::mem::size_of::<backdrive_core::sample::SensorSample>(),
            std::mem::size_of::<backdrive_core::sample::ActuatorCommand>(),
        ),
        driver: loop_driver().1,
        rows,
    })
}
