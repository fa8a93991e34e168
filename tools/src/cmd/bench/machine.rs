//! Figure 7, `machine`: what the numbers were measured on — CPU, cores, kernel — and which
//! real-time options this process may use (probed here, then reverted) and which the runs used
//! (as their processes reported them).

use backdrive_core::config::ProcessRt;
use serde::Serialize;
use serde_json::Value;

/// The machine and its real-time options.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` from /proc/cpuinfo.
    pub cpu_model: String,
    /// Online CPUs.
    pub cores: usize,
    /// Kernel release.
    pub kernel: String,
    /// Kernel version string (build flags such as `PREEMPT_RT`).
    pub kernel_version: String,
    /// The kernel is a PREEMPT_RT kernel.
    pub preempt_rt: bool,
    /// The preemption model in effect and where it was read ([`preemption`]): on a
    /// `PREEMPT_DYNAMIC` kernel the boot's `preempt=` picks it, so the build alone does not say.
    pub preemption: String,
    /// The cpuidle driver (`haltpoll` in a KVM guest), empty when there is none.
    pub cpuidle_driver: String,
    /// How long an idle vCPU polls before it halts (`haltpoll`'s `guest_halt_poll_ns`), when
    /// the driver has the parameter: at 0 every idle CPU halts at once, and whatever wakes it
    /// (a timer, a peer's notification) waits for the hypervisor to run the vCPU again.
    pub guest_halt_poll_ns: Option<u64>,
    /// CPUs isolated from the scheduler (`isolcpus`), as the kernel lists them.
    pub isolated_cpus: String,
    /// SCHED_FIFO could be set on a thread of this process.
    pub sched_fifo_available: bool,
    /// `mlockall` succeeded for this process.
    pub mlockall_available: bool,
    /// RT throttling: SCHED_FIFO threads of a CPU may run `sched_rt_runtime_us` of every
    /// `sched_rt_period_us` (-1: unlimited).
    pub sched_rt_runtime_us: i64,
    /// The throttling period [µs].
    pub sched_rt_period_us: i64,
    /// Time the hypervisor ran something else on this VM's CPUs, in % of all CPU time since
    /// boot (`steal` in /proc/stat): a VM's vCPU that is not running misses every deadline a
    /// loop on it has, whatever its priority. Each `realtime` row has the steal of its runs.
    pub steal_pct_since_boot: f64,
    /// What the runs' processes reported about the RT options they applied (their `realtime`
    /// summaries), or why none are reported.
    pub rt_used: Value,
}

fn read(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// Probes the machine; `rt_used` is filled in by the `realtime` figure.
pub fn probe() -> Machine {
    let cpu_model = read("/proc/cpuinfo")
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|r| r.trim_start_matches([' ', '\t', ':']).to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let kernel_version = read("/proc/sys/kernel/version");
    Machine {
        cpu_model,
        cores: std::thread::available_parallelism().map_or(0, |n| n.get()),
        kernel: read("/proc/sys/kernel/osrelease"),
        preempt_rt: kernel_version.contains("PREEMPT_RT") || read("/sys/kernel/realtime") == "1",
        preemption: preemption(
            &kernel_version,
            &read("/proc/cmdline"),
            &read("/sys/kernel/debug/sched/preempt"),
        ),
        kernel_version,
        cpuidle_driver: read("/sys/devices/system/cpu/cpuidle/current_driver"),
        guest_halt_poll_ns: read("/sys/module/haltpoll/parameters/guest_halt_poll_ns")
            .parse()
            .ok(),
        isolated_cpus: read("/sys/devices/system/cpu/isolated"),
        sched_fifo_available: std::thread::spawn(try_fifo).join().unwrap_or(false),
        mlockall_available: try_mlockall(),
        sched_rt_runtime_us: read("/proc/sys/kernel/sched_rt_runtime_us")
            .parse()
            .unwrap_or(0),
        sched_rt_period_us: read("/proc/sys/kernel/sched_rt_period_us")
            .parse()
            .unwrap_or(0),
        steal_pct_since_boot: cpu_times().map_or(f64::NAN, |t| 100.0 * t.steal / t.total),
        rt_used: Value::Null,
    }
}

/// The preemption model from the kernel's version string, its command line and the scheduler's
/// debugfs file (`none voluntary (full) lazy`, the model in parentheses; empty where debugfs
/// is not readable), with where it was read. PREEMPT_RT says so in the version string; a
/// `PREEMPT_DYNAMIC` kernel runs the build's default unless the boot chose with `preempt=`.
pub fn preemption(version: &str, cmdline: &str, debugfs: &str) -> String {
    if version.contains("PREEMPT_RT") {
        return "rt (kernel version string)".into();
    }
    if let Some(m) = debugfs
        .split_whitespace()
        .find_map(|w| w.strip_prefix('(')?.strip_suffix(')'))
    {
        return format!("{m} (/sys/kernel/debug/sched/preempt)");
    }
    let boot = cmdline
        .split_whitespace()
        .find_map(|w| w.strip_prefix("preempt="));
    match boot {
        Some(m) if version.contains("PREEMPT_DYNAMIC") => format!("{m} (boot parameter preempt=)"),
        _ if version.contains("PREEMPT_DYNAMIC") => {
            "the build's default (PREEMPT_DYNAMIC, no preempt= at boot)".into()
        }
        _ if version.split_whitespace().any(|w| w == "PREEMPT") => {
            "full (kernel version string)".into()
        }
        _ => "none or voluntary (kernel version string)".into(),
    }
}

/// All CPUs' time since boot from the `cpu` line of /proc/stat [ms].
#[derive(Debug, Clone, Copy)]
pub struct CpuTimes {
    /// Stolen by the hypervisor.
    pub steal: f64,
    /// Every state together (user .. steal).
    pub total: f64,
}

/// The machine's CPU times now, if /proc/stat can be read.
pub fn cpu_times() -> Option<CpuTimes> {
    let stat = read("/proc/stat");
    let line = stat.lines().find(|l| l.starts_with("cpu "))?;
    let ticks: Vec<f64> = line
        .split_whitespace()
        .skip(1)
        .take(8)
        .filter_map(|v| v.parse().ok())
        .collect();
    // SAFETY: sysconf takes a constant and has no side effects.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks.len() == 8 && hz > 0.0).then(|| CpuTimes {
        steal: ticks[7] * 1e3 / hz,
        total: ticks.iter().sum::<f64>() * 1e3 / hz,
    })
}

