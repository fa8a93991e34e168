//! The command line's side of the control protocol: building `switch` and `set` requests from
//! arguments, and printing the scheduler's typed answers.

use crate::exit;
use backdrive_core::control::{
    Answer, ChangeDone, ControlClient, Listing, Request, Status, TaskStatus,
};
use std::path::PathBuf;

/// A switch request from a plug-in name and/or a config file, and RON parameters.
pub fn switch_request(
    plugin: Option<String>,
    params: Option<String>,
    config: Option<PathBuf>,
) -> anyhow::Result<Request> {
    let (mut plugin, mut p) = (plugin, serde_json::json!({}));
    if let Some(c) = &config {
        let exp = backdrive_plant_sim::load_experiment(c)?;
        plugin = plugin.or(Some(exp.controller.plugin.clone()));
        p = exp.controller.params.clone();
    }
    if let Some(text) = &params {
        let v = backdrive_core::config::ron_to_json(text)
            .map_err(|e| anyhow::anyhow!("--params `{text}`: {e}"))?;
        p = if v.is_null() {
            serde_json::json!({})
        } else {
            v
        };
    }
    let plugin = plugin.ok_or_else(|| anyhow::anyhow!("give a plug-in name or --config <file>"))?;
    Ok(Request::Switch { plugin, params: p })
}

/// A set request from `name=value` arguments.
pub fn set_request(assignments: &[String]) -> anyhow::Result<Request> {
    let mut m = serde_json::Map::new();
    for a in assignments {
        let (k, v) = a
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("`{a}`: expected name=value"))?;
        // NaN and inf are refused here, naming the assignment, rather than sent as strings.
        let value =
            backdrive_core::config::override_value(v).map_err(|e| anyhow::anyhow!("`{a}`: {e}"))?;
        m.insert(k.trim().to_string(), value);
    }
    Ok(Request::Set {
        params: serde_json::Value::Object(m),
    })
}

/// Sends `req` to `instance` and prints the answer (as JSON with `json`); returns the exit
/// code: [`exit::OK`] done, [`exit::REFUSED`] refused.
pub fn control_cmd(instance: &str, req: Request, json: bool) -> anyhow::Result<i32> {
    let client = ControlClient::connect(instance)?;
    let answer = client.call(&req, std::time::Duration::from_secs(10))?;
    if json {
        println!("{}", answer.to_json());
    } else {
        match &answer {
            Answer::Refused(r) => eprintln!("refused: {}", r.error),
            Answer::Status(s) => print_status(s),
            Answer::List(l) => print_listing(l),
            Answer::Done(d) => print_done(d),
        }
    }
    Ok(if answer.is_ok() {
        exit::OK
    } else {
        exit::REFUSED
    })
}

fn print_status(s: &Status) {
    let a = &s.active;
    let state = serde_json::to_value(a.state).unwrap_or_default();
    println!("instance      {}", s.instance);
    println!(
        "active        {} {} since cycle {} ({})",
        a.plugin,
        a.params,
        a.since_cycle,
        state.as_str().unwrap_or("")
    );
    // A one-task graph is the active controller above; a graph of several lists its tasks.
    if s.tasks.len() > 1 {
        for t in &s.tasks {
            println!("task          {}", task_line(t));
        }
    }
    if let Some(f) = &s.fallback {
        println!("fallback      {} {}", f.plugin, f.params);
    }
    println!(
        "loop          {} Hz {}, {} joint(s), cycle {}, {} missed deadlines",
        s.rate_hz, s.mode, s.joints, s.cycle, s.missed_deadlines
    );
    println!(
        "compute max   {:.1} µs ordinary cycles, {:.1} µs change cycles",
        s.max_compute_us, s.max_change_compute_us
    );
    println!(
        "changes       {} swaps, {} parameter changes, {} refused",
        s.swaps, s.param_changes, s.refused
    );
    let first = s
        .first_fault
        .as_ref()
        .map_or(String::new(), |(k, m)| format!("first at cycle {k}: {m}"));
    println!("faults        {} {}", s.faults, first);
}

/// One task of a graph: name, plug-in, parameters, rate and its signals (`port=signal`).
fn task_line(t: &TaskStatus) -> String {
    let signals = |m: &std::collections::BTreeMap<String, String>| {
        let v: Vec<String> = m.iter().map(|(p, s)| format!("{p}={s}")).collect();
        if v.is_empty() {
            "-".to_string()
        } else {
            v.join(" ")
        }
    };
    let state = serde_json::to_value(t.state).unwrap_or_default();
    format!(
        "{} ({}{}): {} {}, every {} phase {}, in {}, out {}",
        t.name,
        state.as_str().unwrap_or(""),
        if t.torque { ", torque" } else { "" },
        t.plugin,
        t.params,
        t.every,
        t.phase,
        signals(&t.inputs),
        signals(&t.outputs)
    )
}

fn print_listing(l: &Listing) {
    // Tasks are named only when a graph has several.
    let graph = l.loaded.iter().filter(|p| p.task.is_some()).count() > 1;
    for p in &l.loaded {
        let state = serde_json::to_value(p.state).unwrap_or_default();
        let task = match (&p.task, graph) {
            (Some(t), true) => format!("  task `{t}`"),
            _ => String::new(),
        };
        println!(
            "loaded     {:<18} {}  {}{task}",
            p.plugin,
            state.as_str().unwrap_or(""),
            p.file.display()
        );
    }
    for p in l.available.iter().filter(|p| !p.fixture) {
        println!("available  {:<18} {}  {}", p.name, p.abi, p.file.display());
    }
    let fixtures = l.available.iter().filter(|p| p.fixture).count();
    if fixtures > 0 {
        println!("({fixtures} test fixtures `test_*` not shown; `--json` lists them, marked)");
    }
}

fn print_done(d: &ChangeDone) {
    let asked = d
        .requested_cycle
        .map_or(String::new(), |c| format!(" (requested at cycle {c})"));
    println!(
        "done: {} {} active from cycle {}{asked}",
        d.plugin, d.params, d.active_cycle
    );
}
