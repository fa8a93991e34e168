//! What a replay feeds: the samples the recorded controller actually stepped on, in order,
//! with their cycle numbers, and the commands it answered them with.
//!
//! * **Lockstep** recordings: every sample, cycle 0, 1, 2, … (the gapless prefix that also has
//!   commands).
//! * **Real-time** recordings: the loop skips stale samples, and the controller's step context
//!   (`skipped`, `interval_s = (skipped + 1)·T`) follows from the gaps between the cycles it
//!   stepped. The recording has one `loop_stats` message per stepped cycle, whose `skipped`
//!   names the previous stepped cycle too (`cycle − skipped − 1`), so a lost message is found,
//!   not guessed: the replay then refuses, naming the cycles, rather than replaying a
//!   different sequence. Replayed in lockstep with the same cycle numbers, the scheduler
//!   computes the same skipped counts and contexts, so the commands come out bit-identical.
//!
//! A driver restart (the launcher restarts a dead driver, which numbers its samples from 0
//! again) is refused: the recorder keeps each channel's cycle numbers increasing, so the
//! samples the controller stepped on after the restart are not in the file under the cycles
//! it saw them at.

use super::reader::Recording;
use anyhow::{Context, bail};
use backdrive_core::config::Mode;
use backdrive_core::sample::{ActuatorCommand, COMMAND_LAST, LoopStats, SensorSample};
use std::collections::BTreeMap;

/// The stepped sequence of a recording, ready to replay.
#[derive(Debug, Clone, Default)]
pub struct Stepped {
    /// How the recording was made (its embedded config's mode).
    pub mode: Option<Mode>,
    /// The samples the controller stepped on, in order, with their recorded cycle numbers.
    pub samples: Vec<SensorSample>,
    /// The recorded command answering each of `samples`.
    pub commands: Vec<ActuatorCommand>,
}

impl Stepped {
    /// Cycles of the run up to the last stepped one (stepped or skipped).
    pub fn cycles(&self) -> u64 {
        self.samples.last().map_or(0, |s| s.cycle + 1)
    }

    /// Samples the loop skipped between the first and the last stepped one.
    pub fn skipped(&self) -> u64 {
        self.cycles() - self.samples.len() as u64
    }

    /// `lockstep: every sample (N)` or `real time: N stepped samples, M skipped`.
    pub fn describe(&self) -> String {
        match self.mode {
            Some(Mode::Realtime) => format!(
                "real time: {} stepped samples, {} skipped",
                self.samples.len(),
                self.skipped()
            ),
            _ => format!("lockstep: every sample ({})", self.samples.len()),
        }
    }

    /// `lockstep` or `realtime`, for JSON.
    pub fn kind(&self) -> &'static str {
        match self.mode {
            Some(Mode::Realtime) => "realtime",
            _ => "lockstep",
        }
    }
}

/// Most cycles an error message lists by number.
const LISTED: usize = 10;

/// `3, 7, 9` or `3, 7, … (25 in all)`.
fn list(cycles: &[u64]) -> String {
    let shown: Vec<String> = cycles.iter().take(LISTED).map(u64::to_string).collect();
    if cycles.len() > LISTED {
        format!("{}, … ({} in all)", shown.join(", "), cycles.len())
    } else {
        shown.join(", ")
    }
}

/// The stepped sequence of `rec` (see the module doc); refuses a recording it cannot replay
/// exactly, saying why.
pub fn stepped(rec: &Recording) -> anyhow::Result<Stepped> {
    let mode = rec.experiment().ok().map(|e| e.mode);
    refuse_restart(rec)?;
    match mode {
        Some(Mode::Realtime) => realtime(rec),
        _ => Ok(lockstep(rec, mode)),
    }
}

/// Lockstep: every cycle from 0 without a gap that also has its command.
fn lockstep(rec: &Recording, mode: Option<Mode>) -> Stepped {
    let n = rec
        .sensor
        .iter()
        .zip(&rec.command)
        .enumerate()
        .take_while(|(k, (s, c))| s.cycle == *k as u64 && c.cycle == *k as u64)
        .count();
    Stepped {
        mode,
        samples: rec.sensor[..n].to_vec(),
        commands: rec.command[..n].to_vec(),
    }
}

