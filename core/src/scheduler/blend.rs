//! The bumpless blend after a swap or a fallback take-over.
//!
//! For `cycles` cycles the command moves linearly from the old controller's output to the new
//! one's: an offset (old − new at the swap) is added to the new output with weight
//! `left / cycles`, decaying to zero. The first blended cycle sends the old output exactly,
//! since new + (old − new) need not round to old. Real-time safe: plain arithmetic.

use crate::sample::{ActuatorCommand, MAX_JOINTS};

/// Blend state; `left == 0` means no blend is running.
#[derive(Debug, Clone)]
pub struct Blend {
    offset: [f64; MAX_JOINTS],
    start: [f64; MAX_JOINTS],
    left: u32,
    total: u32,
    cycles: u32,
}

impl Blend {
    /// No blend running; later blends last `cycles` cycles (0: none).
    pub fn new(cycles: u32) -> Self {
        Self {
            offset: [0.0; MAX_JOINTS],
            start: [0.0; MAX_JOINTS],
            left: 0,
            total: cycles.max(1),
            cycles,
        }
    }

    /// Whether a blend is running.
    pub fn running(&self) -> bool {
        self.left > 0
    }

    /// Stops a running blend (nothing to blend from after a fault into zero torque).
    pub fn stop(&mut self) {
        self.left = 0;
    }

    /// Adds the part of the offset that would still apply this cycle to `u`: what was really
    /// commanded, when a swap lands during a running blend.
    pub fn add_remaining(&self, u: &mut [f64; MAX_JOINTS]) {
        if self.left > 0 {
            let w = self.left as f64 / self.total as f64;
            for (x, o) in u.iter_mut().zip(&self.offset) {
                *x += o * w;
            }
        }
    }

    /// Starts a blend from `u_old` to the new controller's `cmd` of this cycle.
    pub fn begin(&mut self, u_old: &[f64; MAX_JOINTS], cmd: &ActuatorCommand) {
        if self.cycles > 0 {
            for ((o, old), new) in self.offset.iter_mut().zip(u_old).zip(&cmd.torque_ref) {
                *o = old - new;
            }
            self.start = *u_old;
            self.left = self.cycles;
            self.total = self.cycles;
        }
    }

    /// Adds this cycle's share of the offset to `cmd`.
    pub fn apply(&mut self, cmd: &mut ActuatorCommand) {
        if self.left > 0 && self.left == self.total {
            cmd.torque_ref = self.start;
            self.left -= 1;
        } else if self.left > 0 {
            let w = self.left as f64 / self.total as f64;
            for j in 0..MAX_JOINTS {
                cmd.torque_ref[j] += self.offset[j] * w;
            }
            self.left -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn cmd(u: f64) -> ActuatorCommand {
        let mut c = ActuatorCommand::default();
        c.torque_ref[0] = u;
        c
    }

    #[test]
    fn a_blend_starts_at_the_old_output_and_decays_linearly() {
        let mut b = Blend::new(4);
        b.begin(&cmd(10.0).torque_ref, &cmd(2.0));
        // Old 10, new constant 2: offsets 8·4/4 (sent as 10 exactly), 8·3/4, 8·2/4, 8·1/4, 0.
        let expect = [10.0, 8.0, 6.0, 4.0, 2.0, 2.0];
        for (k, e) in expect.into_iter().enumerate() {
            let mut c = cmd(2.0);
            b.apply(&mut c);
            assert_relative_eq!(c.torque_ref[0], e);
            assert_eq!(b.running(), k < 3, "cycle {k}");
        }
    }

    #[test]
    fn zero_blend_cycles_means_no_blend() {
        let mut b = Blend::new(0);
        b.begin(&cmd(10.0).torque_ref, &cmd(2.0));
        assert!(!b.running());
        let mut c = cmd(2.0);
        b.apply(&mut c);
        assert_eq!(c.torque_ref[0], 2.0);
    }

    #[test]
    fn the_remaining_offset_is_what_the_next_cycle_would_add() {
        let mut b = Blend::new(4);
        b.begin(&cmd(10.0).torque_ref, &cmd(2.0));
        b.apply(&mut cmd(2.0));
        let mut u = [0.0; MAX_JOINTS];
        b.add_remaining(&mut u);
        assert_relative_eq!(u[0], 6.0);
        b.stop();
        let mut u = [0.0; MAX_JOINTS];
        b.add_remaining(&mut u);
        assert_eq!(u[0], 0.0);
    }
}
