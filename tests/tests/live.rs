//! `run --live`: a real WebSocket client speaking Foxglove's protocol
//! (tests/python/live_client.py, `websockets` in the venv of tests/src/venv.rs) subscribes to
//! the live view of a real-time run, decodes its `cdr` messages, and finds in them the values
//! of the run's trace, cycle by cycle; a parameter it sets through Foxglove's `setParameters`
//! takes effect in the trace at the cycle of its event, a refused one comes back as an error
//! status, and the `switch` service answers a refusal as the call's failure. On a three-axis
//! bench every joint's fields (`_j`) equal the trace's `_j` columns by cycle, with each axis'
//! ε taken from the bench's status.

use approx::assert_relative_eq;
use backdrive_e2e::*;
use serde_json::Value;
use std::path::Path;

/// A port nobody listens on now (bound once by us, then released).
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().unwrap().port()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number `{key}` in {v}"))
}

/// Equal but for the last bit (serde_json parses the client's exact JSON floats to ±1 ulp).
fn close(a: f64, b: f64) {
    assert_relative_eq!(a, b, max_relative = 1e-12, epsilon = 1e-300);
}

fn cycle(v: &Value) -> usize {
    v["cycle"]
        .as_u64()
        .unwrap_or_else(|| panic!("no cycle in {v}")) as usize
}

