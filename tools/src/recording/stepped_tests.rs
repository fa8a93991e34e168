use super::*;
use backdrive_core::config::Experiment;
use std::path::Path;

/// A recording of a run in `mode` that stepped `stepped` (cycles in order) out of `0..n`:
/// every sample, a command and loop_stats for each stepped cycle, `skipped` from the gaps.
fn recording(mode: Mode, n: u64, stepped: &[u64]) -> Recording {
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/proposed.ron");
    let mut exp = Experiment::load(&cfg).unwrap();
    exp.mode = mode;
    let mut rec = Recording::default();
    rec.metadata.insert(
        "backdrive".into(),
        [("config".to_string(), exp.to_ron().unwrap())].into(),
    );
    rec.sensor = (0..n)
        .map(|cycle| SensorSample {
            cycle,
            time: cycle as f64 * 1e-4,
            ..Default::default()
        })
        .collect();
    let mut prev = None;
    for &cycle in stepped {
        let skipped = prev.map_or(0, |p: u64| cycle - p - 1) as u32;
        rec.stats.push(LoopStats {
            cycle,
            skipped,
            ..Default::default()
        });
        let mut c = ActuatorCommand {
            cycle,
            ..Default::default()
        };
        c.torque_ref[0] = cycle as f64 * 0.5;
        if cycle + 1 == n {
            c.status |= COMMAND_LAST;
        }
        rec.command.push(c);
        prev = Some(cycle);
    }
    rec.finalized = true;
    rec
}

fn cycles(s: &Stepped) -> Vec<u64> {
    s.samples.iter().map(|s| s.cycle).collect()
}

#[test]
fn a_real_time_recording_gives_the_stepped_samples_with_their_cycles_and_commands() {
    let rec = recording(Mode::Realtime, 10, &[0, 1, 3, 4, 7, 8, 9]);
    let s = stepped(&rec).unwrap();
    assert_eq!(cycles(&s), [0, 1, 3, 4, 7, 8, 9]);
    let answered: Vec<u64> = s.commands.iter().map(|c| c.cycle).collect();
    assert_eq!(answered, cycles(&s));
    assert_eq!(s.commands[2].torque_ref[0], 1.5);
    assert_eq!((s.cycles(), s.skipped()), (10, 3));
    assert_eq!(s.kind(), "realtime");
    assert_eq!(s.describe(), "real time: 7 stepped samples, 3 skipped");
}

#[test]
fn a_lockstep_recording_gives_every_sample() {
    let all: Vec<u64> = (0..6).collect();
    let s = stepped(&recording(Mode::Lockstep, 6, &all)).unwrap();
    assert_eq!(cycles(&s), all);
    assert_eq!(s.skipped(), 0);
    assert_eq!(s.describe(), "lockstep: every sample (6)");
}

#[test]
fn only_the_gapless_lockstep_prefix_with_commands_is_replayed() {
    let mut rec = recording(Mode::Lockstep, 6, &[0, 1, 2, 3, 4, 5]);
    rec.sensor.remove(3);
    assert_eq!(cycles(&stepped(&rec).unwrap()), [0, 1, 2]);
    let mut rec = recording(Mode::Lockstep, 6, &[0, 1, 2, 3, 4, 5]);
    rec.command.truncate(2);
    assert_eq!(cycles(&stepped(&rec).unwrap()), [0, 1]);
}

#[test]
fn lost_loop_stats_are_refused_naming_the_stepped_cycles() {
    let mut rec = recording(Mode::Realtime, 12, &[0, 1, 3, 4, 7, 8, 11]);
    // The recorder lost the loop_stats of cycles 3 and 8.
    rec.stats.retain(|s| s.cycle != 3 && s.cycle != 8);
    let e = stepped(&rec).unwrap_err().to_string();
    assert!(e.contains("loop_stats are incomplete"), "{e}");
    assert!(e.contains("[3, 8]"), "{e}");
}

#[test]
fn a_stepped_cycle_without_its_sample_or_command_is_refused_by_cycle() {
    let mut rec = recording(Mode::Realtime, 10, &[0, 2, 3, 5, 9]);
    rec.sensor.retain(|s| s.cycle != 5);
    rec.command.retain(|c| c.cycle != 2 && c.cycle != 3);
    let e = stepped(&rec).unwrap_err().to_string();
    assert!(
        e.contains("no sensor sample for cycles [5]")
            && e.contains("no command for cycles [2, 3]")
            && e.contains("the recorder lost them"),
        "{e}"
    );
}

#[test]
fn a_restart_that_hid_the_runs_tail_is_named_as_the_likely_cause() {
    let mut rec = recording(Mode::Realtime, 10, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]);
    // The driver died after cycle 6 and was restarted for the 3 remaining cycles: its samples
    // 0..=2 and the commands answering them are below what was recorded, so dropped.
    rec.sensor.truncate(7);
    rec.command.truncate(7);
    let e = stepped(&rec).unwrap_err().to_string();
    assert!(
        e.contains("no sensor sample for cycles [7, 8, 9]") && e.contains("restarted"),
        "{e}"
    );
}

#[test]
fn a_real_time_recording_without_loop_stats_or_its_start_is_refused() {
    let mut rec = recording(Mode::Realtime, 5, &[0, 1, 2, 3, 4]);
    rec.stats.clear();
    assert!(
        stepped(&rec)
            .unwrap_err()
            .to_string()
            .contains("no loop_stats")
    );
    let late = recording(Mode::Realtime, 5, &[0, 1, 2, 3, 4]);
    let mut late = late;
    late.stats.remove(0);
    let e = stepped(&late).unwrap_err().to_string();
    assert!(e.contains("start at cycle 1"), "{e}");
}

#[test]
fn a_truncated_real_time_recording_is_replayed_up_to_where_every_channel_has_data() {
    let mut rec = recording(Mode::Realtime, 10, &[0, 1, 3, 4, 6, 7, 8, 9]);
    rec.finalized = false;
    rec.error = Some("file ends inside a record header".into());
    // The lost last chunk took the samples from cycle 7 and the commands from cycle 8 on.
    rec.sensor.retain(|s| s.cycle < 7);
    rec.command.retain(|c| c.cycle < 8);
    assert_eq!(cycles(&stepped(&rec).unwrap()), [0, 1, 3, 4, 6]);
}

#[test]
fn a_driver_restart_is_refused_and_said_so() {
    let mut rec = recording(Mode::Realtime, 10, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]);
    // A driver restarted after cycle 4 numbers from 0: the recorder drops its commands 0..=4
    // as old and keeps 5.. for the scheduler's cycles 9..; the last one answers cycle 5.
    rec.command.truncate(6);
    rec.command[5].status |= COMMAND_LAST;
    let e = stepped(&rec).unwrap_err().to_string();
    assert!(
        e.contains("driver was restarted") && e.contains("driver cycle 5") && e.contains("cycle 9"),
        "{e}"
    );
}
