//! `backlash-id --joint` and `freqresp --joint` on a three-axis bench through the real
//! processes (lockstep): each reads its own joint's encoders and command, so joint 2's
//! backlash is joint 2's ε and its resonance that of its own stiffness; a joint the bench
//! does not have is an error naming the joint count.

use approx::assert_relative_eq;
use backdrive_e2e::*;
use backdrive_plant_sim::table1::{J_L, J_M};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// ε of the three axes [rad] (as in configs/examples/three_axes.ron).
const EPS: [f64; 3] = [6.0e-3, 3.0e-3, 10.0e-3];
/// Shaft stiffness of the three axes in the frequency-response bench [Nm/rad].
const K: [f64; 3] = [99.0, 99.0, 60.0];

/// A three-axis bench (Table I plants, 20-bit encoders, no load torque), one axis per
/// `(backlash_eps, k)`, under `controller`.
fn bench(
    dir: &Path,
    name: &str,
    axes: &[(f64, f64)],
    duration_s: f64,
    controller: &str,
) -> PathBuf {
    let axes: Vec<String> = axes
        .iter()
        .map(|(eps, k)| {
            format!(
                "(plant: (k: {k:?}, backlash_eps: {eps:?}, current_loop_hz: 1000.0, \
                 encoder_bits: Some(20), max_substep_s: 1.0e-5), disturbance: ())"
            )
        })
        .collect();
    let text = format!(
        "(rate_hz: 10000.0, mode: Lockstep, duration_s: {duration_s:?}, axes: [{}], controller: {controller})",
        axes.join(", ")
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

const REVERSAL: &str = "(plugin: \"reversal\", params: (speed: 0.2, half_period_s: 0.25, \
                        reversals: 3, k_p: 0.3, k_i: 3.0))";

fn backlash_id(cfg: &Path, joint: &str) -> Output {
    let inst = format!("instance=\"{}\"", instance("blax"));
    let args = [
        "backlash-id",
        cfg.to_str().unwrap(),
        "--json",
        "--set",
        &inst,
        "--joint",
        joint,
    ];
    Reaped::spawn(backdrive(&args)).wait(TIMEOUT)
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}\n{}", out.status, out.stderr);
    serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", out.stdout))
}

#[test]
fn backlash_id_of_each_joint_is_that_joints_eps() {
    let dir = scratch("blaxes");
    let axes: Vec<(f64, f64)> = EPS.iter().map(|e| (*e, 99.0)).collect();
    let cfg = bench(&dir, "backlash3.ron", &axes, 1.0, REVERSAL);
    for joint in [2usize, 1] {
        let j = json(&backlash_id(&cfg, &joint.to_string()));
        let got = j["eps_rad"].as_f64().unwrap();
        assert_eq!(j["joint"], joint, "{j}");
        assert!(
            (got - EPS[joint]).abs() <= 0.05 * EPS[joint],
            "joint {joint}: identified {got}, configured {}: {j}",
            EPS[joint]
        );
        // Of the 3 reversals the last may end too near the run's end to count.
        assert!(j["reversals"].as_u64().unwrap() >= 2, "{j}");
    }
    let out = backlash_id(&cfg, "3");
    assert_eq!(out.status.code(), Some(1), "{}", out.stdout);
    assert!(
        out.stderr
            .contains("--joint 3: the bench has 3 joint(s) (joints 0 to 2)"),
        "{}",
        out.stderr
    );
}

const EXCITE: &str = "(plugin: \"excite\", params: (amplitude: 0.3, f_min_hz: 2.0, \
    f_max_hz: 300.0, period_s: 0.5, lines: 100, realisations: 3, settle_periods: 1, \
    periods: 2, seed: 1, k_p: 2.0, k_d: 0.1))";

#[test]
fn freqresp_of_joint_2_fits_joint_2s_stiffness() {
    let dir = scratch("fraxes");
    let axes: Vec<(f64, f64)> = K.iter().map(|k| (0.0, *k)).collect();
    let cfg = bench(&dir, "freqresp3.ron", &axes, 4.5, EXCITE);
    let inst = instance("frax");
    let args = [
        "freqresp",
        cfg.to_str().unwrap(),
        "--json",
        "--instance",
        &inst,
        "--joint",
        "2",
    ];
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    let v = json(&out);
    assert_eq!(v["joint"], 2, "{v}");
    let resonance = (K[2] * (1.0 / J_M + 1.0 / J_L)).sqrt() / (2.0 * PI);
    let got = v["resonance_hz"].as_f64().unwrap();
    assert_relative_eq!(got, resonance, max_relative = 0.02);
    assert_relative_eq!(v["fit"]["k"].as_f64().unwrap(), K[2], max_relative = 0.03);
}
