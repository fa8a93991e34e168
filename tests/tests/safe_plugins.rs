//! A bad plug-in file never crashes a bench: truncated, empty and foreign files are refused
//! with an error naming them, before any process starts on `run`, and on `switch` with the
//! bench running on; what gets mapped is a private in-memory image, never a file in /tmp.

use backdrive_e2e::*;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Bad plug-in files in `dir`, each with the text its refusal must contain.
fn bad_files(dir: &Path) -> Vec<(PathBuf, &'static str)> {
    let good = std::fs::read(bin_dir().join("libpd_torsional.so")).unwrap();
    let files = [
        // What `switch` sees when it catches cargo mid-write (`head -c 5000`).
        ("libtruncated.so", good[..5000].to_vec(), "truncated"),
        ("libempty.so", Vec::new(), "no ELF magic"),
        ("libtext.so", b"not a library\n".to_vec(), "no ELF magic"),
        // An ELF file of this machine, but an executable.
        (
            "libtrue.so",
            std::fs::read("/bin/true").unwrap(),
            "position-independent executable",
        ),
    ];
    files
        .into_iter()
        .map(|(name, bytes, why)| {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            (p, why)
        })
        .collect()
}

#[test]
fn bad_plugin_files_are_refused_on_run_before_anything_starts() {
    let dir = scratch("badso-run");
    for (file, why) in bad_files(&dir) {
        let inst = instance("badso-run");
        let set = format!("controller.plugin=\"{}\"", file.display());
        let cfg = config("paper/proposed.ron");
        let out = Reaped::spawn(backdrive(&[
            "run",
            cfg.to_str().unwrap(),
            "--instance",
            &inst,
            "--set",
            &set,
        ]))
        .wait(TIMEOUT);
        assert_eq!(
            out.status.code(),
            Some(1),
            "{}: {}",
            file.display(),
            out.stderr
        );
        assert!(
            out.stderr.contains(&file.display().to_string()) && out.stderr.contains(why),
            "{}: {}",
            file.display(),
            out.stderr
        );
        assert!(
            out.stderr.contains("controller.plugin"),
            "names the field: {}",
            out.stderr
        );
        // Refused in the launcher's preflight: no process of the bench ever ran.
        assert!(!out.stderr.contains("scheduler failed"), "{}", out.stderr);
        assert!(leftovers::node_dirs(&inst).is_empty());
        assert!(leftovers::service_files(&inst).is_empty());
    }
}

#[test]
fn bad_plugin_files_are_refused_on_switch_and_the_bench_runs_on() {
    let dir = scratch("badso-switch");
    let bench = Bench::start("paper/proposed.ron", &realtime_1khz(&["--duration", "600"]));
    // The running controller is mapped from a sealed memfd, not from a file on disk.
    let sched = leftovers::children_of(bench.launcher_pid())
        .into_iter()
        .find(|p| leftovers::comm(*p).starts_with("backdrive-sched"))
        .expect("scheduler process");
    let maps = std::fs::read_to_string(format!("/proc/{sched}/maps")).unwrap();
    assert!(
        maps.contains("/memfd:backdrive-plugin:libpd_torsional.so"),
        "plug-in not mapped from a memfd:\n{maps}"
    );
    assert!(!maps.contains("/tmp/backdrive-plugin"), "{maps}");
    let files = bad_files(&dir);
    for (file, why) in &files {
        let before = bench.status().cycle;
        let reason = bench.refusal(switch(file.to_str().unwrap(), json!({})));
        assert!(
            reason.contains(&file.display().to_string()) && reason.contains(why),
            "{}: {reason}",
            file.display()
        );
        // Alive and still running the same controller.
        let t = std::time::Instant::now();
        while bench.status().cycle <= before {
            assert!(t.elapsed() < Duration::from_secs(60), "bench stopped");
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(bench.status().active.plugin, "pd_torsional");
    }
    // A good file is still accepted after the refusals.
    let done = bench.change(switch("impedance_force", json!({"k_p": 0.6})));
    assert_eq!(done.plugin, "impedance_force");
    let summary = bench.stop();
    let s = &summary["result"]["scheduler"];
    assert_eq!(s["refused_changes"], files.len() as u64, "{s}");
    assert_eq!(s["swaps"], 1, "{s}");
    assert_eq!(s["final_controller"], "impedance_force", "{s}");
}
