//! System identification through the real loop: the shared bench capture ([`capture`]) and
//! the tools built on it (`freqresp`, `backlash-id`).
//!
//! Every tool here sees only what the scheduler sees — encoder angles, motor-current readings
//! and the commands sent — read back from a recording of a run through the real processes, so
//! it works the same on the simulator and on a hardware driver.

pub mod backlash;
pub mod bode;
pub mod capture;
pub mod estimate;
pub mod fit;
pub mod freqresp;

pub use capture::{Capture, capture};
