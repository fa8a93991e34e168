//! The model against closed-form solutions, and the exact integrator against a fine RK4
//! reference.

use super::*;
use crate::config::{SineProfile, StepProfile};
use approx::assert_relative_eq;

fn constant(d: f64) -> DisturbanceConfig {
    DisturbanceConfig {
        constant: d,
        lowpass_hz: None,
        ..Default::default()
    }
}

/// The paper's load: with no control, impacts in the backlash.
fn paper_step() -> DisturbanceConfig {
    DisturbanceConfig::paper()
}

/// Table I with a backlash wide enough that the load never reaches the motor.
fn free_load() -> PlantConfig {
    PlantConfig {
        backlash_eps: 10.0,
        ..Default::default()
    }
}

fn with_substep(h: f64) -> PlantConfig {
    PlantConfig {
        max_substep_s: h,
        ..Default::default()
    }
}

/// Every state after each of `periods` periods, with command `u(k, plant)` before period k.
fn states<I: Integrator>(
    mut p: Plant<I>,
    periods: usize,
    u: impl Fn(usize, &Plant<I>) -> f64,
) -> Vec<State> {
    (0..periods)
        .map(|k| {
            p.set_command(u(k, &p));
            p.advance();
            p.x
        })
        .collect()
}

/// max |a − b| per state component over two runs.
fn worst(a: &[State], b: &[State]) -> State {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .fold(State::zeros(), |w, (x, y)| w.sup(&(x - y).abs()))
}

/// A state's components, compactly.
fn show(x: &State) -> String {
    let v: Vec<String> = x.iter().map(|v| format!("{v:.1e}")).collect();
    format!("[{}]", v.join(", "))
}

#[test]
fn free_load_inside_backlash_follows_first_order_solution() {
    let c = free_load();
    let d = 0.02;
    let mut p = Plant::new(&c, &constant(d), 1e-4);
    for k in 1..=5000 {
        p.advance();
        let t = k as f64 * 1e-4;
        let exact = d / c.d_l * (1.0 - (-t * c.d_l / c.j_l).exp());
        assert_relative_eq!(p.omega_l(), exact, max_relative = 1e-9, epsilon = 1e-12);
        assert_eq!(p.shaft_torque(), 0.0);
        assert_eq!(p.omega_m(), 0.0);
        // The model response is the same ODE, so it matches ω_L while free.
        assert_relative_eq!(p.omega_model(), p.omega_l(), max_relative = 1e-12);
    }
}

/// A step whose edges fall inside control periods (and off the substep grid) acts from its
/// own times on: ω_L of a free load follows the closed-form response to the exact pulse.
#[test]
fn step_edges_inside_a_period_act_at_their_own_times() {
    let c = free_load();
    let (a, t_on, t_off) = (0.02, 0.012_345_6, 0.031_234_5);
    let d = DisturbanceConfig {
        step: Some(StepProfile {
            amplitude: a,
            start_s: t_on,
            end_s: t_off,
        }),
        lowpass_hz: None,
        ..Default::default()
    };
    let tau = c.j_l / c.d_l;
    let rise = |t: f64| a / c.d_l * (1.0 - (-(t - t_on).max(0.0) / tau).exp());
    let closed = |t: f64| {
        if t <= t_off {
            rise(t)
        } else {
            rise(t_off) * (-(t - t_off) / tau).exp()
        }
    };
    let mut p = Plant::new(&c, &d, 1e-3);
    for k in 1..=60 {
        p.advance();
        let t = k as f64 * 1e-3;
        assert_relative_eq!(
            p.omega_l(),
            closed(t),
            max_relative = 1e-10,
            epsilon = 1e-15
        );
    }
    assert!(closed(t_off) > 0.1, "the pulse moves the load");
}

/// A sine load on a free load: ω_L follows the closed-form forced response of
/// J_L ω̇ + D_L ω = A sin(2π f t + φ) from rest, with 27 control periods per sine period.
#[test]
fn sine_load_is_integrated_exactly() {
    let c = free_load();
    let (a, f, phi) = (0.01, 37.0, 0.3);
    let d = DisturbanceConfig {
        sine: Some(SineProfile {
            amplitude: a,
            frequency_hz: f,
            phase_rad: phi,
        }),
        lowpass_hz: None,
        ..Default::default()
    };
    let w = 2.0 * PI * f;
    let (jl, dl) = (c.j_l, c.d_l);
    let lag = (jl * w).atan2(dl);
    let gain = a / (dl * dl + jl * jl * w * w).sqrt();
    let forced = |t: f64| gain * (w * t + phi - lag).sin();
    let closed = |t: f64| forced(t) - forced(0.0) * (-t * dl / jl).exp();
    let mut p = Plant::new(&c, &d, 1e-3);
    for k in 1..=200 {
        p.advance();
        let t = k as f64 * 1e-3;
        assert_relative_eq!(p.omega_l(), closed(t), epsilon = 1e-12 * gain);
    }
}

