//! An [`Inbox`] that fell behind takes the newest message, however many are queued: draining
//! while an earlier message is still held must not stop at the next one (iceoryx2 refuses a
//! receive beyond a subscriber's borrowed-sample limit).

use backdrive_core::config::WaitStrategy;
use backdrive_core::sample::SensorSample;
use backdrive_core::transport::{CONTROL_DEPTH, Inbox, Outbox, node};

fn queued(tag: &str) -> (Outbox<SensorSample>, Inbox<SensorSample>) {
    let inst = format!("newest-{tag}-{}", std::process::id());
    let n = node(&format!("backdrive-test-{inst}")).unwrap();
    let svc = |l: &str| format!("backdrive/{inst}/{l}");
    let w = WaitStrategy::Spin;
    let inbox = Inbox::new(&n, &svc("data"), &svc("data_ev"), w).unwrap();
    let outbox = Outbox::new(&n, &svc("data"), &svc("data_ev"), w).unwrap();
    for cycle in 1..=CONTROL_DEPTH as u64 {
        let s = SensorSample {
            cycle,
            ..Default::default()
        };
        outbox.publish(s).unwrap();
    }
    (outbox, inbox)
}

#[test]
fn newest_from_a_held_message_reaches_the_last_one_queued() {
    let (_out, inbox) = queued("from");
    let first = inbox.try_next().expect("a queued message");
    assert_eq!(first.cycle, 1);
    let newest = inbox.newest_from(first);
    assert_eq!(newest.cycle, CONTROL_DEPTH as u64);
    assert!(inbox.try_next().is_none(), "the queue is drained");
}

#[test]
fn newest_drains_the_whole_queue() {
    let (_out, inbox) = queued("all");
    let newest = inbox.newest().expect("queued messages");
    assert_eq!(newest.cycle, CONTROL_DEPTH as u64);
    drop(newest);
    assert!(inbox.newest().is_none());
}
