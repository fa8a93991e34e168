//! `bench.json` (the [`Bench`] as it is) and `bench.md` (one table per figure, also printed).

use super::Bench;
use anyhow::Context;
use std::fmt::Write as _;
use std::path::Path;

/// Writes `bench.json` and `bench.md` into `out`.
pub fn write(b: &Bench, md: &str, out: &Path) -> anyhow::Result<()> {
    let json = out.join("bench.json");
    std::fs::write(&json, serde_json::to_string_pretty(b)? + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    let mdf = out.join("bench.md");
    std::fs::write(&mdf, md).with_context(|| format!("cannot write {}", mdf.display()))?;
    Ok(())
}

/// The tables of every figure.
pub fn markdown(b: &Bench) -> String {
    let mut s = String::new();
    let mode = if b.quick { " --quick" } else { "" };
    let _ = writeln!(
        s,
        "# backdrive bench{mode}\n\nbackdrive {}, scenario {}, middleware figures driven by `{}`, \
         {:.1} s in all. Distributions are p50 / p99 / p99.9 / max.\n",
        b.version, b.scenario_config, b.loop_driver, b.bench_wall_s
    );
    transport(&mut s, b);
    realtime(&mut s, b);
    plugin(&mut s, b);
    plant(&mut s, b);
    scenario(&mut s, b);
    swap(&mut s, b);
    machine(&mut s, b);
    super::graph::markdown(&mut s, &b.graph);
    s
}

fn transport(s: &mut String, b: &Bench) {
    let f = &b.loop_vs_transport;
    let _ = writeln!(
        s,
        "## 1. loop_vs_transport\n\nFull lockstep loop (`{}` driver, `none`) cycle time vs raw iceoryx2 \
         ping-pong round trip, {} / {} B payloads, {} runs of each interleaved and pooled (quantiles are 25 ns buckets below 20 µs, 0.5 µs above; minima exact). \
         The ratios are against the ping-pong on iceoryx2's default settings; `ratio_p50_qos` is the same ping-pong on the loop's settings (services that take the recorder's deep buffers) over the defaults, `ratio_p50_same_qos` the loop over it.\n\n\
         | wait | raw µs | raw, loop's settings µs | loop µs | ratio_min | ratio_p50 | ratio_p99 | ratio_p50_qos | ratio_p50_same_qos | goal ratio_p50 ≤ 1.3 |\n|---|---|---|---|---|---|---|---|---|---|",
        f.driver, f.payload_bytes.0, f.payload_bytes.1, f.slices
    );
    for r in &f.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
            r.wait,
            r.raw_us.show(1),
            r.raw_loop_qos_us.show(1),
            r.loop_us.show(1),
            r.ratios.ratio_min,
            r.ratios.ratio_p50,
            r.ratios.ratio_p99,
            r.ratio_p50_qos,
            r.ratio_p50_same_qos,
            r.goal.word()
        );
    }
    s.push('\n');
}

fn realtime(s: &mut String, b: &Bench) {
    let f = &b.realtime;
    let _ = writeln!(
        s,
        "## 2. realtime\n\nLateness at the scheduler (`{}` driver, `none`) vs a bare timer loop, {} s of each per row, \
         in {} alternating runs of each (pooled; misses listed per run). \
         RT options: {}.\n\n| rate | load | RT | bare lateness µs | bare missed | loop lateness µs | loop missed | ratio_missed_loop_to_bare | ratio_p99 | driver tick lateness µs | ratio_p99_loop_to_driver | excess_p99_us |\n|---|---|---|---|---|---|---|---|---|---|---|---|",
        f.driver,
        f.run_s,
        f.rows.first().map_or(0, |r| r.slices),
        f.rt_options_error
            .as_deref()
            .map_or_else(|| f.rt_on.join(" "), |e| format!("unavailable ({e})"))
    );
    for r in &f.rows {
        let _ = writeln!(
            s,
            "| {} Hz | {} | {} | {} | {} ({:.3} %) {:?} | {} | {} ({:.3} %) {:?} | {:.2} | {:.2} | {} | {:.2} | {:.1} |",
            r.rate_hz,
            r.load,
            if r.rt_options { "yes" } else { "no" },
            r.bare_lateness_us.show(1),
            r.bare_missed,
            r.bare_missed_pct,
            r.bare_missed_per_slice,
            r.loop_lateness_us.show(1),
            r.loop_missed,
            r.loop_missed_pct,
            r.loop_missed_per_slice,
            r.ratio_missed_loop_to_bare,
            r.ratios.ratio_p99,
            r.driver_tick_lateness_us.show(1),
            r.ratio_p99_loop_to_driver,
            r.excess_p99_us
        );
    }
    let p = &f.proposed_under_hog;
    let _ = writeln!(
        s,
        "\nProposed controller on the plant, 1 kHz under the hog: {} missed of {} ({:.3} %), max |Δθ| {:.3} mrad vs ε {:.3} mrad ({}); the plant held the last command {} times, its own ticks were late {} µs, the samples at the scheduler {} µs.\n\
         Goals: {}; {} (the bare loop's floor in that row: {:.3} %, {} the goal); {}.\n",
        p.missed,
        p.cycles,
        p.missed_pct,
        p.max_abs_dtheta_mrad,
        p.backlash_eps_mrad,
        if p.within_backlash {
            "inside"
        } else {
            "OUTSIDE"
        },
        p.plant_commands_missed,
        p.plant_tick_lateness_us.show(1),
        p.loop_lateness_us.show(1),
        f.goal_idle_ratio_p99,
        f.goal_hog_missed_pct,
        f.hog_1k_bare_missed_pct,
        if f.goal_hog_above_floor {
            "within"
        } else {
            "above"
        },
        f.goal_within_backlash
    );
}

