//! `backdrive install --prefix` gives a tree that runs the demo from any directory, without the
//! repository and without `$BACKDRIVE_PLUGIN_PATH`.

use backdrive_e2e::*;
use std::path::Path;
use std::process::Command;

/// Names of the files in `dir`.
fn names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn installed_prefix_runs_the_demo_from_another_directory() {
    let prefix = tempfile::tempdir().unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let mut install = backdrive(&["install", "--prefix", prefix.path().to_str().unwrap()]);
    install.current_dir(elsewhere.path());
    let out = Reaped::spawn(install).wait(TIMEOUT);
    assert!(out.status.success(), "install failed: {}", out.stderr);

    let bin = names(&prefix.path().join("bin"));
    for exe in ["backdrive", "backdrive-plant-sim", "backdrive-scheduler"] {
        assert!(bin.iter().any(|n| n == exe), "{exe} not installed: {bin:?}");
    }
    assert!(bin.iter().all(|n| !n.ends_with(".d")), "{bin:?}");
    let plugins = names(&prefix.path().join("lib/backdrive/plugins"));
    assert!(
        plugins.iter().any(|n| n == "libpd_torsional.so"),
        "{plugins:?}"
    );
    assert!(
        plugins.iter().all(|n| !n.starts_with("libtest_")),
        "test fixtures installed: {plugins:?}"
    );

    let cfg = prefix
        .path()
        .join("share/backdrive/configs/paper/proposed.ron");
    let demo = elsewhere.path().join("demo");
    let inst = instance("install");
    let mut run = Command::new(prefix.path().join("bin/backdrive"));
    run.args([
        "run",
        cfg.to_str().unwrap(),
        "--out",
        demo.to_str().unwrap(),
    ])
    .args(["--json", "--instance", &inst])
    .current_dir(elsewhere.path())
    .env_remove("BACKDRIVE_PLUGIN_PATH");
    let out = Reaped::spawn(run).wait(TIMEOUT);
    assert!(out.status.success(), "installed run failed: {}", out.stderr);
    let summary: serde_json::Value = serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", out.stdout));

    // The plug-in came from the prefix, not from the build tree.
    let plugin = summary["result"]["scheduler"]["controller_path"]
        .as_str()
        .unwrap();
    let want = prefix
        .path()
        .join("lib/backdrive/plugins/libpd_torsional.so");
    assert_eq!(
        Path::new(plugin).canonicalize().unwrap(),
        want.canonicalize().unwrap(),
        "{summary}"
    );
    assert_eq!(summary["result"]["scheduler"]["cycles"], 5000, "{summary}");
    assert_eq!(
        summary["result"]["plant"]["within_backlash"], true,
        "{summary}"
    );
    let trace = demo.join("proposed.csv");
    assert_eq!(column(&trace, "t").len(), 5000, "{}", trace.display());
    for f in ["proposed.mcap", "fig14.png", "fig14.svg", "metrics.csv"] {
        let len = std::fs::metadata(demo.join(f)).map_or(0, |m| m.len());
        assert!(len > 0, "{f} missing or empty in {}", demo.display());
    }
}
