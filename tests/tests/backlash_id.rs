//! `backdrive backlash-id` through the real processes (lockstep): the width read off the two
//! encoders against the simulator's configured ε, the figure, and the errors a user meets.

use backdrive_e2e::*;

const CONFIG: &str = "ident/backlash.ron";

/// Runs `backdrive backlash-id <CONFIG> <extra>` on its own instance.
fn backlash_id(extra: &[&str]) -> Output {
    let cfg = config(CONFIG);
    let inst = format!("instance=\"{}\"", instance("bl"));
    let mut args = vec!["backlash-id", cfg.to_str().unwrap(), "--set", &inst];
    args.extend_from_slice(extra);
    Reaped::spawn(backdrive(&args)).wait(TIMEOUT)
}

fn json(extra: &[&str]) -> serde_json::Value {
    let out = backlash_id(&[&["--json"], extra].concat());
    assert!(
        out.status.success(),
        "backlash-id {extra:?} failed: {}\n{}",
        out.status,
        out.stderr
    );
    serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", out.stdout))
}

#[test]
fn width_within_5_percent_of_the_configured_backlash() {
    for (eps, set) in [
        (6.0e-3, None),
        (2.0e-3, Some("plant.backlash_eps=0.002")),
        (12.0e-3, Some("plant.backlash_eps=0.012")),
    ] {
        let extra: Vec<&str> = set.iter().flat_map(|s| ["--set", s]).collect();
        let j = json(&extra);
        let got = j["eps_rad"].as_f64().unwrap();
        let spread = j["eps_spread_rad"].as_f64().unwrap();
        let n = j["reversals"].as_u64().unwrap();
        assert!(
            (got - eps).abs() <= 0.05 * eps,
            "ε = {eps}: identified {got} ± {spread} from {n} reversals"
        );
        // Most of the config's 8 reversals give a width, and they agree with each other.
        assert!(n >= 5, "ε = {eps}: only {n} reversals usable: {j}");
        assert!(spread < 0.05 * eps, "ε = {eps}: spread {spread}: {j}");
    }
}

#[test]
fn figure_and_report_of_a_short_run() {
    let dir = scratch("backlash");
    let out_dir = dir.display().to_string();
    let out = backlash_id(&[
        "--out",
        &out_dir,
        "--set",
        "duration_s=1.0",
        "--set",
        "controller.params.reversals=3",
    ]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(
        out.stdout.contains("over 3 of 3 reversals"),
        "{}",
        out.stdout
    );
    for ext in ["png", "svg"] {
        let f = dir.join("backlash").with_extension(ext);
        let len = std::fs::metadata(&f)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()))
            .len();
        assert!(len > 10_000, "{} has only {len} bytes", f.display());
    }
}

#[test]
fn bench_without_backlash_says_no_separation_was_seen() {
    let out = backlash_id(&["--set", "plant.backlash_eps=0"]);
    assert_eq!(out.status.code(), Some(1), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr
            .contains("no separation was seen at any of the 8 reversals"),
        "{}",
        out.stderr
    );
}

#[test]
fn bad_arguments_are_named() {
    // A controller that writes no velocity reference.
    let proposed = config("paper/proposed.ron");
    let inst = format!("instance=\"{}\"", instance("bl"));
    let args = ["backlash-id", proposed.to_str().unwrap(), "--set", &inst];
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1), "{}", out.stdout);
    assert!(
        out.stderr
            .contains("`pd_torsional` writes no velocity reference"),
        "{}",
        out.stderr
    );
    // A bad plug-in parameter, refused before anything starts.
    let out = backlash_id(&["--set", "controller.params.reversals=0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        out.stderr.contains("`reversals` must be at least 1"),
        "{}",
        out.stderr
    );
    // A bad override path.
    let out = backlash_id(&["--set", "plant.backlash=0.002"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        out.stderr.contains("no field `backlash` in `plant`"),
        "{}",
        out.stderr
    );
}