/// Steal time of all CPUs since `before` [ms] (NaN if /proc/stat cannot be read); /proc/stat
/// counts it in ticks (10 ms), so a short run reads 0 or a multiple of 10.
pub fn steal_since(before: Option<CpuTimes>) -> f64 {
    match (before, cpu_times()) {
        (Some(a), Some(b)) => b.steal - a.steal,
        _ => f64::NAN,
    }
}

/// Whether SCHED_FIFO can be set; probed on a throw-away thread, so nothing else changes.
fn try_fifo() -> bool {
    let rt = ProcessRt {
        priority: Some(1),
        ..Default::default()
    };
    backdrive_core::realtime::apply(&rt, "probe")
        .applied
        .priority
        == 1
}

/// Whether `mlockall` is permitted; locked memory is released again at once.
fn try_mlockall() -> bool {
    // SAFETY: plain syscalls on this process's own address space.
    unsafe {
        let ok = libc::mlockall(libc::MCL_CURRENT) == 0;
        if ok {
            libc::munlockall();
        }
        ok
    }
}

#[cfg(test)]
mod tests {
    use super::preemption;

    const DYNAMIC: &str = "#1 SMP PREEMPT_DYNAMIC Tue Jan  1 00:00:00 UTC 1980";

    #[test]
    fn the_boot_parameter_picks_the_model_of_a_dynamic_kernel() {
        let cmdline = "console=ttyS0 quiet preempt=none sched_delay_zero=0";
        assert_eq!(
            preemption(DYNAMIC, cmdline, ""),
            "none (boot parameter preempt=)"
        );
        assert!(preemption(DYNAMIC, "quiet", "").contains("build's default"));
    }

    #[test]
    fn debugfs_wins_over_the_command_line_and_rt_over_both() {
        let debugfs = "none voluntary (full) lazy";
        assert_eq!(
            preemption(DYNAMIC, "preempt=none", debugfs),
            "full (/sys/kernel/debug/sched/preempt)"
        );
        let rt = "#1 SMP PREEMPT_RT Tue Jan  1 00:00:00 UTC 2026";
        assert_eq!(
            preemption(rt, "preempt=none", debugfs),
            "rt (kernel version string)"
        );
    }

    #[test]
    fn a_static_build_is_read_off_its_version_string() {
        let full = "#1 SMP PREEMPT Tue Jan  1 00:00:00 UTC 2026";
        assert_eq!(
            preemption(full, "preempt=none", ""),
            "full (kernel version string)"
        );
        assert!(preemption("#1 SMP Tue Jan 1", "", "").starts_with("none or voluntary"));
    }
}
