//! In-process micro-benchmarks (criterion, `cargo bench -p backdrive-bench-static`):
//!
//! * `plugin_step/<name>/{abi,static}`: one controller step through the plug-in ABI (the
//!   `.so` loaded by core's loader) against the same controller crate linked statically;
//! * `cycle_logic/noop`: the scheduler's per-cycle logic ([`CycleLogic`]: change check,
//!   command set-up, step, fault checks, history) around a controller that does nothing.
//!
//! Build the workspace first (`cargo build --release --workspace`) so the plug-ins exist.

use backdrive_core::abi::{Controller, CreateInfo, StepContext};
use backdrive_core::loader::{Plugin, StepFault, plugin_file_name};
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_core::scheduler::{CycleLogic, Handoff, Step};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::PathBuf;

/// `target/<profile>`, where cargo puts the plug-ins (the bench runs from its `deps/`).
fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    exe.parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>")
        .to_path_buf()
}

/// A slow motion of both encoders, precomputed so the benchmark measures the step only.
struct Samples(Vec<SensorSample>);

impl Samples {
    fn new() -> Self {
        Self(
            (0..1024u64)
                .map(|k| {
                    let mut s = SensorSample {
                        joint_count: 1,
                        ..SensorSample::default()
                    };
                    s.joints[0].motor_angle = 1e-3 * (k as f64 * 0.01).sin();
                    s.joints[0].load_angle = 1e-3 * (k as f64 * 0.01 - 0.2).sin();
                    s
                })
                .collect(),
        )
    }

    /// Sample of cycle `k` (cycles keep increasing as the motion repeats).
    #[inline]
    fn at(&mut self, k: u64) -> &SensorSample {
        let s = &mut self.0[(k % 1024) as usize];
        s.cycle = k;
        s
    }
}

const INFO: CreateInfo = CreateInfo {
    period_s: 1e-4,
    joint_count: 1,
    reserved: 0,
};

fn bench_plugin<C: Controller>(c: &mut Criterion, params: &str) {
    let path = plugin_dir().join(plugin_file_name(C::NAME));
    let plugin = Plugin::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut abi = plugin.create(&INFO, params).expect("create");
    abi.start(&[], None).expect("start");
    let mut stat = C::new(C::parse_params(params).expect("params"), &INFO).expect("new");
    let mut g = c.benchmark_group(format!("plugin_step/{}", C::NAME));
    let (mut k, mut out, mut samples) = (0u64, ActuatorCommand::default(), Samples::new());
    g.bench_function("abi", |b| {
        b.iter(|| {
            k += 1;
            let _ = abi.step(black_box(samples.at(k)), &mut out);
        })
    });
    let mut last = None;
    g.bench_function("static", |b| {
        b.iter(|| {
            k += 1;
            let ctx = StepContext::between(last, k, INFO.period_s);
            last = Some(k);
            let _ = stat.process(&ctx, black_box(samples.at(k)), &mut out);
        })
    });
    g.finish();
}

fn plugin_step(c: &mut Criterion) {
    bench_plugin::<none::NoControl>(c, "{}");
    bench_plugin::<pd_torsional::PdTorsional>(
        c,
        r#"{"k_p": 31.2, "k_d": 0.243, "derivative_cutoff_hz": 1000.0}"#,
    );
}

/// A controller that does nothing, so only the per-cycle logic is measured.
struct Noop;

impl Step for Noop {
    type Params = ();
    fn step(&mut self, _: &SensorSample, _: &mut ActuatorCommand) -> Result<(), StepFault> {
        Ok(())
    }
    fn start_rt(&mut self, _: &[SensorSample], _: &ActuatorCommand) -> Result<(), StepFault> {
        Ok(())
    }
    fn swap_params(&mut self, _: &mut ()) -> Result<(), StepFault> {
        Ok(())
    }
}

fn cycle_logic(c: &mut Criterion) {
    let handoff = Handoff::<Noop>::default();
    let mut logic = CycleLogic::new(&handoff, Noop, None, 20);
    let (mut k, mut out, mut samples) = (0u64, ActuatorCommand::default(), Samples::new());
    c.bench_function("cycle_logic/noop", |b| {
        b.iter(|| {
            k += 1;
            black_box(logic.cycle(black_box(samples.at(k)), &mut out));
        })
    });
}

criterion_group!(benches, plugin_step, cycle_logic);
criterion_main!(benches);
