//! Backlash identification (Yamada & Fujimoto, Section II.B, Fig. 6): the width 2ε from the
//! two encoders during velocity reversals of the motor side.
//!
//! At a reversal the load separates from the face it was pushed against (t₁), crosses the
//! backlash and is hit by the motor coming the other way on the opposite face (t₂);
//! 2ε = |Δθ(t₂) − Δθ(t₁)| with Δθ = θ_M − θ_L, the paper's eq. (1) with the integral read off
//! the encoders. Contacts and their faces are found by [`contact`].
//!
//! Detection rule, per reversal of the velocity reference (direction σ after it):
//! * t₂ is the first contact on side σ that starts after the reversal and before the next one;
//! * t₁ is the end of the contact just before it, which must be on the other side (−σ) — if the
//!   load last touched side σ again (it bounced), the reversal gives no width — and the load
//!   must have been free in between for at least [`MIN_FREE_WINDOWS`] averaging windows;
//! * Δθ(t₁), Δθ(t₂) are the faces of those two contacts (where the shaft torque is zero);
//! * a width counts only if it is at least [`MIN_COUNTS`] encoder counts (the smallest step seen
//!   on either encoder) and [`MIN_WIDTH_RAD`], and has the sign of σ: a face moved the wrong way
//!   is noise.
//!
//! ε is the mean of the half widths; the spread is their sample standard deviation.
//!
//! On the simulated bench the shaft has no damping, so a hit is nearly elastic: the load bounces
//! off and drifts back across the gap before the next reversal. t₁ is then that bounce, not the
//! reversal instant; the faces, and so the width, are the same. On a bench whose load stays
//! pressed against a face after the hit (damping in the gear), the detector sees only the
//! impact that began that contact (steady pushing leaves the load's acceleration near zero): t₁
//! is then reported at the end of that impact, earlier than the true separation, while the face
//! angle, and so the width, is unchanged.

#[path = "backlash_contact.rs"]
pub mod contact;
#[path = "backlash_plot.rs"]
pub mod plot;

use contact::{Contact, WINDOW_S, find_contacts};

/// A change of direction of the motor's velocity reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reversal {
    /// Time of the first sample with the new direction [s].
    pub time_s: f64,
    /// The new direction, +1 or −1.
    pub direction: f64,
}

/// One width read at one reversal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Width {
    /// The reversal [s].
    pub reversal_s: f64,
    /// The load separates from the motor side [s].
    pub t1_s: f64,
    /// The load is hit again, on the other side [s].
    pub t2_s: f64,
    /// Δθ at t₁ [rad].
    pub dtheta_t1_rad: f64,
    /// Δθ at t₂ [rad].
    pub dtheta_t2_rad: f64,
    /// |Δθ(t₂) − Δθ(t₁)| = 2ε [rad].
    pub width_rad: f64,
}

/// The identified backlash.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Mean half width ε [rad].
    pub eps_rad: f64,
    /// Sample standard deviation of the half widths [rad] (0 from one reversal).
    pub eps_spread_rad: f64,
    /// The widths read, one per usable reversal.
    pub widths: Vec<Width>,
    /// Reversals of the reference in the run.
    pub reversals_total: usize,
    /// Contacts found in the run.
    pub contacts: Vec<Contact>,
}

/// Shortest free flight between separation and hit, in averaging windows: a two-inertia
/// oscillation without backlash also alternates its sign of load acceleration, but with no
/// time in between.
pub const MIN_FREE_WINDOWS: f64 = 2.0;

/// Smallest width counted, in encoder counts.
pub const MIN_COUNTS: f64 = 20.0;

/// Smallest width 2ε counted [rad]: without backlash the faces fitted to a plain two-inertia
/// oscillation still come out up to ~0.1 mrad either side of zero on the simulated bench, so a
/// narrower backlash is not told apart from none.
pub const MIN_WIDTH_RAD: f64 = 1e-3;

/// Why no backlash could be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BacklashError {
    /// Angles missing, of different lengths, or not finite.
    #[error("bad encoder data: {0}")]
    BadData(String),
    /// The reference never changed direction.
    #[error(
        "the motor's velocity reference never reversed in the run: backlash-id needs a \
         controller that writes its velocity reference into the command's DIAG_AUX0 slot and \
         reverses it (the `reversal` plug-in), and a run long enough for one reversal"
    )]
    NoReversal,
    /// The load encoder showed no contact at all.
    #[error(
        "no separation was seen: the load encoder shows no contact with the motor side in the \
         whole run ({reversals} reversals) — a contact must last at least two {window_ms} ms \
         averaging windows at the control rate ({rate_hz} Hz here; configs/ident/backlash.ron \
         runs at 10 kHz), or the motor never reached the load"
    )]
    NoContact {
        /// Reversals in the run.
        reversals: usize,
        /// Length of the averaging window [ms].
        window_ms: f64,
        /// The control rate [Hz].
        rate_hz: f64,
    },
    /// No reversal showed the load leaving one face for the other.
    #[error(
        "no separation was seen at any of the {reversals} reversals ({contacts} contacts \
         found; largest change of Δθ between a separation and the next hit {largest_rad:.3e} \
         rad, at least {needed_rad:.3e} rad needed): the load never left one side of the \
         backlash for the other — the bench has no measurable backlash, or the run is too \
         short for the load to cross it"
    )]
    NoSeparation {
        /// Reversals in the run.
        reversals: usize,
        /// Contacts found.
        contacts: usize,
        /// Largest |Δθ(t₂) − Δθ(t₁)| seen [rad].
        largest_rad: f64,
        /// The smallest width counted [rad].
        needed_rad: f64,
    },
}

