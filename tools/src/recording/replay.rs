//! Replaying a recording: the driver that publishes recorded samples in place of the plant
//! (the samples the controller stepped on, [`super::stepped`]), the recorded changes as a
//! schedule, and the comparison of replayed with recorded commands.

use super::reader::Recording;
use super::schema::{bytes_of, from_bytes};
use anyhow::{Context, bail};
use backdrive_core::sample::{ActuatorCommand, GroundTruth, SensorSample};
use std::path::Path;

/// Replay driver: publishes recorded samples in place of the plant, each with its recorded
/// cycle number (a real-time recording's have gaps where the loop skipped samples).
pub struct ReplayBackend {
    samples: Vec<SensorSample>,
    /// Commands received, in the order of the samples.
    pub commands: Vec<ActuatorCommand>,
}

impl ReplayBackend {
    /// A driver replaying `samples`, the driver's k-th exchange publishing `samples[k]`.
    pub fn new(samples: Vec<SensorSample>) -> Self {
        let n = samples.len();
        Self {
            samples,
            commands: vec![ActuatorCommand::default(); n],
        }
    }
}

impl backdrive_core::driver::Backend for ReplayBackend {
    fn sense(&mut self, index: u64, _time: f64) -> (SensorSample, Option<GroundTruth>) {
        let mut s = self.samples[index as usize];
        s.status &= !backdrive_core::sample::SENSOR_LAST; // the driver sets it itself
        (s, None)
    }
    fn actuate(&mut self, index: u64, cmd: &ActuatorCommand) {
        if let Some(c) = self.commands.get_mut(index as usize) {
            *c = *cmd;
        }
    }
    fn advance(&mut self, _dt: f64) {}
}

/// Hidden `backdrive replay-driver`: runs the replay backend in lockstep over the stepped
/// samples of cycles `0..exp.cycles()`, writes the commands it got.
pub fn replay_driver(
    config: &Path,
    recording: &Path,
    instance: &str,
    commands_out: &Path,
) -> anyhow::Result<()> {
    let exp = backdrive_plant_sim::load_experiment(config)?;
    let r = Recording::read(recording)?;
    let n = exp.cycles();
    let stepped = super::stepped(&r).with_context(|| recording.display().to_string())?;
    let samples: Vec<SensorSample> = stepped
        .samples
        .into_iter()
        .take_while(|s| s.cycle < n)
        .collect();
    if samples.last().map(|s| s.cycle + 1) != Some(n) {
        bail!(
            "{}: the stepped samples end before cycle {}, the replay needs cycles up to it",
            recording.display(),
            n - 1
        );
    }
    // The scheduler counts the run's cycles (`n`, gaps included); this driver counts exchanges.
    let mut own = exp.clone();
    own.duration_s = samples.len() as f64 / exp.rate_hz;
    let mut b = ReplayBackend::new(samples);
    let report = backdrive_core::driver::run_driver(
        &mut b,
        &own,
        instance,
        &format!(
            "{}{instance}",
            backdrive_core::transport::REPLAY_NODE_PREFIX
        ),
    )?;
    let mut out =
        Vec::with_capacity(report.cycles as usize * std::mem::size_of::<ActuatorCommand>());
    for c in &b.commands[..report.cycles as usize] {
        out.extend_from_slice(bytes_of(c));
    }
    std::fs::write(commands_out, out)
        .with_context(|| format!("cannot write {}", commands_out.display()))?;
    Ok(())
}

/// Reads the commands file of a replay driver.
pub fn read_commands(path: &Path) -> anyhow::Result<Vec<ActuatorCommand>> {
    let b = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(b.chunks_exact(std::mem::size_of::<ActuatorCommand>())
        .filter_map(from_bytes)
        .collect())
}

/// Recorded swaps and parameter changes as a schedule for the replay.
pub fn schedule_from_events(
    events: &[serde_json::Value],
) -> Vec<backdrive_core::config::ScheduledChange> {
    use backdrive_core::config::{Change, ControllerConfig, ScheduledChange};
    use backdrive_core::control::{Event, EventRecord};
    let mut out = Vec::new();
    for e in events {
        // Refusals, faults and lines this version cannot read are not changes to re-apply.
        let Ok(EventRecord { cycle, event }) = serde_json::from_value::<EventRecord>(e.clone())
        else {
            continue;
        };
        // A change of one graph task names it and is replayed on that task.
        let (change, task) = match event {
            Event::Switch {
                plugin,
                params,
                task,
            } => (Change::Switch(ControllerConfig { plugin, params }), task),
            Event::Set { params, task, .. } => (Change::Set(params), task),
            _ => continue,
        };
        if cycle > 0 {
            out.push(ScheduledChange {
                cycle,
                change,
                task,
            });
        }
    }
    out
}

