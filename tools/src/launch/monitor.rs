//! The launcher's view of the bench's progress: the last cycle the scheduler finished and the
//! last sample it got from the driver, read by a thread of the launcher from the `progress`
//! service, which the scheduler's control thread samples every few milliseconds. The loop
//! itself publishes nothing for it (no `loop_stats` subscription, none on `sensor`), so an
//! unrecorded run sends no statistics at all. Used to report the last cycle each side was
//! seen at when one dies, and to give a restarted driver the rest of the run.
//!
//! The same thread asks the scheduler's control thread for its `status` every
//! [`STATUS_EVERY`] (off the loop: the control thread answers), so a restarted scheduler
//! loads the controller that was active when the previous one died, switches included.

use backdrive_core::control::{ActiveStatus, Answer, ControlClient, Request};
use backdrive_core::transport::{Names, PROGRESS_PERIOD, Progress, node, subscriber};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// `u64::MAX`: nothing seen yet.
const NONE: u64 = u64::MAX;

/// The monitor's node and subscriber are made this long after the launch: the whole paper
/// scenario is over in ~25 ms, and making them at once took a CPU from the scheduler and the
/// driver while they started (and its tear-down delayed the end); a progress message comes
/// every [`PROGRESS_PERIOD`], so nothing is lost but the first few, which say nothing a
/// later one does not.
const START_AFTER: Duration = Duration::from_millis(20);

/// How often the active controller is asked for (a status request costs the control thread
/// tens of µs; the loop nothing).
pub(super) const STATUS_EVERY: Duration = Duration::from_millis(100);

/// The active controller as of scheduler cycle `cycle` (status answers are taken after the
/// cycle they report, so every change up to it is in `active`).
#[derive(Debug, Clone)]
pub(super) struct ActiveAt {
    pub(super) cycle: u64,
    pub(super) active: ActiveStatus,
}

struct Shared {
    scheduler: AtomicU64,
    /// Cycles done by the current scheduler process (its own count).
    scheduler_cycles: AtomicU64,
    driver: AtomicU64,
    active: Mutex<Option<ActiveAt>>,
    stop: AtomicBool,
    /// Subscribed to `progress` (or given up trying): what it has seen is what there is.
    ready: AtomicBool,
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
            scheduler_cycles: AtomicU64::new(0),
            driver: AtomicU64::new(NONE),
            active: Mutex::new(None),
            stop: AtomicBool::new(false),
            ready: AtomicBool::new(false),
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

    /// Waits (at most 1 s) until the monitor watches, so a child that died early is reported
    /// with the cycles it reached rather than "none" (off every hot path: a failure or a
    /// restart is being handled).
    pub(super) fn await_ready(&self) {
        let t = Instant::now();
        while !self.shared.ready.load(Ordering::Acquire) && t.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(1));
        }
        // One progress period and a monitor round, so the latest sample is in.
        std::thread::sleep(PROGRESS_PERIOD * 4);
    }

    /// The scheduler's last cycle once it stopped advancing (no new cycle for 30 ms, many
    /// progress periods; at most 1 s): a scheduler that lost its driver holds.
    pub(super) fn settled_scheduler_cycle(&self) -> Option<u64> {
        self.await_ready();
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

    /// Cycles the current scheduler process did, as last seen (its own count, from 0).
    pub(super) fn scheduler_cycles(&self) -> u64 {
        self.shared.scheduler_cycles.load(Ordering::Relaxed)
    }

    /// A new scheduler process is starting: its count begins again.
    pub(super) fn scheduler_replaced(&self) {
        self.shared.scheduler_cycles.store(0, Ordering::Relaxed);
    }

    /// The active controller at the last status answer, if one came.
    pub(super) fn active(&self) -> Option<ActiveAt> {
        self.shared
            .active
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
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
    let t = Instant::now();
    while !s.stop.load(Ordering::Relaxed) && t.elapsed() < START_AFTER {
        std::thread::park_timeout(START_AFTER.saturating_sub(t.elapsed()));
    }
    let opened = open_progress(instance, &names, s);
    s.ready.store(true, Ordering::Release);
    // The subscriber is dropped before its node (declared after it).
    let Some((_node, progress)) = opened else {
        return;
    };
    let mut client: Option<ControlClient> = None;
    let mut asked = Instant::now();
    while !s.stop.load(Ordering::Relaxed) {
        while let Ok(Some(m)) = progress.receive() {
            s.scheduler.store(m.cycle, Ordering::Relaxed);
            s.scheduler_cycles.store(m.cycles, Ordering::Relaxed);
            s.driver.store(m.driver_cycle, Ordering::Relaxed);
        }
        if asked.elapsed() >= STATUS_EVERY {
            asked = Instant::now();
            ask_status(instance, &mut client, s);
        }
        // Slower than the sampling: the launcher's thread should cost the bench nothing.
        // Parked, not slept: dropping the monitor unparks it, so the end of a run does not
        // wait out a period.
        std::thread::park_timeout(PROGRESS_PERIOD * 3);
    }
}

/// The monitor's node and `progress` subscriber, unless the run already ended (or iceoryx2
/// failed: then the monitor reports nothing).
fn open_progress(
    instance: &str,
    names: &Names,
    s: &Shared,
) -> Option<(
    iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    Subscriber,
)> {
    if s.stop.load(Ordering::Relaxed) {
        return None;
    }
    let n = node(&format!("backdrive-launcher-{instance}")).ok()?;
    let sub = subscriber::<Progress>(&n, &names.service("progress")).ok()?;
    Some((n, sub))
}

type Subscriber =
    iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, Progress, ()>;

/// One status request; a client that gets no answer (its scheduler died) is dropped and the
/// next round connects again, to whichever scheduler serves the instance then.
fn ask_status(instance: &str, client: &mut Option<ControlClient>, s: &Shared) {
    if client.is_none() {
        *client = ControlClient::connect(instance).ok();
    }
    let Some(c) = client.as_ref() else {
        return;
    };
    match c.call(&Request::Status, Duration::from_millis(50)) {
        Ok(Answer::Status(st)) => {
            let at = ActiveAt {
                cycle: st.cycle,
                active: st.active,
            };
            *s.active.lock().unwrap_or_else(|e| e.into_inner()) = Some(at);
        }
        _ => *client = None,
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}