/// The real-time tests here run one at a time: two real-time benches with their live views
/// and clients on a loaded 2-core machine starve each other's clients.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn a_foxglove_client_sees_the_trace_and_sets_a_parameter_that_takes_effect() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("live");
    let csv = dir.join("trace.csv");
    let addr = format!("127.0.0.1:{}", free_port());
    let inst = instance("live");
    let cfg = config("examples/damper.ron");
    // The venv first: installing it may take longer than the run.
    venv::python();
    // Damping 0 until the client sets it: the torque is exactly 0 before the change's cycle.
    // The load torque stays on, so the motor keeps turning whenever the change comes.
    let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--instance", &inst];
    args.extend(realtime_1khz(&[
        "--set",
        "controller.params.b=0.0",
        "--set",
        "disturbance.step.end_s=600.0",
        "--duration",
        "600",
        "--trace",
        csv.to_str().unwrap(),
        "--live",
        &addr,
    ]));
    let run = Reaped::spawn(backdrive(&args));
    let url = format!("ws://{addr}");
    let args = [url.as_str(), "b", "0.01", "-1"].map(Path::new);
    let client = venv::run_script("live_client.py", &args);
    // Runs until the client is done however long a cold start takes it, then is stopped.
    run.signal(libc::SIGTERM);
    let out = run.wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(130), "run failed: {}", out.stderr);
    assert!(client.status.success(), "client: {}", client.stderr);
    let seen: Value = serde_json::from_str(client.stdout.trim())
        .unwrap_or_else(|e| panic!("client output ({e}): {}", client.stdout));
    assert!(
        seen["closed"].is_null(),
        "the run ended before the client was done: {seen}"
    );
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    for topic in ["/backdrive/truth", "/backdrive/live", "/backdrive/events"] {
        let c = &seen["channels"][topic];
        assert_eq!(
            (&c["encoding"], &c["schemaEncoding"]),
            (&"cdr".into(), &"ros2msg".into()),
            "{topic}: {c}"
        );
    }
    // The trace has one row per cycle from cycle 0.
    let log = &seen["channels"]["/backdrive/log"];
    assert_eq!(
        (&log["encoding"], &log["schemaName"]),
        (&"protobuf".into(), &"foxglove.Log".into()),
        "{log}"
    );
    let col = |name| column(&csv, name);
    let (t, dtheta, omega_l, omega_model, torque) = (
        col("t"),
        col("dtheta"),
        col("omega_l"),
        col("omega_model"),
        col("torque_ref"),
    );

    // Ground truth: every decoded value is the trace's at that cycle.
    let truth = seen["truth"].as_array().unwrap();
    assert!(truth.len() >= 25, "{} truth messages", truth.len());
    for m in truth {
        let k = cycle(m);
        close(f(m, "time"), t[k]);
        close(f(m, "theta_m") - f(m, "theta_l"), dtheta[k]);
        close(f(m, "omega_l"), omega_l[k]);
        close(f(m, "omega_model"), omega_model[k]);
    }
    // Decimated to --rate (50 Hz of a 1 kHz loop): each cycle once, 20 cycles apart on
    // average. The view's clock is the wall's, so a bench the host stalls between two shows
    // may have advanced fewer; a fourth of the nominal gap still tells decimation from a
    // stream of every cycle.
    for w in truth.windows(2) {
        assert!(cycle(&w[1]) > cycle(&w[0]), "{} then {}", w[0], w[1]);
    }
    let span = cycle(truth.last().unwrap()) - cycle(&truth[0]);
    let mean_gap = span as f64 / (truth.len() - 1) as f64;
    assert!(mean_gap >= 5.0, "{mean_gap} cycles between shows");
    // The derived view: Δθ with ±ε of the config, ω_L and the model's, the cycle's torque.
    let live = seen["live"].as_array().unwrap();
    assert!(live.len() >= 25, "{} live messages", live.len());
    for m in live {
        let k = cycle(m);
        close(f(m, "dtheta"), dtheta[k]);
        assert_eq!((f(m, "eps_upper"), f(m, "eps_lower")), (6.0e-3, -6.0e-3));
        close(f(m, "omega_l"), omega_l[k]);
        close(f(m, "omega_model"), omega_model[k]);
        close(f(m, "torque_ref"), torque[k]);
        assert!(f(m, "lateness_us") >= 0.0, "{m}");
        assert!(
            m["dtheta_1"].is_null(),
            "a one-joint bench has no joint 1: {m}"
        );
    }
    let commands = seen["command"].as_array().unwrap();
    assert!(commands.len() >= 25, "{} command messages", commands.len());
    for m in commands {
        close(f(m, "torque_ref"), torque[cycle(m)]);
    }

    // The parameters, the set through Foxglove and its effect in the trace.
    let answers = &seen["answers"];
    assert_eq!(answers["get"]["b"], 0.0, "{answers}");
    assert_eq!(answers["set"]["b"], 0.01, "{answers}");
    let events = seen["events"].as_array().unwrap();
    let set = events
        .iter()
        .find(|e| e["kind"] == "set")
        .expect("a set event");
    assert_eq!(set["detail"]["params"]["b"], 0.01, "{set}");
    let c = cycle(set);
    assert!(
        torque[..c].iter().all(|&x| x == 0.0),
        "torque before cycle {c}"
    );
    // From then on T_M* = −b·ω_M (the damper's velocity estimate: compare the median).
    let omega_m = col("omega_m");
    let mut ratio: Vec<f64> = (c + 10..c + 210).map(|k| torque[k] / omega_m[k]).collect();
    ratio.sort_by(f64::total_cmp);
    assert_relative_eq!(ratio[100], -0.01, max_relative = 0.2);
    // A refused set: the value in effect is echoed, the reason comes as an error status.
    assert_eq!(answers["bad"]["b"], 0.01, "{answers}");
    let errors: Vec<&Value> = seen["status"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["level"] == 2)
        .collect();
    assert_eq!(errors.len(), 1, "{seen}");
    let msg = errors[0]["message"].as_str().unwrap();
    assert!(msg.contains("refused") && msg.contains("`b`"), "{msg}");
    // The switch service: a plug-in that does not exist is refused, naming it.
    let failure = answers["switch"]["failure"].as_str().unwrap_or_default();
    assert!(failure.contains("no_such_plugin"), "{answers}");
}

/// `backdrive live` for an instance, started before its bench: the ready line it prints.
fn start_live(inst: &str) -> (Reaped, String) {
    let mut live = Reaped::spawn(backdrive(&[
        "live",
        "--instance",
        inst,
        "--addr",
        "127.0.0.1:0",
    ]));
    // Byte by byte, so nothing after the line is read away from `Reaped::wait`.
    let out = live.0.as_mut().unwrap().stdout.as_mut().unwrap();
    let mut line = Vec::new();
    let mut byte = [0u8];
    while std::io::Read::read(out, &mut byte).unwrap_or(0) == 1 && byte[0] != b'\n' {
        line.push(byte[0]);
    }
    (live, String::from_utf8_lossy(&line).into_owned())
}

