//! The per-cycle ends of the transport: [`Inbox`] (a subscriber with its wake-up event and
//! wait strategy), [`Outbox`] (a publisher that wakes its peer only when the peer may be
//! asleep) and [`Optional`] (a publisher that costs nothing while nobody subscribes).
//!
//! Real-time path: one loan per message (`loan_uninit`, written in place, sent), no copies, no
//! allocation of ours, no syscall but the notification a sleeping peer needs. iceoryx2 0.10
//! itself allocates one small `Rc` per loan (`ChunkMutSharedState::new`); the scheduler serves
//! that from its preallocated real-time pool (see `rtcheck`), so it reaches no allocator.

use super::wake::WakeFlag;
use super::{Ipc, TransportError, listener, notifier, pubsub};
use crate::config::WaitStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Waits shorter than this poll with [`POLL_STEP`] sleeps instead of blocking on the event.
pub const PRECISE_BELOW: Duration = Duration::from_millis(10);
/// Sleep between polls of a short wait.
pub const POLL_STEP: Duration = Duration::from_micros(20);

/// A subscriber with its wake-up event: waits for a message by the configured strategy.
pub struct Inbox<T: Debug + ZeroCopySend + 'static> {
    sub: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    service: String,
    strategy: WaitStrategy,
    stop: Arc<AtomicBool>,
    /// Announces a blocking wait to the peer's [`Outbox`] (see `wake`).
    wake: Option<WakeFlag>,
    /// Blocking waits that ended without a notification and then found a message.
    late: std::cell::Cell<u64>,
    /// Short waits block on the event too (see [`Inbox::block_short_waits`]).
    block_short: std::cell::Cell<bool>,
    /// Waits that blocked on the event.
    blocked: std::cell::Cell<u64>,
}

/// The outcome of one wait.
pub enum Received<T: Debug + ZeroCopySend + 'static> {
    /// A matching message.
    Message(Sample<Ipc, T, ()>),
    /// Nothing within the timeout.
    Timeout,
    /// A termination signal arrived.
    Interrupted,
}