#[test]
fn rigid_contact_reaches_viscous_steady_state() {
    let c = PlantConfig {
        backlash_eps: 0.0,
        ..Default::default()
    };
    let torque = 0.05;
    let mut p = Plant::new(&c, &constant(0.0), 1e-3);
    p.set_command(torque);
    for _ in 0..10_000 {
        // 10 s: 50 time constants J_all/D_all, and the lightly damped shaft resonance
        // (decay ≈ 2.3 /s) has died out to ~1e-10 of its start.
        p.advance();
    }
    assert_relative_eq!(p.omega_m(), torque / (c.d_m + c.d_l), max_relative = 1e-6);
    assert_relative_eq!(p.omega_l(), torque / (c.d_m + c.d_l), max_relative = 1e-6);
    // Shaft torque then carries the load's friction: T_s = D_L ω.
    assert_relative_eq!(p.shaft_torque(), c.d_l * p.omega_l(), max_relative = 1e-5);
}

#[test]
fn dead_zone_transmits_nothing_inside_and_k_times_excess_outside() {
    let c = PlantConfig::default();
    let mut p = Plant::new(&c, &constant(0.02), 1e-4);
    let (mut inside, mut outside) = (0, 0);
    for _ in 0..3000 {
        p.advance();
        let dt = p.dtheta();
        if dt.abs() <= c.backlash_eps {
            assert_eq!(p.shaft_torque(), 0.0, "Δθ = {dt}");
            inside += 1;
        } else {
            let excess = dt - dt.signum() * c.backlash_eps;
            assert_relative_eq!(p.shaft_torque(), c.k * excess, max_relative = 1e-12);
            outside += 1;
        }
    }
    assert!(
        inside > 10 && outside > 10,
        "inside {inside}, outside {outside}"
    );
    assert_eq!(dead_zone(0.006, 0.006), 0.0);
    assert_eq!(dead_zone(-0.007, 0.006), -0.007 + 0.006);
}

/// A frictionless motor coasting at v across the gap into a resting load: contact begins at
/// t₁ = ε / v (off the substep grid), lasts half a shaft oscillation π/ω_n, and the bodies part
/// with their relative velocity reversed. Every sample matches the closed form to 1e-10 rad/s;
/// switching sides at the next substep end instead of at the crossing is off by ≈ 3e-6.
#[test]
fn a_crossing_is_located_at_its_closed_form_time() {
    let c = PlantConfig {
        d_m: 0.0,
        d_l: 0.0,
        ..Default::default()
    };
    let (jm, jl, eps, v) = (c.j_m, c.j_l, c.backlash_eps, 0.7);
    let wn = (c.k * (1.0 / jm + 1.0 / jl)).sqrt();
    let (t1, t2) = (eps / v, eps / v + PI / wn);
    let t3 = t2 + 2.0 * eps / v;
    let (vcm, fm, fl) = (jm * v / (jm + jl), jl / (jm + jl), jm / (jm + jl));
    // Relative velocity d/dt Δθ and Δθ at t.
    let rel = |t: f64| {
        if t < t1 {
            (v, v * t)
        } else if t < t2 {
            let s = wn * (t - t1);
            (v * s.cos(), eps + v / wn * s.sin())
        } else {
            (-v, eps - v * (t - t2))
        }
    };
    let mut p = Plant::new(&c, &constant(0.0), 1e-4);
    p.x[W_M] = v;
    let mut contact = 0;
    for k in 1..((t3 / 1e-4) as usize) {
        p.advance();
        let (dv, dth) = rel(k as f64 * 1e-4);
        let (wm, wl) = if k as f64 * 1e-4 < t1 {
            (v, 0.0)
        } else {
            (vcm + fm * dv, vcm - fl * dv)
        };
        assert_relative_eq!(p.omega_m(), wm, epsilon = 1e-10);
        assert_relative_eq!(p.omega_l(), wl, epsilon = 1e-10);
        assert_relative_eq!(p.dtheta(), dth, epsilon = 1e-12);
        contact += (p.shaft_torque() > 0.0) as usize;
    }
    assert_eq!(contact, ((t2 / 1e-4) as usize) - ((t1 / 1e-4) as usize));
}

