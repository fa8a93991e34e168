//! Figure 1, `loop_vs_transport`: for each wait strategy, the full lockstep loop (the
//! [`super::loop_driver`] and the `none` plug-in; its sample-to-sample cycle time at the
//! scheduler) against the raw iceoryx2 ping-pong of [`super::raw`] (its round trip),
//! interleaved: [`SLICES`] runs of each, rotating which goes first, pooled exactly (the
//! scheduler reports its cycle-time histogram's counts). Goal: `ratio_p50` ≤ 1.3, against the
//! ping-pong on iceoryx2's default service settings. A second ping-pong on the loop's
//! settings ([`raw::Qos::Loop`]: services that take the recorder's deep subscriber queues)
//! runs in the same rotation: how much of the gap is those settings and how much the loop's
//! own work.

use super::dist::{Dist, Goal, Ratios};
use super::{Ctx, loop_driver, raw};
use anyhow::Context as _;
use backdrive_core::config::WaitStrategy;
use backdrive_core::stats::Histogram;
use serde::Serialize;

/// Runs of each side per row. Measured one after the other (b6, b7: spin 1.20 then 1.31),
/// the sides met different moments of this VM; rotating, all see the same ones.
pub const SLICES: u64 = 6;

/// One wait strategy's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The wait strategy (as in the config's `wait`).
    pub wait: String,
    /// Raw iceoryx2 round trip [µs], iceoryx2's default service settings.
    pub raw_us: Dist,
    /// Raw iceoryx2 round trip [µs] on the loop's service settings.
    pub raw_loop_qos_us: Dist,
    /// The loop's cycle time, sample to sample [µs].
    pub loop_us: Dist,
    /// Loop over raw (default settings), per quantile.
    #[serde(flatten)]
    pub ratios: Ratios,
    /// Raw on the loop's settings over raw on the defaults, p50: what the settings cost.
    pub ratio_p50_qos: f64,
    /// Loop over raw on the loop's settings, p50: what the loop's own work costs.
    pub ratio_p50_same_qos: f64,
    /// `ratio_p50 <= 1.3`.
    pub goal: Goal,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Cycles per row and side (a tenth with event wake-ups, ≈ 75 µs each here), run as
    /// [`SLICES`] runs of `cycles / SLICES`; each run times one round trip fewer (the raw
    /// side's handshake), two for the loop (its handshake and the set-up after it).
    pub cycles: u64,
    /// Runs of each side per row, the order rotating among the three sides.
    pub slices: u64,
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

/// Measures every wait strategy, the raw ping-pong and the loop interleaved.
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let cycles = ctx.pick(20_000u64, 100_000);
    let mut rows = Vec::new();
    for w in strategies() {
        let n = if matches!(w, WaitStrategy::Event) {
            cycles / 10
        } else {
            cycles
        };
        let [raw_h, raw_q, loop_h] = interleaved(ctx, w, n / SLICES, rows.len())?;
        let dist = |h: &Histogram| Dist::from_summary(&h.summary(), 1.0);
        let (raw_us, raw_loop_qos_us, loop_us) = (dist(&raw_h), dist(&raw_q), dist(&loop_h));
        let ratios = Ratios::of(&loop_us, &raw_us);
        rows.push(Row {
            wait: label(w),
            goal: Goal::at_most("ratio_p50", ratios.ratio_p50, 1.3),
            ratio_p50_qos: super::dist::ratio(raw_loop_qos_us.p50, raw_us.p50),
            ratio_p50_same_qos: super::dist::ratio(loop_us.p50, raw_loop_qos_us.p50),
            raw_us,
            raw_loop_qos_us,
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
        slices: SLICES,
        driver: loop_driver().1,
        rows,
    })
}

/// One side of a row.
#[derive(Clone, Copy)]
enum Side {
    Raw(raw::Qos),
    Loop,
}

/// [`SLICES`] runs of `n` cycles of each side (raw on the default settings, raw on the loop's,
/// the loop), rotating which goes first: their round trips and the loop's cycle times, pooled
/// in that order.
fn interleaved(ctx: &Ctx, w: WaitStrategy, n: u64, row: usize) -> anyhow::Result<[Histogram; 3]> {
    let mut exp = ctx.experiment(&[
        "controller.plugin=none".into(),
        "controller.params=()".into(),
        "mode=Lockstep".into(),
        format!("duration_s={}", n as f64 / ctx.base.rate_hz),
    ])?;
    exp.wait = w;
    let sides = [
        Side::Raw(raw::Qos::Default),
        Side::Raw(raw::Qos::Loop),
        Side::Loop,
    ];
    let mut pooled = [Histogram::new(), Histogram::new(), Histogram::new()];
    for i in 0..SLICES as usize {
        for j in 0..sides.len() {
            let at = (i + j) % sides.len();
            let run = || format!("figure 1, {}, run {} of {}", label(w), i + 1, SLICES);
            let counts = match sides[at] {
                Side::Raw(qos) => {
                    let inst = format!("bench{}-raw{row}-{i}-{at}", std::process::id());
                    let h = raw::ping_pong(&inst, w, n, qos);
                    h.with_context(|| format!("{}: the raw ping-pong ({qos:?})", run()))?
                        .counts()
                }
                Side::Loop => {
                    let r = ctx.launch(&exp, loop_driver().0);
                    let r = r.with_context(|| format!("{}: the loop", run()))?;
                    let counts = r.scheduler.cycle_time_counts;
                    counts.with_context(|| {
                        format!("{}: the scheduler reported no cycle-time counts", run())
                    })?
                }
            };
            pooled[at]
                .merge(&counts)
                .with_context(|| format!("{}: pooling its round trips", run()))?;
        }
    }
    Ok(pooled)
}
