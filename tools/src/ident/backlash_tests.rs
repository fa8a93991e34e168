//! The detector on synthetic benches: the Table I motor under a PI velocity loop on its
//! encoder's backward difference (like the `reversal` plug-in, torque held over the period),
//! the load on a dead-zone spring, integrated finely; encoders quantised.

use super::*;
use approx::assert_relative_eq;

const T: f64 = 1e-4;
const HALF: f64 = 0.25;
const SPEED: f64 = 0.2;

/// Encoder angles of the Table I bench behind a backlash of half width `eps`, the motor
/// reversing every `HALF` s `reversals` times; `bits` quantises both encoders.
fn bench(eps: f64, reversals: u32, bits: Option<u32>) -> (Vec<f64>, Vec<f64>, Vec<Reversal>) {
    let (j_m, d_m, k, j_l, d_l) = (1.03e-3, 8.0e-3, 99.0, 0.870e-3, 1.71e-3);
    let (k_p, k_i) = (0.3, 3.0);
    let sub = 100;
    let h = T / sub as f64;
    let samples = ((f64::from(reversals) + 1.0) * HALF / T).round() as usize;
    let reference = |t: f64| {
        if ((t / HALF).floor() as i64) % 2 == 0 {
            SPEED
        } else {
            -SPEED
        }
    };
    let quantise = |x: f64| match bits {
        Some(b) => {
            let q = std::f64::consts::TAU / f64::from(1u32 << b);
            (x / q).round() * q
        }
        None => x,
    };
    let (mut th_m, mut w_m, mut th_l, mut w_l) = (0.0, 0.0, 0.0, 0.0);
    let (mut integral, mut prev) = (0.0, None::<f64>);
    let (mut m, mut l, mut refs) = (Vec::new(), Vec::new(), Vec::new());
    for n in 0..samples {
        let (em, el) = (quantise(th_m), quantise(th_l));
        m.push(em);
        l.push(el);
        let r = reference(n as f64 * T);
        refs.push(r);
        let omega = prev.map_or(0.0, |p| (em - p) / T);
        prev = Some(em);
        integral += k_i * (r - omega) * T;
        let torque = k_p * (r - omega) + integral;
        for _ in 0..sub {
            let dz = th_m - th_l;
            let shaft = if dz > eps {
                k * (dz - eps)
            } else if dz < -eps {
                k * (dz + eps)
            } else {
                0.0
            };
            w_m += (torque - d_m * w_m - shaft) / j_m * h;
            w_l += (shaft - d_l * w_l) / j_l * h;
            th_m += w_m * h;
            th_l += w_l * h;
        }
    }
    let rev = reversals_from_reference(T, &refs);
    (m, l, rev)
}

#[test]
fn reversals_are_the_sign_changes_of_the_reference() {
    let r = reversals_from_reference(0.5, &[0.0, 1.0, 1.0, -2.0, 0.0, -1.0, 3.0, f64::NAN]);
    assert_eq!(
        r,
        [
            Reversal {
                time_s: 1.5,
                direction: -1.0
            },
            Reversal {
                time_s: 3.0,
                direction: 1.0
            }
        ]
    );
}

#[test]
fn width_of_6_mrad_read_from_20_bit_encoders() {
    let (m, l, rev) = bench(6e-3, 8, Some(20));
    assert_eq!(rev.len(), 8);
    let e = estimate(T, &m, &l, &rev).unwrap();
    assert_relative_eq!(e.eps_rad, 6e-3, max_relative = 0.02);
    assert!(e.widths.len() >= 4, "{:?}", e.widths);
    assert!(e.eps_spread_rad < 0.05 * 6e-3, "{e:?}");
    for w in &e.widths {
        // The load separates before it is hit, and the faces are on either side of zero.
        assert!(
            w.t1_s < w.t2_s && w.dtheta_t1_rad * w.dtheta_t2_rad < 0.0,
            "{w:?}"
        );
    }
}

#[test]
fn narrow_and_wide_backlash_and_ideal_encoders() {
    for (eps, bits) in [(2e-3, Some(20)), (12e-3, Some(20)), (6e-3, None)] {
        let (m, l, rev) = bench(eps, 6, bits);
        let e = estimate(T, &m, &l, &rev).unwrap();
        assert_relative_eq!(e.eps_rad, eps, max_relative = 0.03);
    }
}

#[test]
fn contacts_start_where_the_shaft_starts_to_twist() {
    let (m, l, _) = bench(6e-3, 1, None);
    let c = find_contacts(T, &m, &l);
    let first = c.first().expect("the motor catches the load");
    assert_eq!(first.side, 1.0);
    assert_relative_eq!(first.face_rad, 6e-3, max_relative = 0.01);
    // The load rests mid-backlash until the motor reaches it: the hit is where the encoders'
    // difference first passes ε (within a sample).
    let k = (0..m.len()).find(|&k| m[k] - l[k] > 6e-3).unwrap();
    assert!(
        (first.enter_s - k as f64 * T).abs() <= T,
        "{first:?} vs sample {k}"
    );
    assert!(first.leave_s > first.enter_s);
}

#[test]
fn no_backlash_is_no_separation() {
    let (m, l, rev) = bench(0.0, 4, Some(20));
    match estimate(T, &m, &l, &rev) {
        Err(e @ BacklashError::NoSeparation { reversals: 4, .. }) => {
            assert!(e.to_string().contains("no separation was seen"), "{e}")
        }
        other => panic!("expected no separation, got {other:?}"),
    }
}

#[test]
fn bad_input_is_named() {
    let (m, l, rev) = bench(6e-3, 1, Some(20));
    assert_eq!(estimate(T, &m, &l, &[]), Err(BacklashError::NoReversal));
    // The motor never moves: no contact.
    let still = vec![0.0; m.len()];
    let e = estimate(T, &still, &still, &rev).unwrap_err();
    assert!(
        matches!(e, BacklashError::NoContact { reversals: 1, .. }),
        "{e}"
    );
    let e = estimate(T, &m, &l[1..], &rev).unwrap_err();
    assert!(e.to_string().contains("load-encoder samples"), "{e}");
    let mut bad = l.clone();
    bad[7] = f64::NAN;
    let e = estimate(T, &m, &bad, &rev).unwrap_err();
    assert!(e.to_string().contains("sample 7"), "{e}");
}