#[test]
fn a_stopped_live_view_neither_blocks_nor_changes_a_lockstep_run() {
    let dir = scratch("live-stopped");
    let (plain, watched) = (dir.join("plain.csv"), dir.join("watched.csv"));
    let inst = instance("live-stopped");
    let (live, line) = start_live(&inst);
    let url = line.trim().strip_prefix("live: ws://127.0.0.1:");
    let port: u16 = url.and_then(|p| p.parse().ok()).unwrap_or(0);
    assert_ne!(port, 0, "ready line {line:?}");
    // Subscribed and then frozen: 5000 cycles overflow its 2048-deep buffers.
    live.signal(libc::SIGSTOP);
    let cfg = config("paper/proposed.ron");
    for (csv, instance) in [(&watched, inst.clone()), (&plain, instance("live-plain"))] {
        let (cfg, csv) = (cfg.to_str().unwrap(), csv.to_str().unwrap());
        let args = [
            "run",
            cfg,
            "--json",
            "--instance",
            &instance,
            "--trace",
            csv,
        ];
        let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
        assert!(out.status.success(), "{instance}: {}", out.stderr);
    }
    assert_eq!(
        std::fs::read(&watched).unwrap(),
        std::fs::read(&plain).unwrap(),
        "the trace with a (stopped) live view differs"
    );
    live.signal(libc::SIGCONT);
    live.signal(libc::SIGTERM);
    let out = live.wait(TIMEOUT);
    assert!(
        out.status.success(),
        "live ended {}: {}",
        out.status,
        out.stderr
    );
}

/// ε of configs/examples/three_axes.ron's axes [rad].
const THREE_AXES_EPS: [f64; 3] = [6.0e-3, 3.0e-3, 10.0e-3];

#[test]
fn every_joint_of_a_three_axis_bench_is_in_the_live_view_with_its_eps() {
    let dir = scratch("live-axes");
    let csv = dir.join("trace.csv");
    venv::python();
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    // The bench runs until stopped, so a client slow to connect on a loaded machine still
    // sees it.
    let trace = csv.to_str().unwrap();
    let bench = Bench::start(
        "examples/three_axes.ron",
        &realtime_1khz(&["--duration", "600", "--trace", trace]),
    );
    // Standalone and without --config: ε comes from the bench's status.
    let (live, line) = start_live(&bench.instance);
    let url = line
        .trim()
        .strip_prefix("live: ")
        .unwrap_or_default()
        .to_string();
    assert!(url.starts_with("ws://"), "ready line {line:?}");
    let client = venv::run_script("live_client.py", &[&url, "--watch", "40"].map(Path::new));
    live.signal(libc::SIGTERM);
    let live_out = live.wait(TIMEOUT);
    bench.stop();
    assert!(client.status.success(), "client: {}", client.stderr);
    assert!(live_out.status.success(), "live: {}", live_out.stderr);
    let seen: Value = serde_json::from_str(client.stdout.trim())
        .unwrap_or_else(|e| panic!("client output ({e}): {}", client.stdout));
    let msgs = seen["live"].as_array().unwrap();
    assert!(msgs.len() >= 40, "{} live messages: {seen}", msgs.len());
    let mut with_eps = 0;
    for (j, eps) in THREE_AXES_EPS.into_iter().enumerate() {
        let suffix = if j == 0 {
            String::new()
        } else {
            format!("_{j}")
        };
        let name = |base: &str| format!("{base}{suffix}");
        let col = |base: &str| column(&csv, &name(base));
        let (dtheta, omega_l, omega_model) = (col("dtheta"), col("omega_l"), col("omega_model"));
        let (torque_ref, torque_motor) = (col("torque_ref"), col("torque_motor"));
        for m in msgs {
            let k = cycle(m);
            close(f(m, &name("dtheta")), dtheta[k]);
            close(f(m, &name("omega_l")), omega_l[k]);
            close(f(m, &name("omega_model")), omega_model[k]);
            close(f(m, &name("torque_ref")), torque_ref[k]);
            close(f(m, &name("torque_motor")), torque_motor[k]);
            // Unknown (null) only until the bench's first status answer.
            if !m[name("eps_upper")].is_null() {
                assert_eq!(
                    (f(m, &name("eps_upper")), f(m, &name("eps_lower"))),
                    (eps, -eps)
                );
                with_eps += 1;
            }
        }
    }
    assert!(
        with_eps >= 3 * 30,
        "ε known in only {with_eps} joint values"
    );
    assert!(msgs.iter().all(|m| m["dtheta_3"].is_null()), "no joint 3");
    // Joints differ (their backlash and load torques do), so no joint's field is joint 0's.
    let last = msgs.last().unwrap();
    assert_ne!(f(last, "dtheta_2"), f(last, "dtheta"), "{last}");
}
