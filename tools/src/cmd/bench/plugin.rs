//! Figure 3, `plugin_overhead_ns`: each shipped controller stepped through the plug-in ABI
//! (its `.so` loaded by core's loader, one indirect call with a panic guard per step) against
//! the same controller linked statically (its crate as an rlib, `Controller::process` called
//! directly), in interleaved batches over the same samples. Goal: ≤ 5 ns per step.

use super::Ctx;
use super::dist::{Dist, Goal, ratio};
use anyhow::Context;
use backdrive_core::abi::{Controller, CreateInfo, StepContext};
use backdrive_core::clock::now_ns;
use backdrive_core::config::Experiment;
use backdrive_core::loader::{Plugin, resolve};
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use serde::Serialize;
use std::hint::black_box;

/// The shipped controllers and the experiment each one's parameters come from.
const CONTROLLERS: [(&str, &str); 5] = [
    ("none", include_str!("../../../../configs/paper/none.ron")),
    ("pd_torsional", super::scenario::PROPOSED),
    (
        "impedance_dob",
        include_str!("../../../../configs/paper/conv1.ron"),
    ),
    (
        "impedance_force",
        include_str!("../../../../configs/paper/conv2.ron"),
    ),
    (
        "damper",
        include_str!("../../../../configs/examples/damper.ron"),
    ),
];

/// Steps per timed batch.
const BATCH: usize = 1000;

/// One controller's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Plug-in name.
    pub plugin: String,
    /// Through the ABI [ns per step], over batches.
    pub abi_ns: Dist,
    /// Linked statically [ns per step], over batches.
    pub static_ns: Dist,
    /// Median ABI step minus median static step [ns].
    pub overhead_ns: f64,
    /// Median ABI step over median static step.
    pub ratio_p50: f64,
    /// `overhead_ns <= 5`.
    pub goal: Goal,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Steps per batch (one value of a distribution is a batch's mean).
    pub batch: usize,
    /// One row per shipped controller.
    pub rows: Vec<Row>,
}

/// A slowly varying motion (both encoders and the force channel), so nothing is constant.
fn samples(period_s: f64) -> Vec<SensorSample> {
    (0..1024u64)
        .map(|k| {
            let t = k as f64 * period_s;
            let mut s = SensorSample {
                cycle: k,
                time: t,
                joint_count: 1,
                ..SensorSample::default()
            };
            let j = &mut s.joints[0];
            j.motor_angle = 0.004 * (60.0 * t).sin();
            j.load_angle = 0.004 * (60.0 * t - 0.3).sin();
            j.force = 0.02 * (25.0 * t).cos();
            s
        })
        .collect()
}

/// Mean ns per step of one batch of `step` over `samples` (cycles continue across batches).
#[inline(always)]
fn batch(
    samples: &mut [SensorSample],
    out: &mut ActuatorCommand,
    mut step: impl FnMut(&SensorSample, &mut ActuatorCommand),
) -> f64 {
    let n = samples.len();
    let t0 = now_ns();
    for i in 0..BATCH {
        let s = &mut samples[i % n];
        s.cycle += n as u64;
        step(black_box(s), out);
    }
    black_box(&out);
    (now_ns() - t0) as f64 / BATCH as f64
}

/// A statically linked controller, stepped as the ABI shim would: context from the cycles.
struct Static<C: Controller> {
    c: C,
    last: Option<u64>,
    period_s: f64,
}

impl<C: Controller> Static<C> {
    fn new(params_json: &str, info: &CreateInfo) -> anyhow::Result<Self> {
        let p = C::parse_params(params_json).map_err(|e| anyhow::anyhow!("{}: {e}", C::NAME))?;
        let c = C::new(p, info).map_err(|e| anyhow::anyhow!("{}: {e}", C::NAME))?;
        Ok(Self {
            c,
            last: None,
            period_s: info.period_s,
        })
    }

    #[inline]
    fn step(&mut self, s: &SensorSample, out: &mut ActuatorCommand) {
        let ctx = StepContext::between(self.last, s.cycle, self.period_s);
        self.last = Some(s.cycle);
        let _ = self.c.process(&ctx, s, out);
    }
}

/// ABI and static batches of controller `C`, interleaved: (ABI, static) ns per step.
fn interleaved<C: Controller>(
    ctx: &Ctx,
    params: &str,
    info: &CreateInfo,
    batches: usize,
) -> anyhow::Result<(Dist, Dist)> {
    let path = resolve(C::NAME, &ctx.plugin_dirs)?;
    let plugin = Plugin::load(&path).with_context(|| format!("loading {}", path.display()))?;
    let mut abi = plugin.create(info, params)?;
    abi.start(&[], None)?;
    let mut stat = Static::<C>::new(params, info)?;
    let (mut a, mut b) = (samples(info.period_s), samples(info.period_s));
    let (mut oa, mut ob) = (ActuatorCommand::default(), ActuatorCommand::default());
    let (mut va, mut vb) = (Vec::new(), Vec::new());
    for _ in 0..batches {
        va.push(batch(&mut a, &mut oa, |s, o| {
            let _ = abi.step(s, o);
        }));
        vb.push(batch(&mut b, &mut ob, |s, o| stat.step(s, o)));
    }
    Ok((Dist::from_values(&mut va), Dist::from_values(&mut vb)))
}

/// Measures every shipped controller.
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let batches = ctx.pick(400, 4000);
    let mut rows = Vec::new();
    for (name, config) in CONTROLLERS {
        let exp = Experiment::from_ron_str(config, name)?;
        let params = exp.controller_params_json();
        let info = CreateInfo {
            period_s: exp.period_s(),
            joint_count: 1,
            reserved: 0,
        };
        let (abi_ns, static_ns) = match name {
            "none" => interleaved::<none::NoControl>(ctx, &params, &info, batches)?,
            "pd_torsional" => {
                interleaved::<pd_torsional::PdTorsional>(ctx, &params, &info, batches)?
            }
            "impedance_dob" => {
                interleaved::<impedance_dob::ImpedanceDob>(ctx, &params, &info, batches)?
            }
            "impedance_force" => {
                interleaved::<impedance_force::ImpedanceForce>(ctx, &params, &info, batches)?
            }
            _ => interleaved::<damper::Damper>(ctx, &params, &info, batches)?,
        };
        let overhead_ns = abi_ns.p50 - static_ns.p50;
        rows.push(Row {
            plugin: name.to_string(),
            ratio_p50: ratio(abi_ns.p50, static_ns.p50),
            goal: Goal::at_most("overhead_ns", overhead_ns, 5.0),
            overhead_ns,
            abi_ns,
            static_ns,
        });
    }
    Ok(Figure { batch: BATCH, rows })
}
