//! The two-inertia model fitted to the measured responses, with nalgebra.
//!
//! Model (Table I's structure, the paper's Fig. 3 without the dead zone):
//! θ_M/T_M = (J_L s² + D_L s + K)/Δ, θ_L/T_M = K/Δ,
//! Δ = (J_M s² + D_M s + K)(J_L s² + D_L s + K) − K².
//! The known parts of the path T_M* → θ are NOT fitted but divided out of the measurement
//! first ([`Lag`]): the current loop's first-order lag (its bandwidth is a property of the
//! drive, given, as in the paper's Section II.A) and the zero-order hold of the control
//! period (e^{−jωT/2}·sinc(ωT/2), the sampled hold's principal term; its aliases are below
//! (f/f_s)³ in the band).
//!
//! Two steps: a linear equation-error fit of the equations of motion
//! (J_M s² G_M + D_M s G_M + K (G_M − G_L) = 1, J_L s² G_L + D_L s G_L − K (G_M − G_L) = 0,
//! linear in the five parameters; SVD least squares) gives the start, then Levenberg–Marquardt
//! on the output error ln(G_model/G) of both responses (log-magnitude and phase, as read off
//! a Bode plot), in log-parameters (so they stay positive), each point weighted by its
//! coherence.

use super::estimate::{FreqrespError, Response};
use nalgebra::{Complex, DMatrix, DVector, SMatrix, SVector};
use std::f64::consts::PI;

/// The two-inertia plant's parameters (SI units, Table I's names).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TwoInertia {
    /// Motor-side inertia J_M [kg m²].
    pub j_m: f64,
    /// Load-side inertia J_L [kg m²].
    pub j_l: f64,
    /// Shaft stiffness K [Nm/rad].
    pub k: f64,
    /// Motor-side viscosity D_M [Nms/rad].
    pub d_m: f64,
    /// Load-side viscosity D_L [Nms/rad].
    pub d_l: f64,
}

impl TwoInertia {
    /// (θ_M/T_M, θ_L/T_M) at `f_hz`.
    pub fn response(&self, f_hz: f64) -> (Complex<f64>, Complex<f64>) {
        let s = Complex::new(0.0, 2.0 * PI * f_hz);
        let a = s * s * self.j_m + s * self.d_m + self.k;
        let b = s * s * self.j_l + s * self.d_l + self.k;
        let det = a * b - self.k * self.k;
        (b / det, Complex::new(self.k, 0.0) / det)
    }

    /// Undamped resonance √(K(1/J_M + 1/J_L))/2π [Hz].
    pub fn resonance_hz(&self) -> f64 {
        (self.k * (1.0 / self.j_m + 1.0 / self.j_l)).sqrt() / (2.0 * PI)
    }

    /// Undamped antiresonance √(K/J_L)/2π [Hz] (the zero of θ_M/T_M).
    pub fn antiresonance_hz(&self) -> f64 {
        (self.k / self.j_l).sqrt() / (2.0 * PI)
    }

    fn to_vec(self) -> SVector<f64, 5> {
        SVector::from([self.j_m, self.d_m, self.k, self.j_l, self.d_l])
    }

    fn from_vec(v: &SVector<f64, 5>) -> Self {
        Self {
            j_m: v[0],
            d_m: v[1],
            k: v[2],
            j_l: v[3],
            d_l: v[4],
        }
    }
}

/// The known dynamics between T_M* and the encoders that the fit does not estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lag {
    /// Control period T [s] (zero-order hold).
    pub period_s: f64,
    /// Current-loop bandwidth [Hz]; `None`: no current-loop lag.
    pub current_loop_hz: Option<f64>,
}

impl Lag {
    /// L(jω) at `f_hz`: hold × current loop.
    pub fn at(&self, f_hz: f64) -> Complex<f64> {
        let x = PI * f_hz * self.period_s; // ωT/2
        let sinc = if x == 0.0 { 1.0 } else { x.sin() / x };
        let hold = Complex::from_polar(sinc, -x);
        match self.current_loop_hz {
            Some(fc) => hold / Complex::new(1.0, f_hz / fc),
            None => hold,
        }
    }
}

/// Weight of a point of coherence `c`: about its signal-to-noise ratio, capped at 100.
fn weight(c: f64) -> f64 {
    let c = c.clamp(0.0, 1.0);
    c / (1.0 - c + 0.01)
}