/// The exact integrator against RK4 with a 10x finer substep than the simulator's, in the
/// paper's uncontrolled case with impacts: every state agrees to within RK4's own error.
#[test]
fn exact_matches_a_fine_rk4_reference_with_impacts() {
    let run_exact = states(
        Plant::new(&with_substep(1e-5), &paper_step(), 1e-4),
        5000,
        |_, _| 0.0,
    );
    let fine = Plant::<Rk4>::with_integrator(&with_substep(1e-6), &paper_step(), 1e-4);
    let run_ref = states(fine, 5000, |_, _| 0.0);
    let w = worst(&run_exact, &run_ref);
    eprintln!("exact vs RK4 (1 µs) with impacts: max |Δx| = {}", show(&w));
    // RK4 itself is within ≈ 2e-11 rad/s of its limit here (halving 1 µs changes it by that).
    assert!(w[W_L] < 1e-9 && w[W_M] < 1e-9, "{}", show(&w));
    assert!(w[TH_M] < 1e-12 && w[TH_L] < 1e-12, "{}", show(&w));
    // ...and the scenario really has impacts.
    let peak = run_exact.iter().map(|x| x[W_L]).fold(0.0, f64::max);
    assert!(peak > 0.1, "peak {peak}");
}

/// A command that shakes the motor back and forth across the gap, with velocity feedback.
fn shaker<I: Integrator>(p: &Plant<I>) -> f64 {
    0.05 * (2.0 * PI * 20.0 * p.time()).sin() - 0.01 * p.omega_m()
}

/// The same at 1 kHz in closed loop (the command changing every period, the motor hitting
/// the load one way and the other), with 100 dead-zone checks per period.
#[test]
fn exact_matches_a_fine_rk4_reference_in_closed_loop_at_1khz() {
    let exact = Plant::new(&with_substep(1e-5), &paper_step(), 1e-3);
    let run_exact = states(exact, 300, |_, p| shaker(p));
    let fine = Plant::<Rk4>::with_integrator(&with_substep(1e-6), &paper_step(), 1e-3);
    let run_ref = states(fine, 300, |_, p| shaker(p));
    let w = worst(&run_exact, &run_ref);
    eprintln!(
        "exact vs RK4 (1 µs) closed loop at 1 kHz: max |Δx| = {}",
        show(&w)
    );
    assert!(w[W_L] < 1e-9 && w[W_M] < 1e-9, "{}", show(&w));
    let impacts = run_exact
        .windows(2)
        .filter(|x| {
            (x[0][TH_M] - x[0][TH_L]).abs() <= 6e-3 && (x[1][TH_M] - x[1][TH_L]).abs() > 6e-3
        })
        .count();
    eprintln!("{impacts} impacts");
    assert!(impacts >= 10, "{impacts} impacts");
}

/// The exact motion does not depend on the substep: finer dead-zone checks change nothing but
/// rounding when no contact is shorter than a substep.
#[test]
fn exact_motion_does_not_depend_on_the_substep() {
    let a = states(
        Plant::new(&with_substep(1e-5), &paper_step(), 1e-4),
        5000,
        |_, _| 0.0,
    );
    let b = states(
        Plant::new(&with_substep(1e-6), &paper_step(), 1e-4),
        5000,
        |_, _| 0.0,
    );
    let w = worst(&a, &b);
    eprintln!("exact, 10 µs vs 1 µs checks: max |Δx| = {}", show(&w));
    assert!(w[W_L] < 1e-11 && w[W_M] < 1e-11, "{}", show(&w));
}

/// The RK4 reference converges: halving its substep changes ω_L by less than 1e-5 rad/s at
/// every sample in the case with impacts (the foundation's convergence test, on RK4 itself).
#[test]
fn reference_substep_halving_converges_with_impacts() {
    let run = |h: f64| {
        let p = Plant::<Rk4>::with_integrator(&with_substep(h), &paper_step(), 1e-4);
        states(p, 5000, |_, _| 0.0)
    };
    let w = worst(&run(1e-5), &run(0.5e-5));
    eprintln!("RK4 substep halving with impacts: max |Δx| = {}", show(&w));
    assert!(w[W_L] < 1e-5, "max |Δω_L| = {:e} rad/s", w[W_L]);
}

#[test]
fn quantisation_rounds_to_counts() {
    let q = 2.0 * PI / (1u64 << 20) as f64;
    assert_eq!(quantise(0.4 * q, Some(20)), 0.0);
    assert_relative_eq!(quantise(2.6 * q, Some(20)), 3.0 * q);
    assert_eq!(quantise(0.123, None), 0.123);
}
