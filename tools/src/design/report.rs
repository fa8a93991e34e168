//! The whole analysis of a design request, as one serialisable report, and its text form.

use super::DesignError;
use super::closed_loop::{continuous_p_loop, discrete_loop};
use super::controller::{
    DiscreteController, DobParams, impedance_dob, impedance_force, pd_torsional,
};
use super::limits::{Limit, largest_stable};
use super::margins::{LoopGain, Margins};
use super::plant::{PlantParams, Side};
use super::rule::{RuleSettings, design, peak_dtheta};
use super::source::LinearController;
use backdrive_core::blocks::ObserverModel;
use serde::Serialize;

/// Gain ranges searched for limits.
const KP_RANGE: (f64, f64) = (1e-3, 1e6);
const VEL_RANGE: (f64, f64) = (1e-4, 1e3);

/// What the analysis needs.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// The plant.
    pub plant: PlantParams,
    /// Where it came from (config file or fit file).
    pub plant_source: String,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Largest expected external force [Nm].
    pub max_force: f64,
    /// Backlash half-width ε [rad].
    pub eps: f64,
    /// The rule's margin and damping.
    pub settings: RuleSettings,
    /// The config's controller.
    pub configured: LinearController,
}

/// A limit on each side of the backlash.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sides<T> {
    /// Inside the backlash (K = 0).
    pub free: T,
    /// In contact (K from the plant).
    pub contact: T,
}

impl Sides<Limit> {
    fn values(&self) -> Sides<Option<f64>> {
        Sides {
            free: self.free.value(),
            contact: self.contact.value(),
        }
    }
}

/// The velocity-gain limits of the impedance controllers at the config's rate.
#[derive(Debug, Clone, Serialize)]
pub struct VelocityLimits {
    /// Rate [Hz].
    pub rate_hz: f64,
    /// `impedance_force` (only the velocity loop is in the feedback path).
    pub impedance_force: Sides<Option<f64>>,
    /// `impedance_dob` with the two-inertia observer.
    pub impedance_dob: Sides<Option<f64>>,
    /// `impedance_dob` with the rigid observer.
    pub impedance_dob_rigid: Sides<Option<f64>>,
    /// The observer's Q cutoff used [Hz] (the config's, else 30 Hz).
    pub q_cutoff_hz: f64,
}

/// Whether the config's own controller is stable on each side.
#[derive(Debug, Clone, Serialize)]
pub struct ConfiguredCheck {
    /// Plug-in.
    pub plugin: String,
    /// Its gain (K' or K_p).
    pub k_p: f64,
    /// Stable inside the backlash / in contact.
    pub stable: Sides<bool>,
    /// Spectral radius of the sampled loop on each side.
    pub spectral_radius: Sides<f64>,
}

/// The result of `backdrive design`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Designed K' [Nm/rad].
    pub k_p: f64,
    /// Designed K_d [Nms/rad].
    pub k_d: f64,
    /// The rule in words.
    pub rule: String,
    /// Inputs of the rule.
    pub max_force_nm: f64,
    /// ε [rad].
    pub eps_rad: f64,
    /// Margin m and ζ.
    pub settings: RuleSettings,
    /// Quasi-static bound on |Δθ| under the largest force [rad].
    pub dtheta_bound_rad: f64,
    /// Peak |Δθ| of the sampled linear loop under the largest force held for 5 J_L/D_L [rad].
    pub predicted_peak_dtheta_rad: f64,
    /// The plant analysed and where it came from.
    pub plant: PlantParams,
    /// Source of the plant.
    pub plant_source: String,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Derivative low-pass cutoff of the PD [Hz].
    pub derivative_cutoff_hz: f64,
    /// Largest stable K', P only, continuous (Fig. 8) [Nm/rad].
    pub p_only_limit: Sides<Option<f64>>,
    /// Largest stable K' of the sampled PD at the designed K_d [Nm/rad].
    pub pd_limit: Sides<Option<f64>>,
    /// Margins of the designed PD, sampled.
    pub margins: Sides<Margins>,
    /// The impedance controllers' K_p limits [Nms/rad].
    pub velocity_gain_limit: VelocityLimits,
    /// The config's own controller at its gains.
    pub configured: ConfiguredCheck,
    #[serde(skip)]
    limits_text: [Sides<Limit>; 2],
}