impl<T: Debug + ZeroCopySend + 'static> Inbox<T> {
    /// Subscribes to `data` and listens on `event`.
    pub fn new(
        node: &Node<Ipc>,
        data: &str,
        event: &str,
        strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        Ok(Self {
            sub: super::subscriber_of_depth(node, data, super::CONTROL_DEPTH)?,
            listener: listener(node, event)?,
            service: data.to_string(),
            strategy,
            stop: super::termination_flag(),
            wake: None,
            late: std::cell::Cell::new(0),
            block_short: std::cell::Cell::new(false),
            blocked: std::cell::Cell::new(0),
        })
    }

    /// Makes waits shorter than [`PRECISE_BELOW`] block on the event like longer ones,
    /// instead of polling with [`POLL_STEP`] sleeps. Only where the peer notifies (any
    /// strategy but `Spin`).
    pub fn block_short_waits(&self, on: bool) {
        self.block_short
            .set(on && self.strategy != WaitStrategy::Spin);
    }

    /// Announces blocking waits on `flag`, which the peer's [`Outbox::with_wake`] reads.
    pub fn with_wake(mut self, flag: Option<WakeFlag>) -> Self {
        if let Some(f) = &flag {
            // A waiter that died blocking (SIGKILL) may have left it set.
            f.clear();
        }
        self.wake = flag;
        self
    }

    /// Blocking waits so far that ran out their time slice without a notification although
    /// a message then was there: lost wake-ups (or a peer stalled between its send and its
    /// notification). The wake protocol keeps this at zero.
    pub fn late_wakeups(&self) -> u64 {
        self.late.get()
    }

    /// Times a wait blocked on the event (not spinning, not polling).
    pub fn blocked_waits(&self) -> u64 {
        self.blocked.get()
    }

    /// Name of the data service.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Non-blocking: the next message, if any.
    #[inline]
    pub fn try_next(&self) -> Option<Sample<Ipc, T, ()>> {
        // A receive error means a broken connection; the caller's timeout reports it.
        self.sub.receive().ok().flatten()
    }

    /// Non-blocking: the newest message, dropping older ones.
    #[inline]
    pub fn newest(&self) -> Option<Sample<Ipc, T, ()>> {
        self.try_next().map(|s| self.newest_from(s))
    }

    /// Non-blocking: `first` (a message already taken) or the newest one after it, dropping
    /// the others. Holds at most two at a time: iceoryx2 refuses a receive while a subscriber
    /// holds its maximum of borrowed samples (2 by default), so draining with `first` held
    /// apart stopped at the message right after it.
    #[inline]
    pub fn newest_from(&self, first: Sample<Ipc, T, ()>) -> Sample<Ipc, T, ()> {
        let mut last = first;
        while let Some(s) = self.try_next() {
            last = s;
        }
        last
    }

    /// Waits until a message satisfying `accept` arrives (others are dropped), `timeout`
    /// passes or a signal arrives. Real-time path: no allocation; blocks only in the
    /// transport's own wait.
    pub fn wait_for(&self, timeout: Duration, accept: impl FnMut(&T) -> bool) -> Received<T> {
        self.wait_for_spinning(timeout, self.strategy.spin_budget(), accept)
    }

    /// [`Self::wait_for`] busy-polling the first `spin` of the wait whatever the strategy (a
    /// caller that slept until just before the message is due).
    pub fn wait_for_spinning(
        &self,
        timeout: Duration,
        spin: Duration,
        accept: impl FnMut(&T) -> bool,
    ) -> Received<T> {
        let mut announced = false;
        let r = self.wait_inner(timeout, spin, accept, &mut announced);
        if announced && let Some(f) = &self.wake {
            f.clear();
        }
        r
    }

    fn wait_inner(
        &self,
        timeout: Duration,
        spin: Duration,
        mut accept: impl FnMut(&T) -> bool,
        announced: &mut bool,
    ) -> Received<T> {
        // Spin mode reads the clock only every 64 empty polls: a clock read costs as much as
        // a poll, and the timeout is long (a slice of a watchdog period at least).
        let start = Instant::now();
        let mut polls = 0u32;
        let mut unwoken = false;
        loop {
            while let Some(s) = self.try_next() {
                if unwoken {
                    self.late.set(self.late.get() + 1);
                    unwoken = false;
                }
                if accept(&s) {
                    return Received::Message(s);
                }
            }
            unwoken = false;
            polls = polls.wrapping_add(1);
            if spin == Duration::MAX && !polls.is_multiple_of(64) {
                std::hint::spin_loop();
                continue;
            }
            if self.stop.load(Ordering::Relaxed) {
                return Received::Interrupted;
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Received::Timeout;
            }
            if waited < spin {
                std::hint::spin_loop();
            } else if timeout <= PRECISE_BELOW && !self.block_short.get() {
                // A short wait (a watchdog's slice) polls with short clock sleeps unless told
                // to block: at 10 kHz under a CPU hog blocking missed more (see
                // `realtime::block_on_event`). No event, so nothing to announce.
                std::thread::sleep(POLL_STEP.min(timeout - waited));
            } else if !*announced && self.wake.is_some() {
                // About to block: announce it, then look at the queue once more (loop top)
                // before blocking (the protocol in `wake`).
                if let Some(f) = &self.wake {
                    f.announce();
                }
                *announced = true;
            } else {
                // Wake at least every 50 ms to notice signals and the timeout.
                let slice = (timeout - waited).min(Duration::from_millis(50));
                let mut events = 0u32;
                self.blocked.set(self.blocked.get() + 1);
                self.wait_readable(slice);
                let _ = self.listener.try_wait(|_| events += 1);
                unwoken = events == 0;
            }
        }
    }

    /// Blocks until the listener's descriptor is readable (a notification), `slice` passes
    /// or a signal interrupts: one `ppoll`, whose timeout is a high-resolution timer (kept to
    /// the thread's slack). iceoryx2's own `Listener::timed_wait` is a socket receive timeout,
    /// counted in jiffies: a 2 ms timeout ended 6–10 ms late here (`CONFIG_HZ=250`), which
    /// would turn a watchdog of a few periods into many.
    fn wait_readable(&self, slice: Duration) {
        // SAFETY: the descriptor belongs to `self.listener`, which outlives this call.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: slice.as_secs() as libc::time_t,
            tv_nsec: slice.subsec_nanos() as libc::c_long,
        };
        // SAFETY: `pfd` is one valid pollfd, `ts` a valid timespec, no signal mask given; an
        // error (EINTR) only ends the wait early, and the caller looks at the queue again.
        unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    }
}

/// When an [`Outbox`] notifies its peer.
enum Notify {
    /// Never (the peer spins).
    Never,
    /// After every message (the peer's flag is not shared with us).
    Always,
    /// Only when the peer announced it may block.
    WhenAsleep(WakeFlag),
}