/// The scheduler flags the command answering the run's last cycle; a recording whose loop went
/// on past it had a restarted driver (its commands carry the new driver's lower numbers).
fn refuse_restart(rec: &Recording) -> anyhow::Result<()> {
    let last_flagged = rec.command.iter().find(|c| c.status & COMMAND_LAST != 0);
    let last_stepped = rec.stats.last().map(|s| s.cycle);
    if let (Some(c), Some(l)) = (last_flagged, last_stepped)
        && l > c.cycle
    {
        bail!(
            "the driver was restarted during this run: the last command answers driver cycle {} \
             while the loop stepped up to cycle {l}. A restarted driver numbers its samples from \
             0 again and the recording keeps each channel's cycles increasing, so the samples \
             the controller saw after the restart are not in the file; replaying across a \
             driver restart is not supported",
            c.cycle
        );
    }
    Ok(())
}

/// Real time: the cycles in `loop_stats`, checked against their own `skipped` chain, each with
/// its recorded sample and command. A truncated file is replayed up to where every channel
/// still has data.
fn realtime(rec: &Recording) -> anyhow::Result<Stepped> {
    let mut stats: &[LoopStats] = &rec.stats;
    if rec.error.is_some() {
        let end = [
            rec.sensor.last().map(|s| s.cycle),
            rec.command.last().map(|c| c.cycle),
            stats.last().map(|s| s.cycle),
        ]
        .into_iter()
        .min()
        .flatten()
        .unwrap_or(0);
        stats = &stats[..stats.partition_point(|s| s.cycle <= end)];
    }
    let Some(first) = stats.first() else {
        bail!(
            "the recording is from a real-time run but has no loop_stats, so which samples the \
             controller stepped on is unknown; it cannot be replayed bit for bit"
        );
    };
    if first.cycle != 0 {
        bail!(
            "loop_stats start at cycle {}, not 0: the recorder missed the start of the run",
            first.cycle
        );
    }
    check_chain(stats)?;
    let sensor: BTreeMap<u64, &SensorSample> = rec.sensor.iter().map(|s| (s.cycle, s)).collect();
    let command: BTreeMap<u64, &ActuatorCommand> =
        rec.command.iter().map(|c| (c.cycle, c)).collect();
    let (mut samples, mut commands) = (Vec::new(), Vec::new());
    let (mut no_sample, mut no_command) = (Vec::new(), Vec::new());
    for st in stats {
        match sensor.get(&st.cycle) {
            Some(s) => samples.push(**s),
            None => no_sample.push(st.cycle),
        }
        match command.get(&st.cycle) {
            Some(c) => commands.push(**c),
            None => no_command.push(st.cycle),
        }
    }
    if !no_sample.is_empty() || !no_command.is_empty() {
        // Data missing from some cycle to the end of a complete file is no recorder loss: a
        // restarted driver's numbering starts below the cycles already recorded.
        let tail = |missing: &[u64], last: Option<u64>| {
            missing.first().is_some_and(|m| last.is_none_or(|l| *m > l))
        };
        let restart = tail(&no_sample, rec.sensor.last().map(|s| s.cycle))
            || tail(&no_command, rec.command.last().map(|c| c.cycle));
        bail!(
            "the loop stepped cycles whose data is not in the recording, so the replay cannot feed \
             what the controller saw: no sensor sample for cycles [{}], no command for cycles \
             [{}]; {}",
            list(&no_sample),
            list(&no_command),
            if restart {
                "they run to the end of the file, so the driver was most likely restarted (a \
                 restarted driver numbers its samples from 0 again, below the cycles already \
                 recorded); replaying across a driver restart is not supported"
            } else {
                "the recorder lost them"
            }
        );
    }
    Ok(Stepped {
        mode: Some(Mode::Realtime),
        samples,
        commands,
    })
}

/// Each stepped cycle's `skipped` names the one before it: a mismatch is a lost message.
fn check_chain(stats: &[LoopStats]) -> anyhow::Result<()> {
    let mut missing = Vec::new();
    for w in stats.windows(2) {
        let (prev, s) = (w[0].cycle, &w[1]);
        let before = s
            .cycle
            .checked_sub(u64::from(s.skipped) + 1)
            .with_context(|| {
                format!(
                    "loop_stats of cycle {} claims {} skipped",
                    s.cycle, s.skipped
                )
            })?;
        if before != prev {
            missing.push(before);
        }
    }
    if !missing.is_empty() {
        bail!(
            "loop_stats are incomplete (the recorder lost some): the loop stepped cycles [{}] \
             (named by the next stepped cycle's `skipped`) but their loop_stats are not in the \
             recording, and possibly more stepped cycles before each of them; without them the \
             replay would feed a different sequence than the controller saw",
            list(&missing)
        );
    }
    Ok(())
}

#[cfg(test)]
#[path = "stepped_tests.rs"]
mod tests;
