//! The plant's cost per control period: the exact integrator against the RK4 reference, at
//! 10 kHz and 1 kHz (`cargo bench -p backdrive-plant-sim --bench plant`).
//!
//! Each iteration advances one period of the paper's uncontrolled run (the step through its
//! low-pass, impacts in the backlash) with a command that changes every period, restarting the
//! run every 0.5 s of plant time so the mix of free and contact periods is the paper's.

use backdrive_plant_sim::config::{DisturbanceConfig, PlantConfig};
use backdrive_plant_sim::model::{Exact, Integrator, Plant, Rk4};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn bench_one<I: Integrator>(c: &mut Criterion, name: &str, rate_hz: f64) {
    let period = 1.0 / rate_hz;
    let (plant, d) = (PlantConfig::default(), DisturbanceConfig::paper());
    // Set up once: a restart copies the plant (its tables included) rather than rebuilding it.
    let start = Plant::<I>::with_integrator(&plant, &d, period);
    let mut p = start.clone();
    let cycles = (0.5 * rate_hz) as u64;
    let mut k = 0u64;
    c.bench_function(&format!("plant_period/{name}/{}hz", rate_hz as u64), |b| {
        b.iter(|| {
            if k == cycles {
                p = start.clone();
                k = 0;
            }
            // A small command, as a controller would send, so every period has a new one.
            p.set_command(black_box(1e-4 * (k % 7) as f64));
            p.advance();
            k += 1;
            black_box(p.omega_l())
        })
    });
}

fn plant(c: &mut Criterion) {
    for rate in [10_000.0, 1000.0] {
        bench_one::<Exact>(c, "exact", rate);
        bench_one::<Rk4>(c, "rk4", rate);
    }
}

criterion_group!(benches, plant);
criterion_main!(benches);
