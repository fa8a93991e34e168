//! `backdrive freqresp` through the real processes (lockstep, 4.5 s of simulated time per
//! run): on the Table I bench without backlash the resonances and the fitted J_M, J_L, K
//! match the simulator's constants; with backlash it runs, reports, and the coherence shows
//! the nonlinearity; plots are written; bad arguments are clear errors.

use approx::assert_relative_eq;
use backdrive_e2e::*;
use backdrive_plant_sim::table1::{J_L, J_M, K};
use std::f64::consts::PI;

fn freqresp_cfg() -> String {
    config("ident/freqresp.ron").to_str().unwrap().to_string()
}

/// `backdrive freqresp <cfg> --json --instance <unique> <extra>`: its JSON.
fn freqresp_json(extra: &[&str]) -> serde_json::Value {
    let inst = instance("fr");
    let cfg = freqresp_cfg();
    let mut args = vec!["freqresp", &cfg, "--json", "--instance", &inst];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(
        out.status.success(),
        "freqresp {extra:?} failed: {}\n{}",
        out.status,
        out.stderr
    );
    serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("not one JSON object ({e}): {}", out.stdout))
}

fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

/// `backdrive freqresp <args>`: must fail with exit code 1; returns stderr.
fn refused(args: &[&str]) -> String {
    let inst = instance("frbad");
    let mut all = vec!["freqresp"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--instance", &inst]);
    let out = Reaped::spawn(backdrive(&all)).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {}", out.stderr);
    assert!(out.stderr.contains("error:"), "{}", out.stderr);
    out.stderr
}

#[test]
fn the_bench_without_backlash_gives_table_1_and_its_resonances() {
    let dir = scratch("frplots");
    let out = dir.to_str().unwrap();
    let v = freqresp_json(&["--set", "plant.backlash_eps=0", "--out", out]);
    let resonance = (K * (1.0 / J_M + 1.0 / J_L)).sqrt() / (2.0 * PI);
    let antiresonance = (K / J_L).sqrt() / (2.0 * PI);
    assert_relative_eq!(num(&v, &["resonance_hz"]), resonance, max_relative = 0.02);
    assert_relative_eq!(
        num(&v, &["antiresonance_hz"]),
        antiresonance,
        max_relative = 0.02
    );
    // The measured peak and dip of the response itself, not only the fitted model's.
    assert_relative_eq!(
        num(&v, &["measured_peak_hz"]),
        resonance,
        max_relative = 0.02
    );
    assert_relative_eq!(
        num(&v, &["measured_dip_hz"]),
        antiresonance,
        max_relative = 0.02
    );
    assert_relative_eq!(num(&v, &["fit", "j_m"]), J_M, max_relative = 0.05);
    assert_relative_eq!(num(&v, &["fit", "j_l"]), J_L, max_relative = 0.05);
    assert_relative_eq!(num(&v, &["fit", "k"]), K, max_relative = 0.05);
    for d in ["d_m", "d_l"] {
        assert!(num(&v, &["fit", d]) > 0.0, "{d}: {v}");
    }
    // A linear bench: the response is explained by the excitation at every line.
    let c = num(&v, &["coherence_min"]);
    assert!(c > 0.8 && c <= 1.0, "coherence_min {c}");
    for f in ["freqresp_motor", "freqresp_load"] {
        for ext in ["png", "svg"] {
            let p = dir.join(format!("{f}.{ext}"));
            let len = std::fs::metadata(&p).map_or(0, |m| m.len());
            assert!(len > 10_000, "{} has {len} bytes", p.display());
        }
    }
}

#[test]
fn with_backlash_it_runs_and_the_coherence_shows_the_nonlinearity() {
    let v = freqresp_json(&[]);
    for f in ["resonance_hz", "antiresonance_hz", "coherence_min"] {
        assert!(num(&v, &[f]).is_finite(), "{f}: {v}");
    }
    for f in ["j_m", "j_l", "k", "d_m", "d_l"] {
        assert!(num(&v, &["fit", f]).is_finite(), "{f}: {v}");
    }
    // Each phase realisation rattles the load through the dead zone differently, so the load
    // angle is no longer a linear function of the excitation.
    let c = num(&v, &["coherence_min"]);
    assert!(c < 0.5, "coherence_min {c} with a 6 mrad backlash");
}

#[test]
fn bad_arguments_are_clear_errors() {
    let cfg = freqresp_cfg();
    let e = refused(&[&cfg, "--current-loop-hz=-5"]);
    assert!(e.contains("--current-loop-hz") && e.contains("-5"), "{e}");
    let e = refused(&[&cfg, "--set", "controller.params.amplitude=-1"]);
    assert!(
        e.contains("controller.params") && e.contains("`amplitude`"),
        "{e}"
    );
    let e = refused(&[&cfg, "--set", "controller.params.period_s=0.00015"]);
    assert!(e.contains("`period_s`"), "{e}");
    let e = refused(&["/nonexistent/freqresp.ron"]);
    assert!(e.contains("/nonexistent/freqresp.ron"), "{e}");
    // Shorter than one settling plus one measured period: nothing to estimate from.
    let e = refused(&[&cfg, "--set", "duration_s=0.6"]);
    assert!(e.contains("no complete measured period"), "{e}");
    // A controller that does not excite the bench.
    let proposed = config("paper/proposed.ron");
    let e = refused(&[proposed.to_str().unwrap()]);
    assert!(e.contains("no complete measured period"), "{e}");
}
