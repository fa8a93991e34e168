//! The command line's conventions: `-` is stdout, JSON errors with `--json`, one exit code
//! per meaning, shell completions and a man page.

use backdrive_e2e::*;

#[test]
fn trace_dash_is_stdout_and_the_summary_moves_to_stderr() {
    let cwd = scratch("trace-dash");
    let cfg = config("paper/proposed.ron");
    let inst = instance("dash");
    let mut c = backdrive(&[
        "run",
        cfg.to_str().unwrap(),
        "--trace",
        "-",
        "--instance",
        &inst,
    ]);
    c.current_dir(&cwd);
    let out = Reaped::spawn(c).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let mut lines = out.stdout.lines();
    assert!(lines.next().unwrap().starts_with("t,theta_m,theta_l,"));
    assert_eq!(lines.count(), 5000, "one row per cycle of 0.5 s at 10 kHz");
    assert!(
        out.stderr.contains("backlash       max |Δθ|"),
        "{}",
        out.stderr
    );
    assert!(
        !cwd.join("-").exists(),
        "a file named - was created instead"
    );
    // Both on stdout cannot work: refused before anything starts.
    let out = Reaped::spawn(backdrive(&[
        "run",
        cfg.to_str().unwrap(),
        "--trace",
        "-",
        "--json",
    ]))
    .wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        out.stderr.contains("--trace - and --json"),
        "{}",
        out.stderr
    );
}

#[test]
fn with_json_an_error_is_json_on_stdout() {
    let out = Reaped::spawn(backdrive(&["run", "no/such/config.ron", "--json"])).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", out.stdout));
    assert!(
        v["error"].as_str().unwrap().contains("no/such/config.ron"),
        "{v}"
    );
    assert_eq!(v["exit_code"], 1);
    // Without --json, stdout stays empty.
    let out = Reaped::spawn(backdrive(&["run", "no/such/config.ron"])).wait(TIMEOUT);
    assert!(out.stdout.is_empty(), "{}", out.stdout);
}

#[test]
fn usage_error_failed_run_and_refused_request_have_distinct_codes() {
    let usage = Reaped::spawn(backdrive(&["run", "--no-such-flag"])).wait(TIMEOUT);
    assert_eq!(usage.status.code(), Some(2), "{}", usage.stderr);
    let bench = Bench::start("paper/proposed.ron", &["--duration", "36000"]);
    let refused = Reaped::spawn(backdrive(&[
        "set",
        "no_such_gain=1",
        "--instance",
        &bench.instance,
    ]))
    .wait(TIMEOUT);
    assert_eq!(refused.status.code(), Some(5), "{}", refused.stderr);
    let failed =
        Reaped::spawn(backdrive(&["status", "--instance", "no-such-bench-x"])).wait(TIMEOUT);
    assert_eq!(failed.status.code(), Some(1), "{}", failed.stderr);
    bench.stop();
}

#[test]
fn completions_and_man_page_are_generated() {
    let bash = Reaped::spawn(backdrive(&["completions", "bash"])).wait(TIMEOUT);
    assert!(bash.status.success());
    assert!(
        bash.stdout.contains("complete -F _backdrive"),
        "{}",
        bash.stdout
    );
    for sub in ["run", "switch", "compare", "bench"] {
        assert!(bash.stdout.contains(sub), "{sub} missing");
    }
    let man = Reaped::spawn(backdrive(&["man"])).wait(TIMEOUT);
    assert!(man.status.success());
    assert!(man.stdout.contains(".TH backdrive 1"), "{}", man.stdout);
    assert!(man.stdout.contains("SUBCOMMANDS") || man.stdout.contains("backdrive\\-run"));
}

#[test]
fn quiet_verbose_and_rust_log_set_what_goes_to_stderr() {
    let cfg = config("paper/proposed.ron");
    let run = |pre: &[&str], env: Option<&str>| {
        let inst = instance("log");
        let mut args: Vec<&str> = pre.to_vec();
        args.extend(["run", cfg.to_str().unwrap(), "--instance", &inst]);
        let mut c = backdrive(&args);
        c.env_remove("RUST_LOG");
        if let Some(v) = env {
            c.env("RUST_LOG", v);
        }
        let out = Reaped::spawn(c).wait(TIMEOUT);
        assert!(out.status.success(), "{pre:?}: {}", out.stderr);
        assert!(
            out.stdout.contains("backlash       max |Δθ|"),
            "the result is always printed"
        );
        out.stderr
    };
    let plain = run(&[], None);
    assert!(plain.starts_with("backdrive: running "), "{plain}");
    let quiet = run(&["-q"], None);
    assert!(!quiet.contains("running"), "{quiet}");
    let verbose = run(&["-v"], None);
    assert!(
        verbose.contains(" INFO ") && verbose.contains("backdrive: running"),
        "{verbose}"
    );
    let by_env = run(&[], Some("warn"));
    assert!(!by_env.contains("running"), "{by_env}");
}
