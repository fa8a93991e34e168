//! The transport's wake-up protocol between two threads (each with its own iceoryx2 node, as
//! two processes would have): a ping-pong of many round trips in event and spin-then-wait
//! mode, where the publisher notifies only when the waiter announced it may block, loses no
//! wake-up. And a publisher for optional data sends nothing while nobody subscribes.

use backdrive_core::config::WaitStrategy;
use backdrive_core::sample::{ActuatorCommand, LoopStats, SensorSample};
use backdrive_core::transport::{Inbox, Optional, Outbox, Received, WakeFlag, node, subscriber};
use std::time::Duration;

const ROUND_TRIPS: u64 = 5_000;
/// Longer than `PRECISE_BELOW`, so every wait blocks on the event, not on short sleeps.
const WAIT: Duration = Duration::from_secs(20);

fn unique(tag: &str) -> String {
    format!("wake-{tag}-{}", std::process::id())
}

/// How each side waits: the strategy, the wait's timeout and whether short waits block; and
/// how long the echo holds each answer back.
#[derive(Clone, Copy)]
struct Waits {
    w: WaitStrategy,
    timeout: Duration,
    block_short: bool,
    answer_after: Duration,
}

impl Waits {
    fn long(w: WaitStrategy) -> Self {
        Self {
            w,
            timeout: WAIT,
            block_short: false,
            answer_after: Duration::ZERO,
        }
    }
}

/// Waits in waits of `timeout` (a watchdog's slice when short) until a message satisfying
/// `accept` comes, for [`WAIT`] at most: a peer the host stalls for longer than one short wait
/// (two CPU hogs on two cores do) is not a lost wake-up, which the late count shows instead.
fn patient<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    inbox: &Inbox<T>,
    timeout: Duration,
    mut accept: impl FnMut(&T) -> bool,
) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < WAIT {
        if let Received::Message(_) = inbox.wait_for(timeout, &mut accept) {
            return true;
        }
    }
    false
}

/// The echo side: answers every ping; returns its late wake-ups.
fn echo(inst: String, waits: Waits, flags: (Option<WakeFlag>, Option<WakeFlag>)) -> u64 {
    let w = waits.w;
    let node = node(&format!("backdrive-test-echo-{inst}")).unwrap();
    let svc = |l: &str| format!("backdrive/{inst}/{l}");
    let inbox: Inbox<SensorSample> = Inbox::new(&node, &svc("ping"), &svc("ping_ev"), w)
        .unwrap()
        .with_wake(flags.0);
    let outbox: Outbox<ActuatorCommand> = Outbox::new(&node, &svc("pong"), &svc("pong_ev"), w)
        .unwrap()
        .with_wake(flags.1);
    inbox.block_short_waits(waits.block_short);
    let mut next = 0;
    while next < ROUND_TRIPS {
        let mut got = None;
        let seen = patient(&inbox, waits.timeout, |s| {
            got = Some(*s);
            s.cycle >= next
        });
        let s = got
            .filter(|_| seen)
            .unwrap_or_else(|| panic!("echo: no ping {next}"));
        next = s.cycle + 1;
        if !waits.answer_after.is_zero() {
            std::thread::sleep(waits.answer_after);
        }
        outbox.publish(ActuatorCommand::answering(&s)).unwrap();
    }
    inbox.late_wakeups()
}

/// Runs [`ROUND_TRIPS`] round trips, each side's publisher reading the flag its peer's
/// waiter announces on; returns the late wake-ups of both sides and how often this side's
/// waits blocked.
fn ping_pong(tag: &str, waits: Waits) -> (u64, u64, u64) {
    let w = waits.w;
    let inst = unique(tag);
    let (ping_flag, pong_flag) = (WakeFlag::local(), WakeFlag::local());
    let echo_flags = (Some(ping_flag), Some(pong_flag));
    let i = inst.clone();
    let node = node(&format!("backdrive-test-ping-{inst}")).unwrap();
    let svc = |l: &str| format!("backdrive/{inst}/{l}");
    let outbox: Outbox<SensorSample> = Outbox::new(&node, &svc("ping"), &svc("ping_ev"), w)
        .unwrap()
        .with_wake(Some(ping_flag));
    let inbox: Inbox<ActuatorCommand> = Inbox::new(&node, &svc("pong"), &svc("pong_ev"), w)
        .unwrap()
        .with_wake(Some(pong_flag));
    inbox.block_short_waits(waits.block_short);
    let echo = std::thread::spawn(move || echo(i, waits, echo_flags));
    // Connect: repeat ping 0 until it is answered.
    let mut s = SensorSample::default();
    loop {
        outbox.publish(s).unwrap();
        if let Received::Message(_) = inbox.wait_for(Duration::from_millis(5), |c| c.cycle == 0) {
            break;
        }
    }
    for k in 1..ROUND_TRIPS {
        s.cycle = k;
        outbox.publish(s).unwrap();
        assert!(
            patient(&inbox, waits.timeout, |c| c.cycle == k),
            "no pong {k}"
        );
    }
    let theirs = echo.join().unwrap();
    (inbox.late_wakeups(), theirs, inbox.blocked_waits())
}

