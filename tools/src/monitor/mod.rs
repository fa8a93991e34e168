//! `backdrive monitor`: a terminal view of a running bench — the active controller and its
//! parameters, loop rate, lateness percentiles, misses, faults, a scrolling plot of Δθ against
//! ±ε and of ω_L, and the events.
//!
//! The model ([`MonitorState`], fixed-size ring buffers) is fed by [`Source`] and drawn by
//! [`draw()`]; [`text`] renders the same state as one plain line or as a text snapshot of a
//! frame. The command loop is in `crate::cmd::monitor`.
//!
//! **Why it cannot slow the loop.** The monitor is its own process and only *subscribes*:
//! to `sensor` and `truth` (published by the driver), `loop_stats` and `events` (scheduler),
//! with the bench's QoS — safe overflow on, so when the monitor's queue (2048 messages) is
//! full the publisher overwrites the oldest one instead of waiting, and a monitor that hangs
//! or is SIGKILLed never blocks a publisher. It publishes nothing the bench reads (no
//! `recorder_progress`, so lockstep does not pace itself on it). `status` and `list` are served
//! by the scheduler's control thread, not the real-time thread, at the refresh rate. What it
//! does cost the bench: while it subscribes, `loop_stats` and `truth` are published (one loan
//! and send each per cycle, as for the recorder), every publish delivers to one more queue,
//! and iceoryx2 updates the publishers' connections when it connects or leaves (counted in
//! the scheduler's `rt_allocations`). Between passes it sleeps, so it takes little CPU from
//! the bench.

mod draw;
mod plot;
mod ring;
mod source;
mod state;
pub mod text;

pub use draw::draw;
pub use ring::Ring;
pub use source::Source;
pub use state::{EventLine, MAX_EVENTS, MAX_POINTS, MAX_STATS, MonitorState};

#[cfg(test)]
mod tests;