fn plugin(s: &mut String, b: &Bench) {
    let f = &b.plugin_overhead_ns;
    let _ = writeln!(
        s,
        "## 3. plugin_overhead_ns\n\nOne step through the ABI vs linked statically, ns per step (batches of {}).\n\n\
         | plug-in | ABI ns | static ns | overhead ns | ratio_p50 | goal ≤ 5 ns |\n|---|---|---|---|---|---|",
        f.batch
    );
    for r in &f.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.2} | {} |",
            r.plugin,
            r.abi_ns.show(1),
            r.static_ns.show(1),
            r.overhead_ns,
            r.ratio_p50,
            r.goal.word()
        );
    }
    s.push('\n');
}

fn plant(s: &mut String, b: &Bench) {
    let _ = writeln!(
        s,
        "## 4. plant_ns_per_period\n\n| rate | substeps | ns per period | ratio_to_period |\n|---|---|---|---|"
    );
    for r in &b.plant_ns_per_period.rows {
        let _ = writeln!(
            s,
            "| {} Hz | {} | {} | {:.4} |",
            r.rate_hz,
            r.substeps,
            r.ns.show(0),
            r.ratio_to_period
        );
    }
    s.push('\n');
}

fn scenario(s: &mut String, b: &Bench) {
    let f = &b.scenario;
    let _ = writeln!(
        s,
        "## 5. scenario\n\n{} runs of {} cycles ({} s simulated), process start included: wall {} ms, loop alone {} ms; \
         real-time factor {:.1}, wall/loop {:.2}. Goal {}.\n",
        f.runs,
        f.cycles,
        f.simulated_s,
        f.wall_ms.show(1),
        f.loop_wall_ms.show(1),
        f.ratio_real_time,
        f.ratio_wall_to_loop,
        f.goal
    );
}

fn swap(s: &mut String, b: &Bench) {
    let f = &b.swap;
    let _ = writeln!(
        s,
        "## 6. swap\n\n{} swaps and {} sets requested at {} Hz real time ({} applied, {} sets, {} refused) over {} cycles: \
         {} missed deadlines; change-cycle compute {} µs vs ordinary {} µs, ratio_max {:.2}. \
         Goals: {}; {}; {}.\n\n{}",
        f.swaps_requested,
        f.sets_requested,
        f.rate_hz,
        f.swaps,
        f.sets,
        f.refused,
        f.cycles,
        f.missed_deadlines,
        f.change_compute_us.show(1),
        f.compute_us.show(1),
        f.ratio_max,
        f.goal_missed,
        f.goal_missed_caused,
        f.goal_ratio,
        attribution_table(&[&f.attribution, &f.attribution_without_rt])
    );
}

/// Change windows against quiet windows, one row per run.
fn attribution_table(runs: &[&super::swap::Attribution]) -> String {
    let mut t = "| RT options | change windows: missed / cycles | quiet windows: missed / cycles | \
                 per 1000 change / quiet | ratio_missed_change_to_quiet | missed_caused_by_changes |\n\
                 |---|---|---|---|---|---|\n"
        .to_string();
    for a in runs {
        let _ = writeln!(
            t,
            "| {} | {} / {} | {} / {} | {:.2} / {:.2} | {:.2} | {:.1} |",
            if a.with_rt_options { "yes" } else { "no" },
            a.change_window_missed,
            a.change_window_cycles,
            a.quiet_window_missed,
            a.quiet_window_cycles,
            a.missed_per_1000_change,
            a.missed_per_1000_quiet,
            a.ratio_missed_change_to_quiet,
            a.missed_caused_by_changes
        );
    }
    t
}

/// The cpuidle driver and, where it has one, its halt-polling time.
fn idle(m: &super::machine::Machine) -> String {
    let driver = if m.cpuidle_driver.is_empty() {
        "none"
    } else {
        &m.cpuidle_driver
    };
    match m.guest_halt_poll_ns {
        Some(ns) => format!("{driver}, guest halt polling {ns} ns"),
        None => driver.to_string(),
    }
}

fn machine(s: &mut String, b: &Bench) {
    let m = &b.machine;
    let _ = writeln!(
        s,
        "## 7. machine\n\n{}, {} cores, Linux {} (PREEMPT_RT: {}; preemption: {}; cpuidle: {}), isolated CPUs: {}; SCHED_FIFO available: {}, \
         mlockall available: {}; RT options used: {}\n",
        m.cpu_model,
        m.cores,
        m.kernel,
        if m.preempt_rt { "yes" } else { "no" },
        m.preemption,
        idle(m),
        if m.isolated_cpus.is_empty() {
            "none"
        } else {
            &m.isolated_cpus
        },
        m.sched_fifo_available,
        m.mlockall_available,
        m.rt_used
    );
}