/// A publisher with its wake-up event.
pub struct Outbox<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    service: String,
    notify: Notify,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outbox<T> {
    /// Publishes on `data`, notifying `event` after each message unless the strategy is `Spin`.
    pub fn new(
        node: &Node<Ipc>,
        data: &str,
        event: &str,
        peer_strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        let svc = pubsub::<T>(node, data)?;
        Ok(Self {
            publisher: super::retry(data, || svc.publisher_builder().create())?,
            notifier: notifier(node, event)?,
            service: data.to_string(),
            notify: if peer_strategy == WaitStrategy::Spin {
                Notify::Never
            } else {
                Notify::Always
            },
        })
    }

    /// Notifies only when the peer announced on `flag` that it may block (no change when the
    /// peer spins, or without a shared flag).
    pub fn with_wake(mut self, flag: Option<WakeFlag>) -> Self {
        if let (Notify::Always, Some(f)) = (&self.notify, flag) {
            self.notify = Notify::WhenAsleep(f);
        }
        self
    }

    /// Connects to the peer's listener now, off the real-time path. iceoryx2 opens a
    /// notifier's connection to a listener that appeared after the notifier lazily, inside the
    /// next `notify` (opening a socket and allocating); with [`Notify::WhenAsleep`] that next
    /// notify may come long after the loop started, so each side calls this once its peer is
    /// known to be there (after the handshake). The one stray wake-up it may cause is harmless:
    /// a woken [`Inbox`] looks at its queue and waits again.
    pub fn connect(&self) {
        if !matches!(self.notify, Notify::Never) {
            let _ = self.notifier.notify();
        }
    }

    /// Loans a slot in shared memory, lets `fill` write the message in place, sends it and
    /// wakes the peer if it may be asleep. Real-time path: zero-copy, no allocation of ours.
    #[inline]
    pub fn publish_with(&self, init: T, fill: impl FnOnce(&mut T)) -> Result<(), TransportError> {
        send_with(&self.publisher, init, fill).map_err(|e| e.named(&self.service))?;
        let wake = match &self.notify {
            Notify::Never => false,
            Notify::Always => true,
            Notify::WhenAsleep(f) => f.waiter_may_sleep(),
        };
        if wake {
            let _ = self.notifier.notify();
        }
        Ok(())
    }

    /// Publishes a copy of `msg`.
    #[inline]
    pub fn publish(&self, msg: T) -> Result<(), TransportError> {
        self.publish_with(msg, |_| {})
    }
}

/// Why [`send_with`] failed, as iceoryx2's plain `Copy` errors: a failed loan on the loop (a
/// subscriber holding every slot) allocates nothing until someone wants the message text.
#[derive(Debug, Clone, Copy)]
enum SendFailure {
    Loan(iceoryx2::port::LoanError),
    Send(iceoryx2::port::SendError),
}

impl SendFailure {
    /// The error naming `service`; formatting allocates, so only callers that report it.
    #[cold]
    fn named(self, service: &str) -> TransportError {
        let (what, e): (&str, &dyn Debug) = match &self {
            Self::Loan(e) => ("loan", e),
            Self::Send(e) => ("send", e),
        };
        TransportError::Service {
            service: service.to_string(),
            message: format!("{what} failed: {e:?}"),
        }
    }
}

/// One loan, written in place, sent.
#[inline]
fn send_with<T: Debug + ZeroCopySend + Copy + 'static>(
    publisher: &Publisher<Ipc, T, ()>,
    init: T,
    fill: impl FnOnce(&mut T),
) -> Result<(), SendFailure> {
    let mut slot = publisher.loan_uninit().map_err(SendFailure::Loan)?;
    let msg = slot.payload_mut().write(init);
    fill(msg);
    // SAFETY: the payload was fully initialised by `write` above.
    let slot = unsafe { slot.assume_init() };
    slot.send().map_err(SendFailure::Send)?;
    Ok(())
}

/// A publisher for data only some runs want (loop statistics, ground truth): while no
/// subscriber is connected a publish costs one relaxed load of the service's subscriber count
/// in shared memory (no loan, no syscall).
pub struct Optional<T: Debug + ZeroCopySend + 'static> {
    svc: PortFactory<Ipc, T, ()>,
    publisher: Publisher<Ipc, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Optional<T> {
    /// Publishes on `data` (created with the bench's QoS if it does not exist).
    pub fn new(node: &Node<Ipc>, data: &str) -> Result<Self, TransportError> {
        let svc = pubsub::<T>(node, data)?;
        let publisher = super::retry(data, || svc.publisher_builder().create())?;
        Ok(Self { svc, publisher })
    }

    /// Whether anyone subscribes (a dead subscriber counts until iceoryx2 cleans it up).
    #[inline]
    pub fn wanted(&self) -> bool {
        self.svc.dynamic_config().number_of_subscribers() > 0
    }

    /// Publishes `msg` if anyone subscribes; best effort (an error only loses this message).
    #[inline]
    pub fn publish(&self, msg: T) {
        if self.wanted() {
            // Best effort: the failure is dropped unformatted (no allocation on the loop).
            let _ = send_with(&self.publisher, msg, |_| {});
        }
    }

    /// Like [`Self::publish`], `fill` completing the loaned message in place (for large ones).
    #[inline]
    pub fn publish_with(&self, init: T, fill: impl FnOnce(&mut T)) {
        if self.wanted() {
            let _ = send_with(&self.publisher, init, fill);
        }
    }
}