/// One point: frequency, the responses with the lag divided out, and their weights.
struct Point {
    f: f64,
    g_m: Complex<f64>,
    g_l: Complex<f64>,
    w_m: f64,
    w_l: f64,
    /// Coherences (the load's no higher than the motor's: θ_L is reached through θ_M).
    c_m: f64,
    c_l: f64,
}

fn points(resp: &Response, lag: &Lag) -> Vec<Point> {
    (0..resp.freq_hz.len())
        .map(|i| {
            let l = lag.at(resp.freq_hz[i]);
            Point {
                f: resp.freq_hz[i],
                g_m: resp.g_m[i] / l,
                g_l: resp.g_l[i] / l,
                w_m: weight(resp.coh_m[i]).sqrt(),
                w_l: weight(resp.coh_l[i].min(resp.coh_m[i])).sqrt(),
                c_m: resp.coh_m[i].clamp(0.0, 1.0),
                c_l: resp.coh_l[i].min(resp.coh_m[i]).clamp(0.0, 1.0),
            }
            // A point with a non-finite value (no input at that line) carries nothing.
        })
        .filter(|p| {
            [p.g_m.re, p.g_m.im, p.g_l.re, p.g_l.im]
                .iter()
                .all(|v| v.is_finite())
        })
        .collect()
}

/// The linear equation-error fit; each equation scaled to units of inertia.
fn equation_error(pts: &[Point]) -> Result<TwoInertia, FreqrespError> {
    let mut a = DMatrix::<f64>::zeros(4 * pts.len(), 5);
    let mut b = DVector::<f64>::zeros(4 * pts.len());
    for (i, p) in pts.iter().enumerate() {
        let s = Complex::new(0.0, 2.0 * PI * p.f);
        let dg = p.g_m - p.g_l;
        let z = Complex::default();
        let c1 = p.w_m / (s * s * p.g_m).norm().max(f64::MIN_POSITIVE);
        let c2 = p.w_l / (s * s * p.g_l).norm().max(f64::MIN_POSITIVE);
        let eq1 = [s * s * p.g_m, s * p.g_m, dg, z, z];
        let eq2 = [z, z, -dg, s * s * p.g_l, s * p.g_l];
        for j in 0..5 {
            a[(4 * i, j)] = c1 * eq1[j].re;
            a[(4 * i + 1, j)] = c1 * eq1[j].im;
            a[(4 * i + 2, j)] = c2 * eq2[j].re;
            a[(4 * i + 3, j)] = c2 * eq2[j].im;
        }
        b[4 * i] = c1;
    }
    // Columns span ten decades (inertias vs stiffness): solve in unit-norm columns.
    let scale: Vec<f64> = (0..5)
        .map(|j| a.column(j).norm().max(f64::MIN_POSITIVE))
        .collect();
    for (j, s) in scale.iter().enumerate() {
        a.column_mut(j).scale_mut(1.0 / s);
    }
    let x = a
        .svd(true, true)
        .solve(&b, 1e-12)
        .map_err(|e| FreqrespError::Fit(format!("least squares: {e}")))?;
    let v: Vec<f64> = x.iter().zip(&scale).map(|(x, s)| x / s).collect();
    Ok(TwoInertia::from_vec(&SVector::from_column_slice(&v)))
}

/// Weighted relative output errors of `m` at `pts`.
fn residuals(m: &TwoInertia, pts: &[Point]) -> DVector<f64> {
    let mut e = DVector::zeros(4 * pts.len());
    for (i, p) in pts.iter().enumerate() {
        let (gm, gl) = m.response(p.f);
        // The complex log of the ratio: log-magnitude and phase error, symmetric (no pull
        // towards a model that answers nothing, as G_model/G − 1 has).
        let em = (gm / p.g_m).ln() * p.w_m;
        let el = (gl / p.g_l).ln() * p.w_l;
        e[4 * i] = em.re;
        e[4 * i + 1] = em.im;
        e[4 * i + 2] = el.re;
        e[4 * i + 3] = el.im;
    }
    e
}

