//! Putting messages in log-time order across channels before they are written.
//!
//! The recorder drains one service after another, so it receives each channel in batches:
//! written as received, a file would hold sensor samples of cycles 100–150, then the
//! commands of the same cycles, and so on (MCAP readers then warn on every message whose
//! log time is below one already seen). Every message is therefore held for [`HOLD`] of wall
//! time and released from a heap ordered by log time: anything published within that window
//! of a later message (an event reported by the control thread a few cycles after it took
//! effect, a batch drained a pass later) is still written before it. A message that comes
//! later still is written at the last log time written (its body keeps its own cycle and
//! time) and counted, so the file stays in order whatever happens.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::time::{Duration, Instant};

/// How long a message waits for earlier ones. It bounds what a SIGKILLed recorder loses on
/// top of its open chunk.
pub const HOLD: Duration = Duration::from_millis(100);

/// A message waiting to be written.
#[derive(Debug)]
pub struct Pending {
    /// MCAP log time [ns].
    pub log_time: u64,
    /// Channel index.
    pub channel: usize,
    /// MCAP sequence number.
    pub sequence: u32,
    /// Wall time it was received [ns since the epoch] (the MCAP publish time).
    pub publish_time: u64,
    /// The message body.
    pub data: Vec<u8>,
    received: Instant,
    order: u64,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.key() == o.key()
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.key().cmp(&o.key())
    }
}
impl Pending {
    /// Log time, then channel, then arrival: messages of one cycle on several channels
    /// (equal log times) come out in channel order, so two lockstep runs give the same file
    /// order whatever order the recorder drained them in.
    fn key(&self) -> (u64, usize, u64) {
        (self.log_time, self.channel, self.order)
    }
}

/// Messages held until they can be written in log-time order.
#[derive(Debug, Default)]
pub struct Reorder {
    heap: BinaryHeap<Reverse<Pending>>,
    arrivals: u64,
    last_written: u64,
    /// Messages that came after a later one had been written, written at its log time.
    pub restamped: u64,
    /// Bodies of written messages, reused for the next ones.
    spare: Vec<Vec<u8>>,
}

impl Reorder {
    /// A buffer for a message body (reused from a written one when there is one).
    pub fn buffer(&mut self) -> Vec<u8> {
        let mut b = self.spare.pop().unwrap_or_default();
        b.clear();
        b
    }

    /// Returns a written message's body for reuse.
    pub fn recycle(&mut self, b: Vec<u8>) {
        if self.spare.len() < 4096 {
            self.spare.push(b);
        }
    }

    /// Holds a message received at `received`.
    pub fn push(
        &mut self,
        log_time: u64,
        channel: usize,
        sequence: u32,
        publish_time: u64,
        data: Vec<u8>,
        received: Instant,
    ) {
        self.arrivals += 1;
        self.heap.push(Reverse(Pending {
            log_time,
            channel,
            sequence,
            publish_time,
            data,
            received,
            order: self.arrivals,
        }));
    }

    /// The next message to write at `now`: the earliest, once it has waited [`HOLD`] (or at
    /// once when `all`, at the end of the recording).
    pub fn pop(&mut self, all: bool, now: Instant) -> Option<Pending> {
        let ready = {
            let Reverse(top) = self.heap.peek()?;
            all || now.saturating_duration_since(top.received) >= HOLD
        };
        if !ready {
            return None;
        }
        let Reverse(mut p) = self.heap.pop()?;
        if p.log_time < self.last_written {
            p.log_time = self.last_written;
            self.restamped += 1;
        }
        self.last_written = p.log_time;
        Some(p)
    }

    /// Messages held.
    pub fn len(&self) -> usize {
        self.heap.len()
    }

    /// Nothing is held.
    pub fn is_empty(&self) -> bool {
        self.heap.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn put(r: &mut Reorder, log_time: u64, channel: usize, at: Instant) {
        r.push(log_time, channel, 0, 0, Vec::new(), at);
    }

    fn drain(r: &mut Reorder, all: bool, now: Instant) -> Vec<(u64, usize)> {
        std::iter::from_fn(|| r.pop(all, now).map(|p| (p.log_time, p.channel))).collect()
    }

    #[test]
    fn batches_of_channels_come_out_in_log_time_order() {
        let mut r = Reorder::default();
        let t0 = Instant::now();
        // Channel 1's cycles 0..3 drained first, then channel 0's same cycles.
        for ch in [1, 0] {
            for k in 0..3u64 {
                put(&mut r, k * 100, ch, t0);
            }
        }
        assert!(
            drain(&mut r, false, t0).is_empty(),
            "held until HOLD passed"
        );
        let out = drain(&mut r, false, t0 + HOLD);
        assert_eq!(
            out,
            [(0, 0), (0, 1), (100, 0), (100, 1), (200, 0), (200, 1)]
        );
        assert_eq!(r.restamped, 0);
    }

    #[test]
    fn only_what_has_waited_is_released_and_a_later_message_is_restamped_and_counted() {
        let mut r = Reorder::default();
        let t0 = Instant::now();
        put(&mut r, 500, 0, t0);
        put(&mut r, 600, 0, t0 + HOLD);
        assert_eq!(drain(&mut r, false, t0 + HOLD), [(500, 0)]);
        assert_eq!(r.len(), 1, "the later one has not waited yet");
        // Log time 300 arrives after 500 was written: written at 500 instead.
        put(&mut r, 300, 4, t0 + HOLD);
        assert_eq!(drain(&mut r, true, t0 + HOLD), [(500, 4), (600, 0)]);
        assert_eq!(r.restamped, 1);
        assert!(r.is_empty());
    }
}
