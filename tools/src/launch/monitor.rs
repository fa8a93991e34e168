//! The launcher's view of the bench's progress: the last cycle the scheduler finished and the
//! last sample it got from the driver, read by a thread of the launcher from the `progress`
//! service, which the scheduler's control thread samples every few milliseconds. The loop
//! itself publishes nothing for it (no `loop_stats` subscription, none on `sensor`), so an
//! unrecorded run sends no statistics at all. Used to report the last cycle each side was
//! seen at when one dies, and to give a restarted driver the rest of the run.

use backdrive_core::transport::{Names, PROGRESS_PERIOD, Progress, node, subscriber};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// `u64::MAX`: nothing seen yet.
const NONE: u64 = u64::MAX;

struct Shared {
    scheduler: AtomicU64,
    driver: AtomicU64,
    stop: AtomicBool,
}

/// A running monitor; dropping it stops and joins the thread (its services go with it).
pub(super) struct Monitor {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Monitor {
    /// Starts watching `instance`; without iceoryx2 (it failed) the monitor reports nothing.
    pub(super) fn start(instance: &str) -> Self {
        let shared = Arc::new(Shared {
            scheduler: AtomicU64::new(NONE),
            driver: AtomicU64::new(NONE),
            stop: AtomicBool::new(false),
        });
        let s = Arc::clone(&shared);
        let instance = instance.to_string();
        // Ports are not Send: they are made inside the thread.
        let thread = std::thread::Builder::new()
            .name("backdrive-monitor".into())
            .spawn(move || watch(&instance, &s))
            .ok();
        Self { shared, thread }
    }

    /// The last cycle the scheduler finished, if any.
    pub(super) fn scheduler_cycle(&self) -> Option<u64> {
        some(self.shared.scheduler.load(Ordering::Relaxed))
    }

    /// The scheduler's last cycle once it stopped advancing (no new cycle for 30 ms, many
    /// progress periods; at most 1 s): a scheduler that lost its driver holds.
    pub(super) fn settled_scheduler_cycle(&self) -> Option<u64> {
        let t = std::time::Instant::now();
        let mut last = self.scheduler_cycle();
        let mut since = std::time::Instant::now();
        while t.elapsed() < Duration::from_secs(1) && since.elapsed() < Duration::from_millis(30) {
            std::thread::sleep(Duration::from_millis(5));
            let now = self.scheduler_cycle();
            if now != last {
                last = now;
                since = std::time::Instant::now();
            }
        }
        last
    }

    /// The last sample (the driver's own numbering) the scheduler got from the driver, if any.
    pub(super) fn driver_cycle(&self) -> Option<u64> {
        some(self.shared.driver.load(Ordering::Relaxed))
    }
}

fn some(v: u64) -> Option<u64> {
    (v != NONE).then_some(v)
}

fn watch(instance: &str, s: &Shared) {
    let names = Names::new(instance);
    let Ok(node) = node(&format!("backdrive-launcher-{instance}")) else {
        return;
    };
    let Ok(progress) = subscriber::<Progress>(&node, &names.service("progress")) else {
        return;
    };
    while !s.stop.load(Ordering::Relaxed) {
        while let Ok(Some(m)) = progress.receive() {
            s.scheduler.store(m.cycle, Ordering::Relaxed);
            s.driver.store(m.driver_cycle, Ordering::Relaxed);
        }
        // Slower than the sampling: the launcher's thread should cost the bench nothing.
        std::thread::sleep(PROGRESS_PERIOD * 3);
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
