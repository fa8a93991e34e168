//! A multi-axis run as one method per axis, so the metrics table has a row per axis (each
//! against its own backlash) and the figures a curve per axis.

use super::Method;
use super::analysis::Trace;
use anyhow::bail;
use backdrive_core::config::DriverSections;
use backdrive_plant_sim::{AxisConfig, PlantConfig, SimConfig};

/// `method` and its trace `tr` split per axis: `<name>/axis<j>` with axis j's one-axis
/// experiment and columns. A one-axis run is returned as it is.
pub fn per_axis(method: &Method, tr: &Trace) -> anyhow::Result<(Vec<Method>, Vec<Trace>)> {
    let n = tr.axis_count();
    if n == 1 {
        return Ok((vec![method.clone()], vec![tr.clone()]));
    }
    let axes = SimConfig::from_experiment(&method.exp, &method.name)?.axes();
    if axes.len() != n {
        bail!(
            "{}: the trace has {n} axes but the experiment {}",
            method.name,
            axes.len()
        );
    }
    let mut methods = Vec::with_capacity(n);
    for (j, a) in axes.into_iter().enumerate() {
        let mut exp = method.exp.clone();
        SimConfig::with_axes(vec![a], &method.name)?.store(&mut exp)?;
        methods.push(Method {
            name: format!("{}/axis{j}", method.name),
            config: method.config.clone(),
            exp,
        });
    }
    Ok((methods, (0..n).map(|j| tr.axis(j)).collect()))
}

/// Each axis' backlash half-width ε [rad] as a bench's driver sections state it (`axes`, or
/// `plant` for one axis; defaults filled in as the simulator fills them); empty when they
/// describe no simulated plant (another driver) or do not parse. What `monitor` and `live`
/// draw ±ε from (the status's `driver`).
pub fn eps_per_axis(driver: &DriverSections) -> Vec<f64> {
    let parse = |v: &serde_json::Value| serde_json::from_value::<Vec<AxisConfig>>(v.clone());
    match (driver.get("axes"), driver.get("plant")) {
        (Some(a), _) if !a.is_null() => parse(a)
            .map(|axes| axes.iter().map(|a| a.plant.backlash_eps).collect())
            .unwrap_or_default(),
        (_, Some(p)) => serde_json::from_value::<PlantConfig>(p.clone())
            .map(|p| vec![p.backlash_eps])
            .unwrap_or_default(),
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_axis_gets_its_columns_and_its_backlash() {
        let text = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.002,
            axes: [(plant: (backlash_eps: 0.006)), (plant: (backlash_eps: 0.002))],
            controller: (plugin: \"none\"))";
        let exp = backdrive_plant_sim::load_experiment_str(text, "two.ron").unwrap();
        let m = Method {
            name: "two".into(),
            config: "two.ron".into(),
            exp,
        };
        let csv = "t,dtheta,omega_l,dtheta_1,omega_l_1\n0,0.001,1,0.003,2\n0.001,0.002,3,0.004,4\n";
        let tr = Trace::parse(csv, "inline").unwrap();
        let (methods, traces) = per_axis(&m, &tr).unwrap();
        assert_eq!(methods[1].name, "two/axis1");
        assert_eq!(backdrive_plant_sim::backlash_eps(&methods[1].exp), 0.002);
        assert_eq!(backdrive_plant_sim::backlash_eps(&methods[0].exp), 0.006);
        assert_eq!(traces[0].need("dtheta").unwrap(), [0.001, 0.002]);
        assert_eq!(traces[1].need("dtheta").unwrap(), [0.003, 0.004]);
        assert_eq!(traces[1].need("t").unwrap(), [0.0, 0.001]);
        assert!(traces[0].col("dtheta_1").is_none());
        assert_eq!(eps_per_axis(&methods[1].exp.driver), [0.002]);
        assert_eq!(eps_per_axis(&m.exp.driver), [0.006, 0.002]);
        let one = Trace::parse("t,dtheta\n0,1\n", "one").unwrap();
        assert_eq!(per_axis(&methods[0], &one).unwrap().0.len(), 1);
    }
}

#[cfg(test)]
mod eps_tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn eps_of_driver_sections_per_axis_with_the_simulators_default() {
        let d = |k: &str, v| DriverSections::from([(k.to_string(), v)]);
        let axes = json!([{"plant": {"backlash_eps": 0.003}}, {}, {"plant": {"k": 60.0}}]);
        let default = backdrive_plant_sim::table1::BACKLASH_EPS;
        assert_eq!(eps_per_axis(&d("axes", axes)), [0.003, default, default]);
        assert_eq!(
            eps_per_axis(&d("plant", json!({"backlash_eps": 0.01}))),
            [0.01]
        );
        assert!(eps_per_axis(&DriverSections::new()).is_empty());
        assert!(eps_per_axis(&d("plant", json!({"no_such_field": 1}))).is_empty());
    }
}