fn sides(f: impl Fn(Side) -> Limit) -> Sides<Limit> {
    Sides {
        free: f(Side::Free),
        contact: f(Side::Contact),
    }
}

fn velocity_limits(inp: &Inputs, t: f64) -> VelocityLimits {
    let p = &inp.plant;
    let dob = match inp.configured {
        LinearController::ImpedanceDob(d) => d,
        _ => DobParams {
            k_p: 0.0,
            observer: ObserverModel::TwoInertia,
            q_cutoff_hz: 30.0,
            j_model: p.j_l,
            d_model: p.d_l,
            nominal: backdrive_core::blocks::NominalPlant {
                j_m: p.j_m,
                d_m: p.d_m,
                j_l: p.j_l,
                d_l: p.d_l,
            },
        },
    };
    let lim = |make: &dyn Fn(f64) -> DiscreteController| {
        sides(|s| {
            largest_stable(
                |g| discrete_loop(p, s, t, &make(g)).is_stable(),
                VEL_RANGE.0,
                VEL_RANGE.1,
            )
        })
        .values()
    };
    let with = |o: ObserverModel| {
        move |g: f64| {
            impedance_dob(
                &DobParams {
                    k_p: g,
                    observer: o,
                    ..dob
                },
                t,
            )
        }
    };
    VelocityLimits {
        rate_hz: inp.rate_hz,
        impedance_force: lim(&|g| impedance_force(g, t)),
        impedance_dob: lim(&with(ObserverModel::TwoInertia)),
        impedance_dob_rigid: lim(&with(ObserverModel::Rigid)),
        q_cutoff_hz: dob.q_cutoff_hz,
    }
}

fn configured_check(inp: &Inputs, t: f64) -> ConfiguredCheck {
    let (k_p, c) = match &inp.configured {
        LinearController::PdTorsional {
            k_p,
            k_d,
            derivative_cutoff_hz,
        } => (*k_p, pd_torsional(*k_p, *k_d, *derivative_cutoff_hz, t)),
        LinearController::ImpedanceForce { k_p } => (*k_p, impedance_force(*k_p, t)),
        LinearController::ImpedanceDob(d) => (d.k_p, impedance_dob(d, t)),
    };
    let cl = |s| discrete_loop(&inp.plant, s, t, &c);
    let (f, k) = (cl(Side::Free), cl(Side::Contact));
    ConfiguredCheck {
        plugin: inp.configured.plugin().into(),
        k_p,
        stable: Sides {
            free: f.is_stable(),
            contact: k.is_stable(),
        },
        spectral_radius: Sides {
            free: f.growth(),
            contact: k.growth(),
        },
    }
}

