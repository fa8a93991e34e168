//! `backdrive design` end to end: the headline numbers on the paper's bench, its outputs (JSON,
//! root-locus figures, a config that `backdrive run` accepts as is), clear errors for bad
//! arguments, and every discrete stability limit it computes checked against the real
//! plug-in through the real loop: just below the limit the simulated loop decays, just above
//! it grows.

use backdrive_e2e::*;
use serde_json::Value;
use std::path::Path;

/// `backdrive design --max-force 0.02 --eps 0.006 --json <args>` (the paper's F and ε).
fn design(args: &[&str]) -> Value {
    let mut all = vec!["design", "--max-force", "0.02", "--eps", "0.006", "--json"];
    all.extend_from_slice(args);
    let out = Reaped::spawn(backdrive(&all)).wait(TIMEOUT);
    assert!(out.status.success(), "design {args:?}: {}", out.stderr);
    serde_json::from_str(out.stdout.trim()).unwrap_or_else(|e| panic!("{e}: {}", out.stdout))
}

fn num(v: &Value, path: &str) -> f64 {
    path.split('.')
        .fold(v, |v, k| &v[k])
        .as_f64()
        .unwrap_or_else(|| panic!("`{path}` is not a number in {v}"))
}

fn cfg(rel: &str) -> String {
    config(rel).to_str().unwrap().to_string()
}

/// The paper's F = 0.02 Nm and ε = 6 mrad give its gains (31.2, 0.243) to 0.1 %; the PD's
/// limits lie far above them while P alone in contact is near its limit (Figs 8/9: "adding
/// D makes high K' possible"); the P-only free limit is Routh's D_M(J_M + τD_M)/(τJ_M).
#[test]
fn paper_numbers_give_the_paper_gains_and_limits() {
    let dir = scratch("design");
    let written = dir.join("designed.ron");
    let r = design(&[
        "--config",
        &cfg("paper/proposed.ron"),
        "--out",
        dir.to_str().unwrap(),
        "--write-config",
        written.to_str().unwrap(),
    ]);
    let (kp, kd) = (num(&r, "k_p"), num(&r, "k_d"));
    assert!((kp / 31.2 - 1.0).abs() < 1e-3, "K' = {kp}");
    assert!((kd / 0.243 - 1.0).abs() < 1e-3, "K_d = {kd}");
    assert!(
        r["rule"].as_str().unwrap().contains("D_M/D_L"),
        "{}",
        r["rule"]
    );

    let (j, d, tau) = (1.03e-3, 8.0e-3, 1.0 / (2.0 * std::f64::consts::PI * 1000.0));
    let routh = d * (j + tau * d) / (tau * j);
    assert!((num(&r, "p_only_limit.free") / routh - 1.0).abs() < 1e-6);
    let (p_contact, pd_contact) = (num(&r, "p_only_limit.contact"), num(&r, "pd_limit.contact"));
    assert!(
        p_contact > kp && p_contact < 1.5 * kp,
        "P-only contact limit {p_contact}"
    );
    assert!(pd_contact > 10.0 * kp && num(&r, "pd_limit.free") > 10.0 * kp);
    for side in ["free", "contact"] {
        let m = &r["margins"][side];
        assert!(num(m, "phase_margin_deg") > 45.0, "{side}: {m}");
        assert!(num(m, "gain_margin_db") > 20.0, "{side}: {m}");
        assert!(num(m, "modulus_margin") > 0.5, "{side}: {m}");
    }
    // 10 kHz: the paper's K_p = 3.0 is inside the impedance controllers' limits.
    for c in ["impedance_force", "impedance_dob"] {
        for side in ["free", "contact"] {
            let l = num(&r["velocity_gain_limit"][c], side);
            assert!(l > 3.0, "{c} {side}: {l}");
        }
    }
    let eps = num(&r, "eps_rad");
    assert!(num(&r, "predicted_peak_dtheta_rad") <= eps / 2.0 * 1.001);

    for stem in ["root_locus_p", "root_locus_pd"] {
        let png = std::fs::metadata(dir.join(format!("{stem}.png")))
            .unwrap()
            .len();
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(png > 10_000, "{stem}.png has {png} bytes");
        assert!(
            svg.contains("<svg") && svg.matches("<circle").count() > 100,
            "{stem}.svg"
        );
    }

    // The written experiment runs as it is, with the designed gains, inside the backlash.
    let inst = instance("designed");
    let out = Reaped::spawn(backdrive(&[
        "run",
        written.to_str().unwrap(),
        "--json",
        "--instance",
        &inst,
    ]))
    .wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let run: Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(run["result"]["scheduler"]["controller"], "pd_torsional");
    let text = std::fs::read_to_string(&written).unwrap();
    assert!(text.contains(&format!("\"k_p\": {kp}")), "{text}");
    assert_eq!(run["result"]["plant"]["within_backlash"], true);
}

