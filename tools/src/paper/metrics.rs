//! The metrics table of a comparison, as `metrics.csv` and `metrics.md`.

use super::Method;
use super::analysis::Metrics;
use anyhow::Context;
use std::path::Path;

fn fmt_opt(v: Option<f64>, scale: f64, prec: usize) -> String {
    v.map_or("—".to_string(), |x| format!("{:.*}", prec, x * scale))
}

/// Writes `metrics.csv` and `metrics.md`; returns the Markdown table.
pub fn write_metrics(out: &Path, rows: &[(Method, Metrics)]) -> anyhow::Result<String> {
    let mut csv = String::from(
        "method,controller,max_abs_dtheta_rad,within_backlash,time_in_contact_s,impacts,omega_l_rms_error,omega_l_max_error,peak_abs_shaft_torque,d_hat_rms_error\n",
    );
    let mut md = String::from(
        "| method | controller | max \\|Δθ\\| [mrad] | within ε | time in contact [ms] | impacts | ω_L RMS error [rad/s] | ω_L max error [rad/s] | peak \\|T_s\\| [Nm] | d̂_L RMS error [Nm] |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (m, x) in rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            m.name,
            m.exp.controller.plugin,
            x.max_abs_dtheta,
            x.within_backlash,
            x.time_in_contact_s,
            x.impacts,
            x.omega_l_rms_error,
            x.omega_l_max_error,
            x.peak_shaft_torque,
            x.d_hat_rms_error
                .map_or("NaN".to_string(), |v| v.to_string())
        ));
        md.push_str(&format!(
            "| {} | {} | {:.3} | {} | {:.1} | {} | {:.4} | {:.4} | {:.4} | {} |\n",
            m.name,
            m.exp.controller.plugin,
            x.max_abs_dtheta * 1e3,
            if x.within_backlash { "yes" } else { "no" },
            x.time_in_contact_s * 1e3,
            x.impacts,
            x.omega_l_rms_error,
            x.omega_l_max_error,
            x.peak_shaft_torque,
            fmt_opt(x.d_hat_rms_error, 1.0, 5),
        ));
    }
    for (name, text) in [("metrics.csv", &csv), ("metrics.md", &md)] {
        let path = out.join(name);
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_error_names_the_full_path() {
        let dir = tempfile::tempdir().unwrap();
        let md = write_metrics(dir.path(), &[]).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join("metrics.md")).unwrap(),
            md
        );
        let missing = dir.path().join("no-such-folder");
        let err = format!("{:#}", write_metrics(&missing, &[]).unwrap_err());
        let csv = missing.join("metrics.csv");
        assert!(err.contains(&*csv.to_string_lossy()), "{err}");
    }
}
