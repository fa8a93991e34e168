//! The launcher's view of the bench's progress: the last cycle the scheduler finished and the
//! last sample the driver published, read from the bench's own services by a thread of the
//! launcher (a passive subscriber: it never slows the bench, safe overflow drops what it
//! misses). Used to report the last cycle each side saw when one dies, and to give a restarted
//! driver the rest of the run.

use backdrive_core::sample::{LoopStats, SensorSample};
use backdrive_core::transport::{Names, node, subscriber};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// `u64::MAX`: nothing seen yet.
const NONE: u64 = u64::MAX;

#[derive(Default)]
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

    /// The scheduler's last cycle once it stopped advancing (no new cycle for 30 ms; at most
    /// 1 s): a scheduler that lost its driver holds, and the monitor has drained its queue.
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

    /// The last cycle (the driver's own numbering) the driver published, if any.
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
    let (Ok(stats), Ok(sensor)) = (
        subscriber::<LoopStats>(&node, &names.service("loop_stats")),
        subscriber::<SensorSample>(&node, &names.service("sensor")),
    ) else {
        return;
    };
    while !s.stop.load(Ordering::Relaxed) {
        while let Ok(Some(m)) = stats.receive() {
            s.scheduler.store(m.cycle, Ordering::Relaxed);
        }
        while let Ok(Some(m)) = sensor.receive() {
            s.driver.store(m.cycle, Ordering::Relaxed);
        }
        std::thread::sleep(Duration::from_millis(5));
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
