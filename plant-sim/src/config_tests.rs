//! The simulator's sections through every path an experiment takes: the file, `--set`, the
//! launcher's JSON and the RON recorded in MCAP.

use super::*;
use crate::{load_experiment, with_overrides};
use backdrive_core::config::Override;

const FILE: &str = "(\n  rate_hz: 1000.0,\n  mode: Lockstep,\n  duration_s: 0.1,\n  plant: (j_l: 1.5e-3, force_sensor: (delay_samples: 2)),\n  disturbance: (step: Some((amplitude: 0.02, start_s: 0.01, end_s: 0.05))),\n  controller: (plugin: \"none\"),\n)\n";

fn overrides(specs: &[&str]) -> Vec<Override> {
    specs.iter().map(|s| s.parse().unwrap()).collect()
}

/// `text` in a fresh temp file ending in `name` (the extension picks the reader), removed
/// when dropped.
fn write(name: &str, text: &str) -> tempfile::TempPath {
    let p = tempfile::Builder::new()
        .suffix(name)
        .tempfile()
        .unwrap()
        .into_temp_path();
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn sections_read_typed_from_the_file_with_defaults() {
    let sim = SimConfig::from_ron(FILE, "f.ron").unwrap();
    assert_eq!(sim.plant.j_l, 1.5e-3);
    assert_eq!(sim.plant.force_sensor.delay_samples, 2);
    assert_eq!(sim.plant.j_m, table1::J_M, "unset fields keep Table I");
    assert_eq!(sim.disturbance.step.as_ref().unwrap().amplitude, 0.02);
    assert_eq!(sim.disturbance.lowpass_hz, Some(500.0));
}

#[test]
fn typos_name_file_position_and_field() {
    let text = FILE.replace("j_l: 1.5e-3", "j_mm: 1.0");
    let err = SimConfig::from_ron(&text, "bad.ron")
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("bad.ron:5:"), "{err}");
    assert!(err.contains("j_mm"), "{err}");
    let text = FILE.replace("  mode: Lockstep,", "  mode: Lockstep,\n  plnat: (),");
    let err = SimConfig::from_ron(&text, "top.ron")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("top.ron:4:") && err.contains("plnat"),
        "{err}"
    );
    let text = FILE.replace("j_l: 1.5e-3", "j_l: -1.0");
    let err = SimConfig::from_ron(&text, "neg.ron")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("neg.ron") && err.contains("plant.j_l"),
        "{err}"
    );
}

#[test]
fn overrides_reach_the_sections_and_are_checked() {
    let p = write("ovr.ron", FILE);
    let exp = load_experiment(&p).unwrap();
    let set = overrides(&[
        "plant.j_l=1.0e-3",
        "disturbance.step.amplitude=0.03",
        "plant.force_sensor.delay_samples=20",
        "plant.encoder_bits=None",
    ]);
    let sim = SimConfig::from_experiment(&with_overrides(&exp, &set).unwrap(), "--set").unwrap();
    assert_eq!(sim.plant.j_l, 1.0e-3);
    assert_eq!(sim.disturbance.step.unwrap().amplitude, 0.03);
    assert_eq!(sim.plant.force_sensor.delay_samples, 20);
    assert_eq!(sim.plant.encoder_bits, None);
    // A field the file left at its default can be set too: the sections are stored resolved.
    let sim = SimConfig::from_experiment(
        &with_overrides(&exp, &overrides(&["plant.k=50"])).unwrap(),
        "--set",
    )
    .unwrap();
    assert_eq!(sim.plant.k, 50.0);
    let err = with_overrides(&exp, &overrides(&["plant.k=-3"]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("plant.k"), "{err}");
    let err = with_overrides(&exp, &overrides(&["plant.k=stiff"]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("plant") && err.contains("stiff"), "{err}");
    std::fs::remove_file(p).ok();
}

#[test]
fn resolved_experiment_carries_the_whole_plant_through_json_and_ron() {
    let p = write("res.ron", FILE);
    let exp = load_experiment(&p).unwrap();
    let want = SimConfig::from_ron(FILE, "f.ron").unwrap();
    // The launcher's JSON for the children.
    let json = exp.to_json().unwrap();
    assert!(
        json.contains("\"current_loop_hz\""),
        "defaults written out: {json}"
    );
    let from_json = Experiment::from_json_str(&json, "j").unwrap();
    assert_eq!(SimConfig::from_experiment(&from_json, "j").unwrap(), want);
    // The RON the recorder stores in MCAP metadata.
    let ron = exp.to_ron().unwrap();
    assert!(ron.contains("max_substep_s"), "{ron}");
    assert_eq!(SimConfig::from_ron(&ron, "rec").unwrap(), want);
    let jp = write("res.json", &json);
    assert_eq!(load_experiment(&jp).unwrap(), exp);
    std::fs::remove_file(p).ok();
    std::fs::remove_file(jp).ok();
}

#[test]
fn a_file_without_sections_gets_table_one() {
    let text = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1, controller: (plugin: \"none\"))";
    let p = write("none.ron", text);
    let exp = load_experiment(&p).unwrap();
    assert_eq!(
        SimConfig::from_experiment(&exp, "x").unwrap(),
        SimConfig::default()
    );
    assert_eq!(exp.driver["plant"]["backlash_eps"], table1::BACKLASH_EPS);
    let mut bogus = exp.clone();
    bogus.driver.insert("bus".into(), serde_json::json!({}));
    let err = SimConfig::from_experiment(&bogus, "x")
        .unwrap_err()
        .to_string();
    assert!(err.contains("bus"), "{err}");
    std::fs::remove_file(p).ok();
}

#[test]
fn the_paper_load_is_that_of_the_paper_configs() {
    for name in ["none", "proposed", "1khz/conv2"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../configs/paper/{name}.ron"));
        let text = std::fs::read_to_string(&path).unwrap();
        let sim = SimConfig::from_ron(&text, name).unwrap();
        assert_eq!(sim.disturbance, DisturbanceConfig::paper(), "{name}");
    }
}
