//! The threads of the bench's processes as /proc shows them (name, scheduling policy and
//! priority, nice value, allowed CPUs), read while a run goes on: what the real-time options
//! put in force, checked from outside the processes. Shared by the real-time option tests.

use std::time::{Duration, Instant};

/// `SCHED_FIFO` in /proc/<pid>/task/<tid>/stat.
pub const SCHED_FIFO: u32 = 1;
/// The control thread's name as /proc shows it (15 characters of `backdrive-control`).
pub const CONTROL_COMM: &str = "backdrive-contr";

/// A thread as /proc shows it: name, policy (stat field 41), rt_priority (field 40).
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub comm: String,
    pub policy: u32,
    pub rt_priority: u32,
    /// Nice value (stat field 19).
    pub nice: i32,
    /// `Cpus_allowed_list` of the thread, as the kernel writes it (`0-1`, `1`).
    pub cpus: String,
}

/// The pids of `program`s started for `inst` (its command line has `--instance <inst>`).
pub fn pids_of(program: &str, inst: &str) -> Vec<u32> {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let raw = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let args: Vec<&[u8]> = raw.split(|b| *b == 0).collect();
            let named = args
                .first()
                .is_some_and(|a| a.ends_with(program.as_bytes()));
            named
                && args
                    .windows(2)
                    .any(|w| w[0] == b"--instance" && w[1] == inst.as_bytes())
        })
        .collect()
}

/// Every thread of `pid` (empty once it has exited).
pub fn tasks(pid: u32) -> Vec<Task> {
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    dir.flatten()
        .filter_map(|e| {
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            // Fields after the parenthesised name start at field 3 (state).
            let (head, rest) = stat.rsplit_once(')')?;
            let comm = head.split_once('(')?.1.to_string();
            let f: Vec<&str> = rest.split_whitespace().collect();
            let status = std::fs::read_to_string(e.path().join("status")).ok()?;
            let cpus = status
                .lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?
                .trim()
                .to_string();
            Some(Task {
                comm,
                rt_priority: f.get(40 - 3)?.parse().ok()?,
                policy: f.get(41 - 3)?.parse().ok()?,
                nice: f.get(19 - 3)?.parse().ok()?,
                cpus,
            })
        })
        .collect()
}

/// `VmLck` of `pid` [kB].
pub fn locked_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmLck:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// The CPUs this test process may use (the bench's processes inherit them).
pub fn own_cpus() -> Vec<usize> {
    let own = std::fs::read_to_string("/proc/self/status").expect("own status");
    cpu_list(
        own.lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .expect("Cpus_allowed_list"),
    )
}

/// The one CPU the single-CPU threads of `all` are pinned to (panics if they disagree).
pub fn pinned_cpu(all: &[Task], who: &str) -> Option<usize> {
    let pinned: Vec<usize> = all.iter().filter_map(|t| t.cpus.parse().ok()).collect();
    if let Some(&c) = pinned.first() {
        assert!(
            pinned.iter().all(|&p| p == c),
            "{who}: threads on different CPUs: {all:?}"
        );
    }
    pinned.first().copied()
}

/// Watches `program` of `inst` until `done` holds for the threads of one of its processes
/// (returned), or the process has come and gone, or `limit` passed (empty).
pub fn watch_until(
    program: &str,
    inst: &str,
    limit: Duration,
    done: impl Fn(&[Task]) -> bool,
) -> Vec<Task> {
    let t = Instant::now();
    let mut appeared = false;
    while t.elapsed() < limit {
        let pids = pids_of(program, inst);
        if appeared && pids.is_empty() {
            break;
        }
        appeared |= !pids.is_empty();
        for pid in pids {
            let all = tasks(pid);
            if done(&all) {
                return all;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Vec::new()
}

/// A kernel CPU list (`0-2,5`) as numbers.
pub fn cpu_list(text: &str) -> Vec<usize> {
    let mut out = Vec::new();
    for part in text.trim().split(',').filter(|p| !p.is_empty()) {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        let (a, b): (usize, usize) = (a.parse().expect("CPU"), b.parse().expect("CPU"));
        out.extend(a..=b);
    }
    out
}

pub fn control_thread(threads: &[Task]) -> Option<&Task> {
    threads.iter().find(|t| t.comm == CONTROL_COMM)
}