/// Compares replayed torque commands with recorded ones: (cycles compared, first cycle whose
/// value differs, max |Δ torque_ref|, every bit equal). −0.0 and +0.0 count as the same value.
pub fn compare_commands(
    recorded: &[ActuatorCommand],
    replayed: &[ActuatorCommand],
) -> (usize, Option<u64>, f64, bool) {
    let n = recorded.len().min(replayed.len());
    let mut first = None;
    let mut max = 0.0f64;
    let mut bits = true;
    for k in 0..n {
        let (a, b) = (&recorded[k], &replayed[k]);
        for (x, y) in a.torque_ref.iter().zip(&b.torque_ref) {
            bits &= x.to_bits() == y.to_bits();
            let same = x == y || (x.is_nan() && y.is_nan());
            if !same {
                first.get_or_insert(a.cycle);
                max = max.max((x - y).abs());
            }
        }
    }
    (n, first, max, bits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use backdrive_core::config::Change;

    fn command(cycle: u64, torque: f64) -> ActuatorCommand {
        let mut c = ActuatorCommand {
            cycle,
            ..Default::default()
        };
        c.torque_ref[0] = torque;
        c
    }

    #[test]
    fn equal_commands_compare_bit_identical() {
        let a = [command(0, 0.5), command(1, -1.25)];
        assert_eq!(compare_commands(&a, &a), (2, None, 0.0, true));
    }

    #[test]
    fn signed_zeros_are_equal_but_not_bit_identical() {
        let (n, first, max, bits) = compare_commands(
            &[command(0, 0.0), command(1, f64::NAN)],
            &[command(0, -0.0), command(1, f64::NAN)],
        );
        assert_eq!((n, first, bits), (2, None, false));
        assert_eq!(max, 0.0);
    }

    #[test]
    fn first_difference_and_largest_are_reported() {
        let rec = [command(0, 1.0), command(1, 2.0), command(2, 3.0)];
        let rep = [command(0, 1.0), command(1, 2.5), command(2, 1.0)];
        let (n, first, max, bits) = compare_commands(&rec, &rep);
        assert_eq!((n, first, bits), (3, Some(1), false));
        assert_relative_eq!(max, 2.0);
    }

    #[test]
    fn a_shorter_replay_is_compared_over_its_length() {
        let rec = [command(0, 1.0), command(1, 2.0)];
        assert_eq!(compare_commands(&rec, &rec[..1]).0, 1);
    }

    #[test]
    fn swaps_and_sets_become_the_schedule_and_other_events_do_not() {
        let events: Vec<serde_json::Value> = vec![
            serde_json::json!({"cycle": 0, "kind": "switch", "detail": {"plugin": "a", "params": {}}}),
            serde_json::json!({"cycle": 10, "kind": "switch", "detail": {"plugin": "pd", "params": {"k_p": 2.0}}}),
            serde_json::json!({"cycle": 20, "kind": "refused", "detail": {"reason": "x"}}),
            serde_json::json!({"cycle": 30, "kind": "set", "detail": {"plugin": "pd", "params": {"k_d": 0.5}}}),
            serde_json::json!({"cycle": 40, "kind": "fault", "detail": {"error": "panic", "fallback": false}}),
        ];
        let s = schedule_from_events(&events);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].cycle, 10);
        match &s[0].change {
            Change::Switch(c) => {
                assert_eq!(c.plugin, "pd");
                assert_eq!(c.params, serde_json::json!({"k_p": 2.0}));
            }
            other => panic!("expected a switch, got {other:?}"),
        }
        assert_eq!(s[1].cycle, 30);
        assert_eq!(s[1].change, Change::Set(serde_json::json!({"k_d": 0.5})));
        assert_eq!((s[0].task.as_deref(), s[1].task.as_deref()), (None, None));
    }

    #[test]
    fn a_recorded_task_change_is_scheduled_for_that_task() {
        let events: Vec<serde_json::Value> = vec![
            serde_json::json!({"cycle": 12, "kind": "set", "detail": {"plugin": "impedance_law", "params": {"k_p": 4.0}, "task": "law"}}),
            serde_json::json!({"cycle": 40, "kind": "switch", "detail": {"plugin": "dob", "params": {}, "task": "observer"}}),
        ];
        let s = schedule_from_events(&events);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].cycle, s[0].task.as_deref()), (12, Some("law")));
        assert_eq!(s[0].change, Change::Set(serde_json::json!({"k_p": 4.0})));
        assert_eq!((s[1].cycle, s[1].task.as_deref()), (40, Some("observer")));
        assert!(matches!(&s[1].change, Change::Switch(c) if c.plugin == "dob"));
    }

    #[test]
    fn commands_file_round_trips() {
        let p = tempfile::NamedTempFile::new().unwrap().into_temp_path();
        let cmds = [command(0, 1.5), command(1, -2.0)];
        let bytes: Vec<u8> = cmds.iter().flat_map(|c| bytes_of(c).to_vec()).collect();
        std::fs::write(&p, bytes).unwrap();
        let back = read_commands(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].cycle, 1);
        assert_eq!(back[1].torque_ref[0], -2.0);
    }
}
