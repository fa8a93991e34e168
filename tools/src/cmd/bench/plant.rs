//! Figure 4, `plant_ns_per_period`: what the simulator's integration costs per control period
//! (`Plant::set_command` + `Plant::advance`), in-process, at 10 kHz and 1 kHz, against the
//! period itself (the budget it shares with the loop).

use super::Ctx;
use super::dist::{Dist, ratio};
use backdrive_core::clock::now_ns;
use backdrive_plant_sim::SimConfig;
use backdrive_plant_sim::model::Plant;
use serde::Serialize;

/// One rate's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Integration substeps per period (what the plant reports).
    pub substeps: u32,
    /// Cost per period [ns], over batches of periods.
    pub ns: Dist,
    /// Median cost over the period: the share of the control period the plant takes.
    pub ratio_to_period: f64,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Periods per batch (one value of the distribution is a batch's mean).
    pub batch: u32,
    /// One row per rate.
    pub rows: Vec<Row>,
}

/// Integrates the scenario's plant under a varying command (so impacts happen).
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let sim = SimConfig::from_experiment(&ctx.base, "scenario")?;
    let batch = 100u32;
    let batches = ctx.pick(300, 3000);
    let mut rows = Vec::new();
    for rate_hz in [10_000.0, 1_000.0] {
        let period = 1.0 / rate_hz;
        let mut p = Plant::new(&sim.plant, &sim.disturbance, period);
        let mut v = Vec::with_capacity(batches);
        let mut k = 0u64;
        for _ in 0..batches {
            let t0 = now_ns();
            for _ in 0..batch {
                // A 20 Hz square command of ±0.05 Nm: crosses the backlash both ways.
                let u = if (k / (rate_hz as u64 / 40)).is_multiple_of(2) {
                    0.05
                } else {
                    -0.05
                };
                p.set_command(std::hint::black_box(u));
                p.advance();
                k += 1;
            }
            v.push((now_ns() - t0) as f64 / f64::from(batch));
        }
        std::hint::black_box(p.omega_l());
        let ns = Dist::from_values(&mut v);
        rows.push(Row {
            rate_hz,
            substeps: p.substeps(),
            ratio_to_period: ratio(ns.p50, period * 1e9),
            ns,
        });
    }
    Ok(Figure { batch, rows })
}
