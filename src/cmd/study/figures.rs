//! The detection study's PNG figures (`study detection --figure`): the probability of
//! detection against crack depth, per assembly and pooled, or per rule.

use anyhow::Result;

/// A POD table's depths that have runs.
fn pod_rows(pod: &serde_json::Value) -> Vec<serde_json::Value> {
    pod["depths"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|d| d["runs"].as_u64() > Some(0))
        .cloned()
        .collect()
}

/// A POD row's depth, % of the diameter.
fn depth_pct(d: &serde_json::Value) -> f64 {
    100.0 * d["depth"].as_f64().unwrap_or(0.0)
}

/// The rules' figure: each rule's detected fraction against depth pooled over the speeds and
/// assemblies, with its 95 % interval ends as dots.
pub(super) fn rules_figure(
    path: &std::path::Path,
    pooled: &[(String, serde_json::Value)],
    assemblies: usize,
) -> Result<()> {
    use rotorwatch::plot::{self, LineChart, Series};
    let (rows, x) = (pod_rows, depth_pct);
    let colors = [plot::BLUE_, plot::ORANGE_, plot::GREEN_, plot::RED_];
    let mut series = Vec::new();
    let mut scatter = Vec::new();
    for ((label, pod), &color) in pooled.iter().zip(colors.iter().cycle()) {
        let mut pts: Vec<(f64, f64)> = rows(pod)
            .iter()
            .map(|d| (x(d), d["pod"].as_f64().unwrap_or(0.0)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        series.push(Series {
            label: label.clone(),
            points: pts,
            color,
        });
        let ends: Vec<(f64, f64)> = rows(pod)
            .iter()
            .flat_map(|d| {
                [
                    (x(d), d["ci95"][0].as_f64().unwrap_or(0.0)),
                    (x(d), d["ci95"][1].as_f64().unwrap_or(1.0)),
                ]
            })
            .collect();
        scatter.push(Series {
            label: format!("{label}, 95 % interval"),
            points: ends,
            color,
        });
    }
    let title = format!("Probability of detection within 10 windows ({assemblies} assemblies x 1000, 2000, 3000 rpm pooled)");
    let chart = LineChart {
        title: &title,
        x_desc: "crack depth, % of diameter",
        y_desc: "detected fraction",
        series,
        scatter,
        markers: vec![],
        x_range: None,
        y_range: Some((-0.02, 1.02)),
        equal_axes: false,
    };
    plot::line_chart_png(path, &chart).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// The POD figure: detected fraction against depth pooled over everything (drawn first, so the
/// assemblies' curves show on it) and per assembly pooled over the speeds, 95 % interval ends of
/// the pooled figure as dots.
pub(super) fn pod_figure(
    path: &std::path::Path,
    pooled: &serde_json::Value,
    per_assembly: &[(u64, serde_json::Value)],
) -> Result<()> {
    use rotorwatch::plot::{self, LineChart, Series};
    let (rows, x) = (pod_rows, depth_pct);
    let curve = |pod: &serde_json::Value| {
        rows(pod)
            .iter()
            .map(|d| (x(d), d["pod"].as_f64().unwrap_or(0.0)))
            .collect::<Vec<_>>()
    };
    let mut series = vec![Series {
        label: "pooled".into(),
        points: curve(pooled),
        color: plot::BLACK_,
    }];
    let colors = [
        plot::BLUE_,
        plot::GREEN_,
        plot::ORANGE_,
        plot::RED_,
        plot::GREY_,
    ];
    for ((asm, pod), &color) in per_assembly.iter().zip(colors.iter().cycle()) {
        series.push(Series {
            label: format!("assembly {asm}"),
            points: curve(pod),
            color,
        });
    }
    let ends: Vec<(f64, f64)> = rows(pooled)
        .iter()
        .flat_map(|d| {
            [
                (x(d), d["ci95"][0].as_f64().unwrap_or(0.0)),
                (x(d), d["ci95"][1].as_f64().unwrap_or(1.0)),
            ]
        })
        .collect();
    let scatter = vec![Series {
        label: "pooled 95 % interval".into(),
        points: ends,
        color: plot::GREY_,
    }];
    let chart = LineChart {
        title: "Probability of detection within 10 windows (1000, 2000, 3000 rpm pooled)",
        x_desc: "crack depth, % of diameter",
        y_desc: "detected fraction",
        series,
        scatter,
        markers: vec![],
        x_range: None,
        y_range: Some((-0.02, 1.02)),
        equal_axes: false,
    };
    plot::line_chart_png(path, &chart).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
