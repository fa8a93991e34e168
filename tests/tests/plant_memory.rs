//! The plant simulator's memory does not grow with the run (issue 10): a lockstep run many
//! times longer peaks at the same resident memory (`peak_rss_kib`, the simulator's VmHWM, in
//! its summary), without a trace and with one streamed to its writer thread.
//!
//! Lockstep keeps the cycle count exact whatever the machine's load; no time is asserted.

use backdrive_e2e::*;

/// Slack for the allocator and lazily touched pages [KiB]. Keeping every row, as the
/// simulator once did, costs 104 B a cycle: ≥ 27 MiB over the extra cycles of either pair.
const SLACK_KIB: u64 = 2048;

/// The plant's cycles and peak RSS of the paper's uncontrolled run for `duration_s`.
fn peak(duration_s: f64, extra: &[&str]) -> (u64, u64) {
    let d = format!("duration_s={duration_s}");
    let mut args = vec!["--mode", "lockstep", "--set", &d];
    args.extend_from_slice(extra);
    let v = run_json("paper/none.ron", &args);
    let plant = &v["result"]["plant"];
    let kib = plant["peak_rss_kib"]
        .as_u64()
        .unwrap_or_else(|| panic!("no peak_rss_kib in the plant's summary: {plant}"));
    (plant["cycles"].as_u64().unwrap(), kib)
}

fn assert_bounded(short: (u64, u64), long: (u64, u64), what: &str) {
    eprintln!(
        "{what}: {} cycles peak {} KiB, {} cycles peak {} KiB",
        short.0, short.1, long.0, long.1
    );
    assert!(
        long.1 <= short.1 + SLACK_KIB,
        "{what}: the plant simulator peaked at {} KiB over {} cycles but {} KiB over {}",
        long.1,
        long.0,
        short.1,
        short.0
    );
    assert!(short.1 > 0);
}

#[test]
fn plant_memory_without_a_trace_does_not_grow_with_the_run() {
    let short = peak(3.0, &[]);
    let long = peak(30.0, &[]);
    assert_eq!((short.0, long.0), (30_000, 300_000));
    assert_bounded(short, long, "no trace");
}

/// With a trace, the rows queue for the writer thread in a bounded ring (65 536 rows): both
/// runs are longer than the ring, so both have touched all of it.
#[test]
fn plant_memory_with_a_streamed_trace_does_not_grow_with_the_run() {
    let dir = scratch("memory");
    let trace = dir.join("t.csv");
    let t = ["--trace", trace.to_str().unwrap()];
    let short = peak(7.0, &t);
    let long = peak(35.0, &t);
    assert_eq!((short.0, long.0), (70_000, 350_000));
    // The trace is complete: a header and one line per cycle.
    let file = std::io::BufReader::new(std::fs::File::open(&trace).unwrap());
    let lines = std::io::BufRead::lines(file).count() as u64;
    assert_eq!(lines, long.0 + 1);
    assert_bounded(short, long, "streamed trace");
}