/// Levenberg–Marquardt in log-parameters from `start`.
fn refine(start: TwoInertia, pts: &[Point]) -> TwoInertia {
    let model = |p: &SVector<f64, 5>| TwoInertia::from_vec(&p.map(f64::exp));
    let mut p = start.to_vec().map(f64::ln);
    let mut e = residuals(&model(&p), pts);
    let mut cost = e.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..200 {
        let mut jac = DMatrix::<f64>::zeros(e.len(), 5);
        for j in 0..5 {
            let mut q = p;
            q[j] += 1e-7;
            jac.set_column(j, &((residuals(&model(&q), pts) - &e) / 1e-7));
        }
        let jtj: SMatrix<f64, 5, 5> = (jac.transpose() * &jac).fixed_view::<5, 5>(0, 0).into();
        let jte: SVector<f64, 5> = (jac.transpose() * &e).fixed_view::<5, 1>(0, 0).into();
        let mut improved = false;
        while lambda < 1e12 {
            let mut h = jtj;
            for d in 0..5 {
                h[(d, d)] += lambda * jtj[(d, d)].max(1e-30);
            }
            let Some(step) = h.lu().solve(&(-jte)) else {
                break;
            };
            let q = p + step;
            let eq = residuals(&model(&q), pts);
            let c = eq.norm_squared();
            if c.is_finite() && c < cost {
                let done = (cost - c) < 1e-14 * cost.max(1e-300);
                (p, e, cost) = (q, eq, c);
                lambda = (lambda / 3.0).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    model(&p)
}

/// The fit and how well it matches.
#[derive(Debug, Clone, Copy)]
pub struct Fit {
    /// The fitted parameters.
    pub model: TwoInertia,
    /// RMS over the points and both responses of |ln(G_model/G)| (≈ the relative error),
    /// each point weighted by its coherence (a point the excitation does not explain, e.g.
    /// θ_L far above the resonance under encoder quantisation, says little about the model).
    pub rms_relative_error: f64,
}

/// Fits the two-inertia model to `resp` with the known `lag` divided out.
pub fn fit(resp: &Response, lag: &Lag) -> Result<Fit, FreqrespError> {
    let pts = points(resp, lag);
    if pts.len() < 3 {
        return Err(FreqrespError::TooFewPoints(pts.len()));
    }
    let mut start = equation_error(&pts)?;
    // Noise can give the linear fit a non-physical sign; start such a parameter from a
    // small positive value and let the output-error fit move it.
    let fallback = [1e-4, 1e-4, 1.0, 1e-4, 1e-4];
    let mut v = start.to_vec();
    for (x, f) in v.iter_mut().zip(fallback) {
        if !(x.is_finite() && *x > 0.0) {
            *x = f;
        }
    }
    start = TwoInertia::from_vec(&v);
    let model = refine(start, &pts);
    let by_coherence: Vec<Point> = pts
        .iter()
        .map(|p| Point {
            w_m: p.c_m.sqrt(),
            w_l: p.c_l.sqrt(),
            ..*p
        })
        .collect();
    let total: f64 = pts.iter().map(|p| p.c_m + p.c_l).sum();
    let rms =
        (residuals(&model, &by_coherence).norm_squared() / total.max(f64::MIN_POSITIVE)).sqrt();
    Ok(Fit {
        model,
        rms_relative_error: rms,
    })
}

/// The resonance (peak) and antiresonance (the dip below it) of the measured |ω² θ_M/T_M|
/// with the lag divided out, each refined by a parabola through its neighbours in log–log.
pub fn peak_and_dip(resp: &Response, lag: &Lag) -> (Option<f64>, Option<f64>) {
    let pts = points(resp, lag);
    let a: Vec<f64> = pts
        .iter()
        .map(|p| ((2.0 * PI * p.f).powi(2) * p.g_m.norm()).ln())
        .collect();
    let f: Vec<f64> = pts.iter().map(|p| p.f.ln()).collect();
    let Some(ip) = (0..a.len()).max_by(|&i, &j| a[i].total_cmp(&a[j])) else {
        return (None, None);
    };
    let mut id = ip;
    while id > 0 && a[id - 1] < a[id] {
        id -= 1;
    }
    let refine = |i: usize| -> Option<f64> {
        if i == 0 || i + 1 >= a.len() {
            return None;
        }
        // Vertex of the parabola through three points (unequal spacing).
        let (x0, x1, x2) = (f[i - 1], f[i], f[i + 1]);
        let (y0, y1, y2) = (a[i - 1], a[i], a[i + 1]);
        let d = (x0 - x1) * (x0 - x2) * (x1 - x2);
        let ca = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / d;
        let cb = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / d;
        let v = -cb / (2.0 * ca);
        (v.is_finite() && v > x0 && v < x2).then(|| v.exp())
    };
    let peak = refine(ip).or((ip > 0).then(|| pts[ip].f));
    let dip = (id != ip).then(|| refine(id).unwrap_or(pts[id].f));
    (peak, dip)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const TABLE1: TwoInertia = TwoInertia {
        j_m: 1.03e-3,
        j_l: 0.87e-3,
        k: 99.0,
        d_m: 8e-3,
        d_l: 1.71e-3,
    };
    const LAG: Lag = Lag {
        period_s: 1e-4,
        current_loop_hz: Some(1000.0),
    };

    /// Responses of `m` through `LAG` on a log grid, with a relative error `noise(i)`.
    fn synthetic(m: &TwoInertia, noise: impl Fn(usize) -> Complex<f64>) -> Response {
        let freq_hz: Vec<f64> = (0..80)
            .map(|i| 2.0 * 150f64.powf(i as f64 / 79.0))
            .collect();
        let mut r = Response {
            segments: 1,
            ..Default::default()
        };
        for (i, &f) in freq_hz.iter().enumerate() {
            let (gm, gl) = m.response(f);
            let l = LAG.at(f);
            r.g_m.push(gm * l * (1.0 + noise(i)));
            r.g_l.push(gl * l * (1.0 + noise(i + 1000)));
            r.coh_m.push(1.0);
            r.coh_l.push(1.0);
        }
        r.freq_hz = freq_hz;
        r
    }

    #[test]
    fn the_formulas_give_table_1s_resonances() {
        // √(99·(1/1.03e-3 + 1/0.87e-3))/2π and √(99/0.87e-3)/2π, by hand.
        assert_relative_eq!(TABLE1.resonance_hz(), 72.917, max_relative = 1e-4);
        assert_relative_eq!(TABLE1.antiresonance_hz(), 53.688, max_relative = 1e-4);
    }

    #[test]
    fn exact_data_gives_back_the_parameters() {
        let f = fit(&synthetic(&TABLE1, |_| Complex::default()), &LAG).unwrap();
        let m = f.model;
        for (got, want) in [
            (m.j_m, TABLE1.j_m),
            (m.j_l, TABLE1.j_l),
            (m.k, TABLE1.k),
            (m.d_m, TABLE1.d_m),
            (m.d_l, TABLE1.d_l),
        ] {
            assert_relative_eq!(got, want, max_relative = 1e-6);
        }
        assert!(f.rms_relative_error < 1e-8, "{}", f.rms_relative_error);
    }

    #[test]
    fn noisy_data_gives_them_within_a_few_percent() {
        // ±3 % deterministic pseudo-noise on every point.
        let noise = |i: usize| {
            let x = ((i as f64 * 12.9898).sin() * 43758.5453).fract();
            let y = ((i as f64 * 78.233).sin() * 12345.678).fract();
            Complex::new(0.03 * x, 0.03 * y)
        };
        let m = fit(&synthetic(&TABLE1, noise), &LAG).unwrap().model;
        for (got, want) in [(m.j_m, TABLE1.j_m), (m.j_l, TABLE1.j_l), (m.k, TABLE1.k)] {
            assert_relative_eq!(got, want, max_relative = 0.02);
        }
    }

    #[test]
    fn ignoring_the_lag_biases_the_fit() {
        // The current loop is part of the data; a fit that ignores it is measurably off.
        let data = synthetic(&TABLE1, |_| Complex::default());
        let none = Lag {
            period_s: 1e-4,
            current_loop_hz: None,
        };
        let f = fit(&data, &none).unwrap();
        assert!(f.rms_relative_error > 1e-3, "{}", f.rms_relative_error);
    }

    #[test]
    fn peak_and_dip_are_near_the_resonances() {
        let (p, d) = peak_and_dip(&synthetic(&TABLE1, |_| Complex::default()), &LAG);
        assert_relative_eq!(p.unwrap(), TABLE1.resonance_hz(), max_relative = 0.02);
        assert_relative_eq!(d.unwrap(), TABLE1.antiresonance_hz(), max_relative = 0.02);
    }

    #[test]
    fn too_few_points_are_refused() {
        let mut r = synthetic(&TABLE1, |_| Complex::default());
        r.freq_hz.truncate(2);
        r.g_m.truncate(2);
        r.g_l.truncate(2);
        assert!(matches!(fit(&r, &LAG), Err(FreqrespError::TooFewPoints(2))));
    }
}