/// At 1 kHz the impedance controllers' K_p limit lies between the 1 kHz configs' 0.6 and
/// the 10 kHz gain 3.0, and the design says which of the two is unstable.
#[test]
fn one_khz_velocity_gain_limit_explains_the_divergence_of_3() {
    let ok = design(&["--config", &cfg("paper/1khz/conv2.ron")]);
    for side in ["free", "contact"] {
        let l = num(&ok["velocity_gain_limit"]["impedance_force"], side);
        assert!(l > 0.6 && l < 3.0, "{side}: {l}");
        assert_eq!(ok["configured"]["stable"][side], true);
    }
    let bad = design(&[
        "--config",
        &cfg("paper/1khz/conv2.ron"),
        "--set",
        "controller.params.k_p=3.0",
    ]);
    assert_eq!(bad["configured"]["stable"]["free"], false);
    assert!(num(&bad["configured"]["spectral_radius"], "free") > 1.0);
}

/// `--fit` takes the plant from a `freqresp --json` result: the same numbers as the config
/// give the same design, and a different fitted stiffness moves the contact limits only.
#[test]
fn a_freqresp_fit_replaces_the_config_plant() {
    let dir = scratch("fit");
    let fit = dir.join("fit.json");
    let write = |k: f64| {
        let v = serde_json::json!({
            "resonance_hz": 72.9, "antiresonance_hz": 53.7, "coherence_min": 0.99,
            "fit": {"j_m": 1.03e-3, "j_l": 0.870e-3, "k": k, "d_m": 8.0e-3, "d_l": 1.71e-3},
        });
        std::fs::write(&fit, v.to_string()).unwrap();
    };
    let from_config = design(&["--config", &cfg("paper/proposed.ron")]);
    write(99.0);
    let same = design(&["--fit", fit.to_str().unwrap()]);
    assert!(same["plant_source"].as_str().unwrap().starts_with("fit "));
    for f in ["k_p", "k_d", "pd_limit.contact", "p_only_limit.contact"] {
        approx::assert_relative_eq!(num(&same, f), num(&from_config, f), max_relative = 1e-12);
    }
    write(50.0);
    let soft = design(&["--fit", fit.to_str().unwrap()]);
    assert_eq!(num(&soft, "plant.k"), 50.0);
    approx::assert_relative_eq!(
        num(&soft, "k_p"),
        num(&from_config, "k_p"),
        max_relative = 1e-12
    );
    approx::assert_relative_eq!(
        num(&soft, "pd_limit.free"),
        num(&from_config, "pd_limit.free"),
        max_relative = 1e-12
    );
    assert_ne!(
        num(&soft, "p_only_limit.contact"),
        num(&from_config, "p_only_limit.contact")
    );
}