/// The reversals of a per-sample velocity reference `reference` (zeros are no direction).
pub fn reversals_from_reference(period_s: f64, reference: &[f64]) -> Vec<Reversal> {
    let mut last = 0.0;
    let mut out = Vec::new();
    for (k, &r) in reference.iter().enumerate() {
        if !r.is_finite() || r == 0.0 {
            continue;
        }
        let d = r.signum();
        if last != 0.0 && d != last {
            out.push(Reversal {
                time_s: k as f64 * period_s,
                direction: d,
            });
        }
        last = d;
    }
    out
}

/// Reads ε from the encoder angles (sample k at time k·`period_s`) at `reversals`.
pub fn estimate(
    period_s: f64,
    theta_m: &[f64],
    theta_l: &[f64],
    reversals: &[Reversal],
) -> Result<Estimate, BacklashError> {
    check_data(period_s, theta_m, theta_l)?;
    if reversals.is_empty() {
        return Err(BacklashError::NoReversal);
    }
    let contacts = find_contacts(period_s, theta_m, theta_l);
    if contacts.is_empty() {
        return Err(BacklashError::NoContact {
            reversals: reversals.len(),
            window_ms: WINDOW_S * 1e3,
            rate_hz: 1.0 / period_s,
        });
    }
    let counts = MIN_COUNTS * resolution(theta_m).min(resolution(theta_l));
    let needed = if counts.is_finite() {
        counts.max(MIN_WIDTH_RAD)
    } else {
        MIN_WIDTH_RAD
    };
    let end = theta_m.len() as f64 * period_s;
    let mut widths = Vec::new();
    let mut largest: f64 = 0.0;
    for (i, r) in reversals.iter().enumerate() {
        let next = reversals.get(i + 1).map_or(end, |n| n.time_s);
        let Some(w) = width_at(&contacts, r, next) else {
            continue;
        };
        let signed = r.direction * (w.dtheta_t2_rad - w.dtheta_t1_rad);
        largest = largest.max(signed);
        if signed >= needed {
            widths.push(w);
        }
    }
    if widths.is_empty() {
        return Err(BacklashError::NoSeparation {
            reversals: reversals.len(),
            contacts: contacts.len(),
            largest_rad: largest,
            needed_rad: needed,
        });
    }
    let halves: Vec<f64> = widths.iter().map(|w| w.width_rad / 2.0).collect();
    let n = halves.len() as f64;
    let mean = halves.iter().sum::<f64>() / n;
    let var = halves.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    Ok(Estimate {
        eps_rad: mean,
        eps_spread_rad: var.sqrt(),
        widths,
        reversals_total: reversals.len(),
        contacts,
    })
}

/// The separation and hit of reversal `r` (the hit before `next`), by the rule above.
fn width_at(contacts: &[Contact], r: &Reversal, next: f64) -> Option<Width> {
    let hit_at = contacts
        .iter()
        .position(|c| c.side == r.direction && c.enter_s >= r.time_s)?;
    let hit = contacts[hit_at];
    if hit.enter_s >= next || hit_at == 0 {
        return None;
    }
    let sep = contacts[hit_at - 1];
    if sep.side != -r.direction || hit.enter_s - sep.leave_s < MIN_FREE_WINDOWS * WINDOW_S {
        return None;
    }
    Some(Width {
        reversal_s: r.time_s,
        t1_s: sep.leave_s,
        t2_s: hit.enter_s,
        dtheta_t1_rad: sep.face_rad,
        dtheta_t2_rad: hit.face_rad,
        width_rad: (hit.face_rad - sep.face_rad).abs(),
    })
}

fn check_data(period_s: f64, theta_m: &[f64], theta_l: &[f64]) -> Result<(), BacklashError> {
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(BacklashError::BadData(format!(
            "control period {period_s} s is not a finite number > 0"
        )));
    }
    if theta_m.len() != theta_l.len() {
        return Err(BacklashError::BadData(format!(
            "{} motor-encoder samples but {} load-encoder samples",
            theta_m.len(),
            theta_l.len()
        )));
    }
    if let Some(k) =
        (0..theta_m.len()).find(|&k| !(theta_m[k].is_finite() && theta_l[k].is_finite()))
    {
        return Err(BacklashError::BadData(format!(
            "sample {k} has a non-finite encoder angle (θ_M {}, θ_L {})",
            theta_m[k], theta_l[k]
        )));
    }
    Ok(())
}

/// The encoder's resolution as seen: the smallest nonzero step between samples [rad].
fn resolution(theta: &[f64]) -> f64 {
    theta
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .filter(|d| *d > 0.0)
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
#[path = "backlash_tests.rs"]
mod tests;
