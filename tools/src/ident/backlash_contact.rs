//! Contacts between the load and the motor side, found from the two encoders alone.
//!
//! Inside the backlash the load is free: only its own friction (and an external load, if any)
//! acts on it, so its acceleration is small and smooth. In contact the shaft twists and pushes
//! it with K·(|Δθ| − ε): the acceleration jumps far above that and is a straight line of Δθ
//! that is zero exactly at the face ±ε, where the shaft starts and stops carrying torque.
//!
//! Rule:
//! 1. a_L = second difference of the load encoder, Δθ = θ_M − θ_L; both through the same
//!    centred moving average of about 2 ms (the same linear filter on both keeps a straight-line
//!    relation between them a straight line).
//! 2. A contact is a run of samples in which the smoothed a_L keeps one sign and exceeds the
//!    larger of half the 90th percentile of |a_L| (the encoders' quantisation noise) and a tenth
//!    of its largest value, and lasts at least two averaging windows. Its sign is the side: the
//!    load pushed forwards (+, Δθ ≥ ε) or backwards (−, Δθ ≤ −ε).
//! 3. Its face is the Δθ at which the straight line a_L = s·Δθ + b fitted to the contact's
//!    samples (those whose averaging window lies inside the run) is zero: the angle at which the
//!    shaft torque starts (the load is hit) and ends (the load separates).
//! 4. It is entered at the last crossing of that face by the measured Δθ before the contact's
//!    deepest point and left at the first crossing after it (interpolated between samples).

/// One contact of the load with a face of the backlash.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// +1: the motor pushes the load forwards (Δθ ≥ ε); −1: backwards (Δθ ≤ −ε).
    pub side: f64,
    /// Δθ at which the shaft starts and stops carrying torque [rad].
    pub face_rad: f64,
    /// Time the load is hit, the face first crossed outwards [s].
    pub enter_s: f64,
    /// Time the load separates, the face crossed back [s].
    pub leave_s: f64,
    /// Samples in the straight-line fit.
    pub fitted: usize,
}

/// Length of the moving average [s].
pub const WINDOW_S: f64 = 2e-3;

/// Finds every contact in the encoder angles `theta_m`, `theta_l` sampled every `period_s`.
pub fn find_contacts(period_s: f64, theta_m: &[f64], theta_l: &[f64]) -> Vec<Contact> {
    let n = theta_m.len().min(theta_l.len());
    if n < 8 {
        return Vec::new();
    }
    let half = ((WINDOW_S / period_s / 2.0).round() as usize).max(1);
    let dtheta: Vec<f64> = (0..n).map(|k| theta_m[k] - theta_l[k]).collect();
    let mut accel = vec![0.0; n];
    for k in 1..n - 1 {
        accel[k] = (theta_l[k + 1] - 2.0 * theta_l[k] + theta_l[k - 1]) / (period_s * period_s);
    }
    let (accel, dtheta_f) = (moving_average(&accel, half), moving_average(&dtheta, half));
    let threshold = threshold(&accel);
    let mut contacts = Vec::new();
    let mut k = 0;
    while k < n {
        if accel[k].abs() <= threshold {
            k += 1;
            continue;
        }
        let side = accel[k].signum();
        let start = k;
        while k < n && accel[k] * side > threshold {
            k += 1;
        }
        if k - start >= 2 * (2 * half + 1)
            && let Some(c) = contact(period_s, side, start..k, half, &accel, &dtheta_f, &dtheta)
        {
            contacts.push(c);
        }
    }
    contacts
}

/// The contact of the run `run` of one sign, if its straight line is a stiffness (slope > 0).
fn contact(
    period_s: f64,
    side: f64,
    run: std::ops::Range<usize>,
    half: usize,
    accel: &[f64],
    dtheta_f: &[f64],
    dtheta: &[f64],
) -> Option<Contact> {
    // Samples whose averaging window lies inside the run, with a margin of two samples.
    let inner = run.start + half + 2..run.end.saturating_sub(half + 2);
    let (slope, intercept, fitted) = fit_line(&dtheta_f[inner.clone()], &accel[inner])?;
    if slope <= 0.0 || !slope.is_finite() {
        return None;
    }
    let face = -intercept / slope;
    let deepest = run
        .clone()
        .max_by(|&a, &b| (side * dtheta_f[a]).total_cmp(&(side * dtheta_f[b])))?;
    // Outside the contact side·(Δθ − face) ≤ 0.
    let out = |k: usize| side * (dtheta[k] - face);
    let crossing = |a: usize, b: usize| {
        let (ya, yb) = (out(a), out(b));
        let frac = if yb != ya { ya / (ya - yb) } else { 0.0 };
        (a as f64 + frac.clamp(0.0, 1.0)) * period_s
    };
    let enter = (1..=deepest).rev().find(|&k| out(k - 1) <= 0.0)?;
    let leave = (deepest..dtheta.len()).find(|&k| out(k) <= 0.0)?;
    Some(Contact {
        side,
        face_rad: face,
        enter_s: crossing(enter - 1, enter),
        leave_s: crossing(leave - 1, leave),
        fitted,
    })
}

/// Least-squares y = slope·x + intercept; `None` below six points or for constant x.
fn fit_line(x: &[f64], y: &[f64]) -> Option<(f64, f64, usize)> {
    let n = x.len().min(y.len());
    if n < 6 {
        return None;
    }
    let mean = |v: &[f64]| v[..n].iter().sum::<f64>() / n as f64;
    let (mx, my) = (mean(x), mean(y));
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxx += (a - mx) * (a - mx);
        sxy += (a - mx) * (b - my);
    }
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some((slope, my - slope * mx, n))
}

/// Centred moving average over 2·`half` + 1 samples (shorter at the ends).
fn moving_average(x: &[f64], half: usize) -> Vec<f64> {
    let mut sum = Vec::with_capacity(x.len() + 1);
    sum.push(0.0);
    for v in x {
        sum.push(sum.last().copied().unwrap_or(0.0) + v);
    }
    (0..x.len())
        .map(|k| {
            let (a, b) = (k.saturating_sub(half), (k + half + 1).min(x.len()));
            (sum[b] - sum[a]) / (b - a) as f64
        })
        .collect()
}

/// The contact threshold on |a_L| (rule 2).
fn threshold(accel: &[f64]) -> f64 {
    let mut mag: Vec<f64> = accel.iter().map(|a| a.abs()).collect();
    mag.sort_by(f64::total_cmp);
    let p90 = mag[(mag.len() * 9) / 10];
    let largest = mag.last().copied().unwrap_or(0.0);
    (0.5 * p90).max(0.1 * largest)
}
