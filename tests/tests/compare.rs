//! `backdrive compare` through real processes: the paper's Section IV claims as this
//! simulation shows them, and the files a user gets.

use backdrive_e2e::*;
use std::collections::HashMap;

fn metrics(dir: &std::path::Path) -> HashMap<String, HashMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            let row: HashMap<String, String> = header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect();
            (row["method"].clone(), row)
        })
        .collect()
}

fn num(m: &HashMap<String, HashMap<String, String>>, method: &str, col: &str) -> f64 {
    m[method][col]
        .parse()
        .unwrap_or_else(|_| panic!("{method}.{col} = {}", m[method][col]))
}

#[test]
fn paper_comparison_reproduces_section_iv_claims() {
    let dir = scratch("compare");
    let cfgs: Vec<String> = ["none", "proposed", "conv1", "conv1_rigid", "conv2"]
        .iter()
        .map(|n| config(&format!("paper/{n}.ron")).display().to_string())
        .collect();
    let mut args = vec!["compare"];
    args.extend(cfgs.iter().map(String::as_str));
    let out_dir = dir.display().to_string();
    args.extend(["--out", &out_dir]);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);

    let m = metrics(&dir);
    assert_eq!(m.len(), 5);
    for ok in ["proposed", "conv2"] {
        assert_eq!(m[ok]["within_backlash"], "true", "{ok} must stay within ε");
        assert_eq!(num(&m, ok, "impacts"), 0.0);
    }
    for bad in ["conv1", "none"] {
        assert_eq!(
            m[bad]["within_backlash"], "false",
            "{bad} must leave the backlash"
        );
        assert!(num(&m, bad, "impacts") >= 1.0);
    }
    // none's ω_L stays far below the model: its error is most of the model's peak.
    let none_trace = dir.join("none.csv");
    let peak = column(&none_trace, "omega_model")
        .iter()
        .cloned()
        .fold(0.0, f64::max);
    assert!(num(&m, "none", "omega_l_max_error") > 0.5 * peak);
    // The rigid-body observer's estimate error is many times the two-inertia one's.
    let (rigid, two) = (
        num(&m, "conv1_rigid", "d_hat_rms_error"),
        num(&m, "conv1", "d_hat_rms_error"),
    );
    assert!(rigid > 5.0 * two, "rigid {rigid} vs two-inertia {two}");
    // The proposed method's ω_L error is no larger than conv1's.
    assert!(num(&m, "proposed", "omega_l_rms_error") <= num(&m, "conv1", "omega_l_rms_error"));
    assert!(num(&m, "proposed", "omega_l_max_error") <= num(&m, "conv1", "omega_l_max_error"));
    // Methods without an estimate say so.
    assert_eq!(m["proposed"]["d_hat_rms_error"], "NaN");

    // Every figure in both formats, the Markdown table, and one extended trace per method.
    for f in ["fig12", "fig14", "fig15", "fig16"] {
        for ext in ["png", "svg"] {
            let p = dir.join(format!("{f}.{ext}"));
            assert!(
                std::fs::metadata(&p)
                    .map(|x| x.len() > 1000)
                    .unwrap_or(false),
                "{}",
                p.display()
            );
        }
    }
    let png = std::fs::read(dir.join("fig14.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        std::fs::read_to_string(dir.join("fig15.svg"))
            .unwrap()
            .contains("<svg")
    );
    // Figures name methods by what they are, and the self-excited rigid-body DOB run gets a
    // panel of its own in Fig. 16 (its 0.4 Nm would flatten the others' 0.1 Nm).
    let fig16 = std::fs::read_to_string(dir.join("fig16.svg")).unwrap();
    for label in [
        "proposed",
        "conv1 (two-inertia DOB)",
        "conv2 (force sensor)",
    ] {
        assert!(fig16.contains(label), "{label} not in fig16.svg");
    }
    assert!(fig16.contains("conv1 (rigid-body DOB) on its own scale"));
    assert!(!fig16.contains(">conv1_rigid<"), "a file name as a label");
    // Not on a terminal: one plain line per run, no progress-bar frames.
    assert!(!out.stderr.contains('\r'), "{:?}", out.stderr);
    assert_eq!(out.stderr.matches(" done (").count(), 5, "{}", out.stderr);
    assert!(
        std::fs::read_to_string(dir.join("metrics.md"))
            .unwrap()
            .contains("| conv1_rigid |")
    );
    let header = std::fs::read_to_string(dir.join("conv1.csv")).unwrap();
    assert!(header.starts_with(
        "t,theta_m,theta_l,omega_m,omega_l,dtheta,torque_ref,torque_motor,shaft_torque,d_l,omega_model,d_hat,omega_l_ref\n"
    ));
    let d_hat = column(&dir.join("conv1.csv"), "d_hat");
    assert!(d_hat.iter().all(|x| x.is_finite()));
    assert!(
        column(&dir.join("proposed.csv"), "d_hat")
            .iter()
            .all(|x| x.is_nan())
    );
}

#[test]
fn one_khz_variants_are_stable_and_keep_the_ordering() {
    let dir = scratch("compare1k");
    let cfgs: Vec<String> = ["proposed", "conv1", "conv2"]
        .iter()
        .map(|n| config(&format!("paper/1khz/{n}.ron")).display().to_string())
        .collect();
    let mut args = vec!["compare"];
    args.extend(cfgs.iter().map(String::as_str));
    let out_dir = dir.display().to_string();
    args.extend(["--out", &out_dir]);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let m = metrics(&dir);
    assert_eq!(m["proposed"]["within_backlash"], "true");
    for k in ["proposed", "conv1", "conv2"] {
        // Stable: the error stays within the model's own scale (a diverging loop reaches 1e50).
        assert!(num(&m, k, "omega_l_max_error") < 1.0, "{k}: {:?}", m[k]);
    }
    assert!(num(&m, "proposed", "omega_l_rms_error") <= num(&m, "conv1", "omega_l_rms_error"));
}
