//! Summaries the `twin` commands print: statics, bearing curves, modes and critical speeds.

use serde::Serialize;

use super::beam::{AXIAL, BX, BY, X, Y};
use super::bearing::{BallBearing, BearingError, Vec5};
use super::config::TwinConfig;
use super::modal::{self, CriticalSpeed, Mode};
use super::rotor::{dof, ModelError, Rotor};

#[derive(Debug, Clone, Serialize)]
pub struct StaticNode {
    pub node: usize,
    pub position_m: f64,
    /// Vertical deflection under gravity (negative down), m.
    pub sag_m: f64,
    /// The same, relative to the straight line through the two bearing nodes, m.
    pub sag_rel_bearings_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct StaticReport {
    pub nodes: Vec<StaticNode>,
    /// Vertical force each bearing carries (N, positive up on the shaft).
    pub bearing_loads_n: Vec<f64>,
    pub disk2_sag_m: f64,
    pub disk2_sag_rel_bearings_m: f64,
}

pub fn statics(rotor: &Rotor) -> Result<StaticReport, ModelError> {
    let q = rotor.static_deflection()?;
    let c = &rotor.config;
    let [b1, b2] = c.bearing.nodes;
    let (z1, z2) = (c.node_position_m(b1), c.node_position_m(b2));
    let (y1, y2) = (q[dof(b1, Y)], q[dof(b2, Y)]);
    let nodes: Vec<StaticNode> = (1..=c.nodes())
        .map(|n| {
            let z = c.node_position_m(n);
            let chord = y1 + (y2 - y1) * (z - z1) / (z2 - z1);
            StaticNode {
                node: n,
                position_m: z,
                sag_m: q[dof(n, Y)],
                sag_rel_bearings_m: q[dof(n, Y)] - chord,
            }
        })
        .collect();
    let has_ped = c.pedestal.mass_kg > 0.0;
    let ped0 = c.nodes() * 6;
    let bearing_loads_n = (0..2)
        .map(|i| {
            let node = c.bearing.nodes[i];
            let k = rotor.bearing_stiffness(i, 0.0);
            let housing_y = if has_ped { q[ped0 + 2 * i + 1] } else { 0.0 };
            let d = Vec5::new(
                q[dof(node, AXIAL)],
                q[dof(node, X)],
                q[dof(node, Y)] - housing_y,
                q[dof(node, BX)],
                q[dof(node, BY)],
            );
            -(k * d)[2]
        })
        .collect();
    let d2 = rotor.measured_node();
    Ok(StaticReport {
        disk2_sag_m: nodes[d2 - 1].sag_m,
        disk2_sag_rel_bearings_m: nodes[d2 - 1].sag_rel_bearings_m,
        nodes,
        bearing_loads_n,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct BearingPoint {
    pub axial_load_n: f64,
    pub inner_angle_deg: f64,
    pub outer_angle_deg: f64,
    pub axial_stiffness_n_per_m: f64,
    pub radial_stiffness_n_per_m: f64,
    pub tilt_stiffness_nm_per_rad: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct BearingCurve {
    pub rpm: f64,
    pub points: Vec<BearingPoint>,
}

/// Contact angles and stiffness against pure axial load at each speed (the paper's Fig. 4).
pub fn bearing_curves(
    config: &TwinConfig,
    rpms: &[f64],
    loads_n: &[f64],
) -> Result<Vec<BearingCurve>, BearingError> {
    let b = BallBearing::new(&config.bearing);
    rpms.iter()
        .map(|&rpm| {
            let points = loads_n
                .iter()
                .map(|&fa| {
                    let e = b.equilibrium(Vec5::new(fa, 0.0, 0.0, 0.0, 0.0), rpm)?;
                    let n = e.balls.len() as f64;
                    let ai = e.balls.iter().map(|s| s.inner_angle_rad).sum::<f64>() / n;
                    let ao = e.balls.iter().map(|s| s.outer_angle_rad).sum::<f64>() / n;
                    Ok(BearingPoint {
                        axial_load_n: fa,
                        inner_angle_deg: ai.to_degrees(),
                        outer_angle_deg: ao.to_degrees(),
                        axial_stiffness_n_per_m: e.stiffness[(0, 0)],
                        radial_stiffness_n_per_m: e.stiffness[(1, 1)],
                        tilt_stiffness_nm_per_rad: e.stiffness[(3, 3)],
                    })
                })
                .collect::<Result<_, BearingError>>()?;
            Ok(BearingCurve { rpm, points })
        })
        .collect()
}

#[derive(Debug, Clone, Serialize)]
pub struct ModesReport {
    pub rpm: f64,
    pub modes: Vec<Mode>,
    pub critical_speeds: Vec<CriticalSpeed>,
    /// Stiffness-proportional damping coefficient (C = beta K_shaft), s.
    pub damping_beta_s: f64,
}

pub fn modes(
    rotor: &Rotor,
    rpm: f64,
    count: usize,
    max_critical_rpm: f64,
) -> Result<ModesReport, ModelError> {
    Ok(ModesReport {
        rpm,
        modes: modal::modes(rotor, rpm, count)?,
        critical_speeds: modal::critical_speeds(rotor, 3, max_critical_rpm)?,
        damping_beta_s: rotor.damping_beta_s,
    })
}