/// Bad arguments are refused with the argument named, exit code 1.
#[test]
fn bad_arguments_give_clear_errors() {
    let refused = |args: &[&str], expect: &[&str]| {
        let mut all = vec!["design"];
        all.extend_from_slice(args);
        let out = Reaped::spawn(backdrive(&all)).wait(TIMEOUT);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", out.stdout);
        for e in expect {
            assert!(out.stderr.contains(e), "`{e}` missing: {}", out.stderr);
        }
    };
    refused(
        &["--max-force", "-0.02", "--eps", "0.006"],
        &["--max-force = -0.02"],
    );
    refused(
        &["--max-force", "0.02", "--eps", "0"],
        &["--eps = 0", "backlash"],
    );
    let damper = cfg("examples/damper.ron");
    refused(
        &["--max-force", "0.02", "--eps", "0.006", "--config", &damper],
        &["damper.ron", "`damper`", "no linear model"],
    );
    let dir = scratch("fit");
    let fit = dir.join("fit.json");
    std::fs::write(&fit, r#"{"fit": {"j_m": 1e-3, "j_l": 8.7e-4, "k": 99.0}}"#).unwrap();
    refused(
        &[
            "--max-force",
            "0.02",
            "--eps",
            "0.006",
            "--fit",
            fit.to_str().unwrap(),
        ],
        &["fit.json", "fit.d_m"],
    );
}

/// Envelope of the fast part of ω_M (its second difference, which removes the slow drift
/// of the load and the rigid-body motion) over the last fifth of the run vs the first fifth
/// after the excitation.
fn growth(csv: &Path) -> f64 {
    let w = column(csv, "omega_m");
    let dd: Vec<f64> = w
        .windows(3)
        .map(|x| (x[2] - 2.0 * x[1] + x[0]).abs())
        .collect();
    assert!(
        dd.iter().all(|v| v.is_finite()),
        "{} has non-finite ω_M",
        csv.display()
    );
    let n = dd.len();
    let skip = n / 50; // the excitation pulse itself
    let first = dd[skip..skip + n / 5].iter().fold(0.0f64, |a, &b| a.max(b));
    let last = dd[n - n / 5..].iter().fold(0.0f64, |a, &b| a.max(b));
    last / first
}

/// Runs `config` with the `--set`s `gains` on one side of the backlash, excited by a 2 ms
/// load pulse of 0.02 Nm from rest, ideal encoders; returns the envelope growth.
fn simulate(config_rel: &str, gains: &[String], contact: bool, duration: f64) -> f64 {
    let dir = scratch("lim");
    let csv = dir.join("t.csv");
    let inst = instance("lim");
    let mut sets = gains.to_vec();
    sets.extend([
        // Contact: no dead zone. Free: a backlash far wider than the motion.
        format!("plant.backlash_eps={}", if contact { 0.0 } else { 1.0 }),
        "plant.encoder_bits=None".into(),
        "disturbance.step.start_s=0.0".into(),
        "disturbance.step.end_s=0.002".into(),
        format!("duration_s={duration}"),
    ]);
    let c = cfg(config_rel);
    let mut args = vec![
        "run",
        &c,
        "--instance",
        &inst,
        "--trace",
        csv.to_str().unwrap(),
    ];
    for s in &sets {
        args.extend(["--set", s]);
    }
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{args:?}: {}", out.stderr);
    growth(&csv)
}

/// Each discrete limit of `design` against the real loop: 5 % below it the loop's fast motion
/// decays, 5 % above it grows. PD at the paper's 10 kHz (K' at the designed K_d), the
/// impedance controllers' K_p at 1 kHz (where the limit matters); inside the backlash and in
/// contact.
#[test]
fn computed_limits_hold_in_direct_simulation() {
    let pd = design(&["--config", &cfg("paper/proposed.ron")]);
    let force = design(&["--config", &cfg("paper/1khz/conv2.ron")]);
    let dob = design(&["--config", &cfg("paper/1khz/conv1.ron")]);
    let rigid = design(&["--config", &cfg("paper/1khz/conv1_rigid.ron")]);
    let kd = format!("controller.params.k_d={}", num(&pd, "k_d"));
    let vel = "velocity_gain_limit";
    let cases = [
        ("paper/proposed.ron", num(&pd, "pd_limit.free"), false, 1.0),
        (
            "paper/proposed.ron",
            num(&pd, "pd_limit.contact"),
            true,
            1.0,
        ),
        (
            "paper/1khz/conv2.ron",
            num(&force, &format!("{vel}.impedance_force.free")),
            false,
            0.5,
        ),
        (
            "paper/1khz/conv2.ron",
            num(&force, &format!("{vel}.impedance_force.contact")),
            true,
            0.5,
        ),
        (
            "paper/1khz/conv1.ron",
            num(&dob, &format!("{vel}.impedance_dob.free")),
            false,
            0.5,
        ),
        (
            "paper/1khz/conv1.ron",
            num(&dob, &format!("{vel}.impedance_dob.contact")),
            true,
            0.5,
        ),
        (
            "paper/1khz/conv1_rigid.ron",
            num(&rigid, &format!("{vel}.impedance_dob_rigid.contact")),
            true,
            // Its crossing mode is slower (lower frequency, closer to the unit circle).
            1.5,
        ),
    ];
    let mut report = Vec::new();
    for (config_rel, limit, contact, duration) in cases {
        let side = if contact { "contact" } else { "free" };
        let run = |f: f64| {
            let mut sets = vec![format!("controller.params.k_p={}", f * limit)];
            if config_rel == "paper/proposed.ron" {
                sets.push(kd.clone());
            }
            simulate(config_rel, &sets, contact, duration)
        };
        let (below, above) = (run(0.95), run(1.05));
        report.push(format!(
            "{config_rel} {side} limit {limit:.4}: envelope ×{below:.3e} at 0.95×, ×{above:.3e} at 1.05×"
        ));
        assert!(below < 0.3 && above > 3.0, "{}", report.join("\n"));
    }
    eprintln!("{}", report.join("\n"));
}