#[test]
fn event_mode_loses_no_wake_up() {
    let (ours, theirs, _) = ping_pong("event", Waits::long(WaitStrategy::Event));
    // A peer stalled by the host between its send and its notification for a whole 50 ms
    // slice would count once; a lost wake-up protocol counts on most round trips.
    assert!(ours + theirs <= 3, "late wake-ups: {ours} + {theirs}");
}

#[test]
fn spin_then_wait_loses_no_wake_up() {
    // A 1 µs spin: most waits end up blocking, racing the peer's send.
    let w = WaitStrategy::SpinThenWait { spin_us: 1 };
    let (ours, theirs, _) = ping_pong("stw", Waits::long(w));
    assert!(ours + theirs <= 3, "late wake-ups: {ours} + {theirs}");
}

#[test]
fn short_waits_block_when_asked_and_lose_no_wake_up() {
    // 5 ms waits (a watchdog's slice) poll with short sleeps unless told to block; blocking,
    // they wait on the listener's descriptor with a precise timeout. The echo holds each
    // answer back 300 µs, so every wait outlasts its 1 µs spin and the count does not hang on
    // the host's timing: an immediate answer was often there before the spin ended (391 of
    // 5 000 waits blocked in one CI run, most on a quiet machine).
    let w = WaitStrategy::SpinThenWait { spin_us: 1 };
    let short = |block_short| Waits {
        w,
        timeout: Duration::from_millis(5),
        block_short,
        answer_after: Duration::from_micros(300),
    };
    let (ours, theirs, blocked) = ping_pong("short-block", short(true));
    eprintln!("short waits: {blocked} of {ROUND_TRIPS} blocked, late {ours} + {theirs}");
    assert!(ours + theirs <= 3, "late wake-ups: {ours} + {theirs}");
    // A wait misses blocking only if this thread is stalled from its publish until the answer
    // (300 µs and more); a hog can do that now and then, not on most round trips.
    assert!(
        blocked > ROUND_TRIPS / 2,
        "blocked {blocked} of {ROUND_TRIPS} waits"
    );
    let (_, _, blocked) = ping_pong("short-poll", short(false));
    assert_eq!(blocked, 0, "short waits polled");
}

#[test]
fn the_counter_sees_a_waiter_nobody_wakes() {
    // A broken protocol: the waiter never announces, so its peer (reading a flag nobody
    // sets) never notifies; each message then waits out the waiter's 50 ms slice.
    let inst = unique("silent");
    let w = WaitStrategy::Event;
    let n = node(&format!("backdrive-test-waiter-{inst}")).unwrap();
    let svc = |l: &str| format!("backdrive/{inst}/{l}");
    let inbox: Inbox<SensorSample> = Inbox::new(&n, &svc("ping"), &svc("ping_ev"), w).unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (waiting_tx, waiting_rx) = std::sync::mpsc::channel::<()>();
    let i = inst.clone();
    let publisher = std::thread::spawn(move || {
        let node = node(&format!("backdrive-test-silent-{i}")).unwrap();
        let svc = |l: &str| format!("backdrive/{i}/{l}");
        let o: Outbox<SensorSample> = Outbox::new(&node, &svc("ping"), &svc("ping_ev"), w)
            .unwrap()
            .with_wake(Some(WakeFlag::local()));
        ready_tx.send(()).unwrap();
        for k in 0..3 {
            // Sent once the waiter says it is about to wait, and 30 ms later, so it is inside
            // its blocking wait (a message already waiting is taken without a wait, and not
            // counted late: a waiter stalled for longer than that is the only way to miss).
            waiting_rx.recv().unwrap();
            std::thread::sleep(Duration::from_millis(30));
            o.publish(SensorSample {
                cycle: k,
                ..Default::default()
            })
            .unwrap();
        }
    });
    ready_rx.recv().unwrap();
    for k in 0..3 {
        waiting_tx.send(()).unwrap();
        match inbox.wait_for(WAIT, |c| c.cycle == k) {
            Received::Message(_) => {}
            _ => panic!("no message {k}"),
        }
    }
    publisher.join().unwrap();
    // A protocol that wakes its waiter counts none (the tests above); this one is caught
    // every time the waiter was asleep when the message came, which is every time unless the
    // machine stalled it for 30 ms.
    let late = inbox.late_wakeups();
    assert!((1..=3).contains(&late), "{late} late wake-ups of 3");
}

#[test]
fn optional_data_is_sent_only_while_someone_subscribes() {
    let inst = unique("optional");
    let node = node(&format!("backdrive-test-optional-{inst}")).unwrap();
    let name = format!("backdrive/{inst}/loop_stats");
    let stats = Optional::<LoopStats>::new(&node, &name).unwrap();
    assert!(!stats.wanted());
    stats.publish(LoopStats {
        cycle: 1,
        ..Default::default()
    });
    let sub = subscriber::<LoopStats>(&node, &name).unwrap();
    assert!(stats.wanted());
    assert!(sub.receive().unwrap().is_none(), "nothing was sent before");
    stats.publish(LoopStats {
        cycle: 2,
        ..Default::default()
    });
    let got = sub.receive().unwrap().expect("sent while subscribed");
    assert_eq!(got.cycle, 2);
    drop(sub);
    assert!(!stats.wanted());
}
