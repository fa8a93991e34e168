//! `backdrive-bench-static`: the measurement behind `backdrive bench`'s `plugin_overhead_ns`.
//!
//! Each shipped controller is stepped through the plug-in ABI (its `.so` loaded by core's
//! loader: one indirect call with the plug-in's panic guard per step) and, in the same process,
//! linked statically (its crate as an rlib, `Controller::process` called directly with the
//! same step context), in interleaved batches over the same samples. It prints, as one JSON
//! object, the mean ns per step of every batch of both; `backdrive bench` turns them into
//! distributions. A separate binary because the five controller crates each export the
//! plug-in entry symbol (see `build.rs`): only this executable links them all.
//!
//! Usage: `backdrive-bench-static --batches <n> [--plugin-dir <dir>]...`
//!
//! May depend on `backdrive-core` (loader, ABI types) and the shipped plug-in crates.

use anyhow::{Context, bail};
use backdrive_core::abi::{Controller, CreateInfo, StepContext};
use backdrive_core::clock::now_ns;
use backdrive_core::config::Experiment;
use backdrive_core::loader::{Plugin, resolve};
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use std::hint::black_box;
use std::path::PathBuf;

/// The shipped controllers and the experiment each one's parameters come from.
const CONTROLLERS: [(&str, &str); 5] = [
    ("none", include_str!("../../../configs/paper/none.ron")),
    (
        "pd_torsional",
        include_str!("../../../configs/paper/proposed.ron"),
    ),
    (
        "impedance_dob",
        include_str!("../../../configs/paper/conv1.ron"),
    ),
    (
        "impedance_force",
        include_str!("../../../configs/paper/conv2.ron"),
    ),
    (
        "damper",
        include_str!("../../../configs/examples/damper.ron"),
    ),
];

/// Steps per timed batch.
const BATCH: usize = 1000;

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
    dirs: &[PathBuf],
    params: &str,
    info: &CreateInfo,
    batches: usize,
) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
    let path = resolve(C::NAME, dirs)?;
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
    Ok((va, vb))
}

/// One controller's batches, by name.
fn measure(
    name: &str,
    config: &str,
    dirs: &[PathBuf],
    batches: usize,
) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
    let exp = Experiment::from_ron_str(config, name)?;
    let params = exp.controller_params_json();
    let info = CreateInfo {
        period_s: exp.period_s(),
        joint_count: 1,
        reserved: 0,
    };
    let (p, i, n) = (&params, &info, batches);
    match name {
        "none" => interleaved::<none::NoControl>(dirs, p, i, n),
        "pd_torsional" => interleaved::<pd_torsional::PdTorsional>(dirs, p, i, n),
        "impedance_dob" => interleaved::<impedance_dob::ImpedanceDob>(dirs, p, i, n),
        "impedance_force" => interleaved::<impedance_force::ImpedanceForce>(dirs, p, i, n),
        "damper" => interleaved::<damper::Damper>(dirs, p, i, n),
        _ => bail!("no statically linked controller `{name}`"),
    }
}

/// The value of `--batches`; the error names the option and the rejected value.
fn parse_batches(v: &str) -> anyhow::Result<usize> {
    v.parse()
        .with_context(|| format!("--batches `{v}`: expected a whole number of batches"))
}

fn run() -> anyhow::Result<()> {
    let (mut batches, mut dirs) = (400usize, Vec::new());
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--batches" => batches = parse_batches(&value()?)?,
            "--plugin-dir" => dirs.push(PathBuf::from(value()?)),
            _ => bail!("unknown argument `{a}` (usage: --batches <n> [--plugin-dir <dir>]...)"),
        }
    }
    let mut rows = Vec::new();
    for (name, config) in CONTROLLERS {
        let (abi, stat) = measure(name, config, &dirs, batches)?;
        rows.push(serde_json::json!({ "plugin": name, "abi_ns": abi, "static_ns": stat }));
    }
    println!("{}", serde_json::json!({ "batch": BATCH, "rows": rows }));
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::parse_batches;

    #[test]
    fn batches_are_a_whole_number_and_a_bad_value_is_named() {
        assert_eq!(parse_batches("400").unwrap(), 400);
        for bad in ["many", "-3", "1.5", ""] {
            let err = format!("{:#}", parse_batches(bad).unwrap_err());
            assert!(err.starts_with(&format!("--batches `{bad}`:")), "{err}");
        }
    }
}