/// Runs the rule and every analysis.
pub fn analyse(inp: &Inputs) -> Result<Report, DesignError> {
    if !(inp.rate_hz.is_finite() && inp.rate_hz > 0.0) {
        return Err(DesignError::Argument(format!(
            "rate_hz = {} must be > 0",
            inp.rate_hz
        )));
    }
    inp.plant.validate(&inp.plant_source)?;
    let p = &inp.plant;
    let t = 1.0 / inp.rate_hz;
    let g = design(p, inp.max_force, inp.eps, inp.settings)?;
    let cutoff = match inp.configured {
        LinearController::PdTorsional {
            derivative_cutoff_hz,
            ..
        } => derivative_cutoff_hz,
        _ => 1000.0,
    };
    let hold = if p.d_l > 0.0 {
        5.0 * p.j_l / p.d_l
    } else {
        1.0
    };
    let peak = peak_dtheta(p, &g, cutoff, t, inp.max_force, hold.min(10.0));
    let p_only = sides(|s| {
        largest_stable(
            |k| continuous_p_loop(p, s, k).is_stable(),
            KP_RANGE.0,
            KP_RANGE.1,
        )
    });
    let pd = sides(|s| {
        largest_stable(
            |k| discrete_loop(p, s, t, &pd_torsional(k, g.k_d, cutoff, t)).is_stable(),
            KP_RANGE.0,
            KP_RANGE.1,
        )
    });
    let designed = pd_torsional(g.k_p, g.k_d, cutoff, t);
    let margins = Sides {
        free: LoopGain::new(p, Side::Free, t, &designed).margins(),
        contact: LoopGain::new(p, Side::Contact, t, &designed).margins(),
    };
    Ok(Report {
        k_p: g.k_p,
        k_d: g.k_d,
        rule: g.rule,
        max_force_nm: inp.max_force,
        eps_rad: inp.eps,
        settings: inp.settings,
        dtheta_bound_rad: g.dtheta_bound_rad,
        predicted_peak_dtheta_rad: peak,
        plant: *p,
        plant_source: inp.plant_source.clone(),
        rate_hz: inp.rate_hz,
        derivative_cutoff_hz: cutoff,
        p_only_limit: p_only.values(),
        pd_limit: pd.values(),
        margins,
        velocity_gain_limit: velocity_limits(inp, t),
        configured: configured_check(inp, t),
        limits_text: [p_only, pd],
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("—".into(), |v| format!("{v:.digits$}"))
}

fn margin_line(m: &Margins) -> String {
    format!(
        "phase {} ° at {} Hz, gain {} dB at {} Hz{}, modulus {:.3} at {:.1} Hz",
        opt(m.phase_margin_deg, 1),
        opt(m.phase_margin_hz, 1),
        opt(m.gain_margin_db, 1),
        opt(m.gain_margin_hz, 1),
        m.lower_gain_margin_db
            .map_or(String::new(), |d| format!(" (lower {d:.1} dB)")),
        m.modulus_margin,
        m.modulus_margin_hz
    )
}

impl Report {
    /// The text summary.
    pub fn text(&self) -> String {
        let [p_only, pd] = &self.limits_text;
        let v = &self.velocity_gain_limit;
        let sv = |s: &Sides<Option<f64>>| {
            format!("free {}, contact {}", opt(s.free, 3), opt(s.contact, 3))
        };
        let c = &self.configured;
        let verdict = |b: bool| if b { "stable" } else { "UNSTABLE" };
        let (res, anti) = self.plant.resonances_hz();
        format!(
            "backdrive design  (F_max {f} Nm, ε {eps:.3} mrad, {rate} Hz)\n\
             \x20 plant          {src}: J_M {jm:e}, D_M {dm:e}, K {k}, J_L {jl:e}, D_L {dl:e}, current loop {cl} Hz \
             (resonance {res:.1} Hz, antiresonance {anti:.1} Hz)\n\
             \x20 gains          K' = {kp:.4} Nm/rad, K_d = {kd:.4} Nms/rad\n\
             \x20 rule           {rule}\n\
             \x20 Δθ under F_max bound {bound:.3} mrad, sampled linear loop peak {peak:.3} mrad (ε {eps:.3} mrad)\n\
             \x20 K' limit, P only (continuous, Fig. 8)   free {pf}, contact {pc}\n\
             \x20 K' limit, PD at K_d = {kd:.4} ({rate} Hz)   free {df}, contact {dc}\n\
             \x20 margins free   {mf}\n\
             \x20 margins contact {mc}\n\
             \x20 K_p limit at {rate} Hz [Nms/rad]: impedance_force {vf}; impedance_dob (two-inertia, Q {q} Hz) {vd}; rigid DOB {vr}\n\
             \x20 configured     {plug} at gain {ckp}: {sf} free (|z| {rf:.4}), {sc} in contact (|z| {rc:.4})\n",
            f = self.max_force_nm,
            eps = self.eps_rad * 1e3,
            rate = self.rate_hz,
            src = self.plant_source,
            jm = self.plant.j_m,
            dm = self.plant.d_m,
            k = self.plant.k,
            jl = self.plant.j_l,
            dl = self.plant.d_l,
            cl = self.plant.current_loop_hz,
            kp = self.k_p,
            kd = self.k_d,
            rule = self.rule,
            bound = self.dtheta_bound_rad * 1e3,
            peak = self.predicted_peak_dtheta_rad * 1e3,
            pf = p_only.free.describe(2),
            pc = p_only.contact.describe(2),
            df = pd.free.describe(2),
            dc = pd.contact.describe(2),
            mf = margin_line(&self.margins.free),
            mc = margin_line(&self.margins.contact),
            vf = sv(&v.impedance_force),
            vd = sv(&v.impedance_dob),
            vr = sv(&v.impedance_dob_rigid),
            q = v.q_cutoff_hz,
            plug = c.plugin,
            ckp = c.k_p,
            sf = verdict(c.stable.free),
            sc = verdict(c.stable.contact),
            rf = c.spectral_radius.free,
            rc = c.spectral_radius.contact,
        )
    }
}
