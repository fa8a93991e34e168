//! The plant's per-period path allocates nothing: the exact integrator (whole periods,
//! crossings, step edges, a sine) and the simulator backend with a streamed trace, counted by
//! core's allocation counter on this thread.

use backdrive_core::config::Experiment;
use backdrive_core::driver::Backend;
use backdrive_core::rtcheck::{self, CountingAlloc};
use backdrive_core::sample::ActuatorCommand;
use backdrive_plant_sim::config::{DisturbanceConfig, PlantConfig, SimConfig, SineProfile};
use backdrive_plant_sim::{Sim, TraceWriter, model::Plant};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn advancing_the_plant_and_the_backend_allocates_nothing() {
    rtcheck::installed();
    // Edges inside periods (0.0503 s, 0.2507 s at 1 kHz), a sine, impacts.
    let mut d = DisturbanceConfig::paper();
    d.step.as_mut().unwrap().start_s = 0.0503;
    d.step.as_mut().unwrap().end_s = 0.2507;
    d.sine = Some(SineProfile {
        amplitude: 0.005,
        frequency_hz: 13.0,
        phase_rad: 0.0,
    });
    let mut plant = Plant::new(&PlantConfig::default(), &d, 1e-3);

    let text = r#"(rate_hz: 10000.0, mode: Lockstep, duration_s: 0.5,
        disturbance: (step: Some((amplitude: 0.02, start_s: 0.05, end_s: 0.25))),
        controller: (plugin: "none"))"#;
    let exp = Experiment::from_ron_str(text, "t.ron").unwrap();
    let sections = SimConfig::from_ron(text, "t.ron").unwrap();
    let mut sim = Sim::new(&exp, &sections);
    let dir = tempfile::tempdir().unwrap();
    sim.stream_trace(TraceWriter::create(&dir.path().join("t.csv"), true, true).unwrap());
    let (mut impacts, mut inside) = (0, true);

    rtcheck::enter();
    for k in 0..500 {
        plant.set_command(0.03 * (k as f64 * 0.05).sin());
        plant.advance();
        let now_inside = plant.dtheta().abs() <= 6e-3;
        impacts += (inside && !now_inside) as u32;
        inside = now_inside;
    }
    for k in 0..5000u64 {
        let (s, _) = sim.sense(k, k as f64 * 1e-4);
        sim.actuate(k, &ActuatorCommand::answering(&s));
        sim.advance(1e-4);
    }
    let allocations = rtcheck::leave();

    let (summary, trace) = sim.finish();
    trace.unwrap();
    assert_eq!(allocations, 0);
    assert!(impacts >= 3, "{impacts} impacts");
    assert!(
        summary.max_abs_dtheta > 6e-3,
        "the backend's run has impacts too"
    );
}
