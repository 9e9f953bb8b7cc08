//! Rotor model parameters: the paper's Table 1 with the values it leaves out stated here.
//!
//! Every field has a default, unknown keys are rejected, and [`TwinConfig::validate`] is the one
//! place that checks ranges. Node numbers are 1-based as in the paper.

use serde::{Deserialize, Serialize};

use crate::ranges::KeyError;
use crate::ranges::{int, real, KeyRange};

/// The whole rotor-bearing model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TwinConfig {
    pub shaft: ShaftConfig,
    pub disks: Vec<DiskConfig>,
    pub bearing: BearingConfig,
    pub pedestal: PedestalConfig,
    /// Torsional stiffness of the drive coupling at node 1 (N m/rad): makes torsion well-posed.
    pub coupling_torsional_stiffness_nm_per_rad: f64,
    pub damping: DampingConfig,
    pub unbalance: UnbalanceConfig,
    /// Gravity acts along -y (vertical), m/s^2.
    pub gravity_m_per_s2: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShaftConfig {
    pub length_m: f64,
    pub diameter_m: f64,
    pub density_kg_per_m3: f64,
    pub youngs_modulus_pa: f64,
    pub poisson: f64,
    pub elements: usize,
}

/// A rigid steel disk; thickness follows from the mass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiskConfig {
    pub node: usize,
    pub mass_kg: f64,
    pub outer_diameter_m: f64,
    pub bore_m: f64,
    pub density_kg_per_m3: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BearingKind {
    /// Quasi-static Jones-Harris angular-contact ball bearing, stiffness tabulated against speed.
    JonesHarris,
    /// Linear isotropic radial spring (for comparisons, e.g. against ROSS).
    Linear,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BearingConfig {
    pub kind: BearingKind,
    /// Shaft nodes carrying the two bearings (1-based).
    pub nodes: [usize; 2],
    /// Radial stiffness of the linear kind, N/m (both directions).
    pub linear_stiffness_n_per_m: f64,
    /// Axial stiffness of the linear kind, N/m (keeps the axial motion well-posed).
    pub linear_axial_stiffness_n_per_m: f64,
    /// Axial preload of the opposed pair, N (each bearing carries it).
    pub preload_n: f64,
    pub balls: usize,
    pub ball_diameter_m: f64,
    pub pitch_diameter_m: f64,
    /// Inner and outer groove curvature factors (groove radius / ball diameter).
    pub inner_curvature: f64,
    pub outer_curvature: f64,
    pub free_contact_angle_deg: f64,
    pub ball_density_kg_per_m3: f64,
    pub youngs_modulus_pa: f64,
    pub poisson: f64,
    /// Speed grid of the stiffness table, rpm.
    pub table_max_rpm: f64,
    pub table_step_rpm: f64,
}

/// Each bearing seat: a mass on a spring to ground, in series with the bearing (both lateral
/// directions). A zero mass removes the pedestal (bearing straight to ground).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PedestalConfig {
    pub mass_kg: f64,
    pub stiffness_n_per_m: f64,
    /// Viscous damping ratio of the seat resonance on its own.
    pub damping_ratio: f64,
}

/// Stiffness-proportional damping C = beta K_shaft, beta chosen so the first bending mode
/// (at rest) has the given damping ratio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DampingConfig {
    pub first_bending_ratio: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnbalanceConfig {
    /// Index of the disk (1-based, in the order of `disks`).
    pub disk: usize,
    pub mass_kg: f64,
    pub radius_m: f64,
    /// Angle of the unbalance mass in the rotating frame at t = 0, deg.
    pub phase_deg: f64,
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self {
            shaft: ShaftConfig::default(),
            disks: vec![
                DiskConfig {
                    node: 5,
                    ..DiskConfig::default()
                },
                DiskConfig {
                    node: 8,
                    ..DiskConfig::default()
                },
            ],
            bearing: BearingConfig::default(),
            pedestal: PedestalConfig::default(),
            coupling_torsional_stiffness_nm_per_rad: 50.0,
            damping: DampingConfig::default(),
            unbalance: UnbalanceConfig::default(),
            gravity_m_per_s2: 9.81,
        }
    }
}

impl Default for ShaftConfig {
    fn default() -> Self {
        Self {
            length_m: 0.45,
            diameter_m: 0.010,
            density_kg_per_m3: 7850.0,
            youngs_modulus_pa: 2.11e11,
            poisson: 0.3,
            elements: 11,
        }
    }
}

impl Default for DiskConfig {
    fn default() -> Self {
        Self {
            node: 5,
            mass_kg: 0.49,
            outer_diameter_m: 0.080,
            bore_m: 0.010,
            density_kg_per_m3: 7850.0,
        }
    }
}

impl Default for BearingConfig {
    fn default() -> Self {
        Self {
            kind: BearingKind::JonesHarris,
            nodes: [3, 10],
            linear_stiffness_n_per_m: 1e7,
            linear_axial_stiffness_n_per_m: 1e7,
            preload_n: 40.0,
            balls: 8,
            ball_diameter_m: 4.76e-3,
            pitch_diameter_m: 20.0e-3,
            inner_curvature: 0.52,
            outer_curvature: 0.53,
            free_contact_angle_deg: 15.0,
            ball_density_kg_per_m3: 7850.0,
            youngs_modulus_pa: 2.08e11,
            poisson: 0.3,
            table_max_rpm: 12000.0,
            table_step_rpm: 100.0,
        }
    }
}

impl Default for PedestalConfig {
    fn default() -> Self {
        Self {
            mass_kg: 1.0,
            stiffness_n_per_m: 5e7,
            damping_ratio: 0.02,
        }
    }
}

impl Default for DampingConfig {
    fn default() -> Self {
        Self {
            first_bending_ratio: 0.01,
        }
    }
}

impl Default for UnbalanceConfig {
    fn default() -> Self {
        Self {
            disk: 2,
            mass_kg: 1e-3,
            radius_m: 0.020,
            phase_deg: 0.0,
        }
    }
}

/// A configuration value out of range, named by its key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("twin config: {key} = {value}: {reason}")]
pub struct ConfigError {
    pub key: String,
    pub value: String,
    pub reason: String,
}

fn err(key: &str, value: impl ToString, reason: &str) -> ConfigError {
    ConfigError {
        key: key.into(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

/// Every numeric key's documented range (docs/ranges.md is printed from it); the checks
/// that tie keys together follow in [`TwinConfig::validate`].
pub const RANGES: &[KeyRange] = &[
    real("shaft.length_m", 0.01, 100.0, "m"),
    real("shaft.diameter_m", 1e-3, 5.0, "m"),
    real("shaft.density_kg_per_m3", 100.0, 50000.0, "kg/m^3"),
    real("shaft.youngs_modulus_pa", 1e6, 1e13, "Pa"),
    real("shaft.poisson", 0.0, 0.49, ""),
    int("shaft.elements", 2, 200),
    int("disks[*].node", 1, 201),
    real("disks[*].mass_kg", 1e-4, 1e5, "kg"),
    real("disks[*].outer_diameter_m", 1e-3, 10.0, "m"),
    real("disks[*].bore_m", 0.0, 5.0, "m"),
    real("disks[*].density_kg_per_m3", 100.0, 50000.0, "kg/m^3"),
    int("bearing.nodes[*]", 1, 201),
    real("bearing.linear_stiffness_n_per_m", 1.0, 1e12, "N/m"),
    real("bearing.linear_axial_stiffness_n_per_m", 1.0, 1e12, "N/m"),
    real("bearing.preload_n", 0.0, 1e6, "N"),
    int("bearing.balls", 3, 40),
    real("bearing.ball_diameter_m", 1e-4, 0.5, "m"),
    real("bearing.pitch_diameter_m", 2e-4, 5.0, "m"),
    real("bearing.inner_curvature", 0.501, 0.699, ""),
    real("bearing.outer_curvature", 0.501, 0.699, ""),
    real("bearing.free_contact_angle_deg", 1.0, 59.0, "deg"),
    real("bearing.ball_density_kg_per_m3", 100.0, 50000.0, "kg/m^3"),
    real("bearing.youngs_modulus_pa", 1e6, 1e13, "Pa"),
    real("bearing.poisson", 0.0, 0.49, ""),
    real("bearing.table_max_rpm", 1.0, 100000.0, "rpm"),
    real("bearing.table_step_rpm", 0.1, 10000.0, "rpm"),
    real("pedestal.mass_kg", 0.0, 1e5, "kg"),
    real("pedestal.stiffness_n_per_m", 0.0, 1e12, "N/m"),
    real("pedestal.damping_ratio", 0.0, 1.0, ""),
    real(
        "coupling_torsional_stiffness_nm_per_rad",
        1e-3,
        1e9,
        "N m/rad",
    ),
    real("damping.first_bending_ratio", 0.0, 0.49, ""),
    int("unbalance.disk", 1, 64),
    real("unbalance.mass_kg", 0.0, 10.0, "kg"),
    real("unbalance.radius_m", 0.0, 5.0, "m"),
    real("unbalance.phase_deg", -360.0, 360.0, "deg"),
    real("gravity_m_per_s2", 0.0, 100.0, "m/s^2"),
];

impl TwinConfig {
    /// Number of shaft nodes.
    pub fn nodes(&self) -> usize {
        self.shaft.elements + 1
    }

    /// Position of a 1-based node along the shaft, m.
    pub fn node_position_m(&self, node: usize) -> f64 {
        (node - 1) as f64 * self.shaft.length_m / self.shaft.elements as f64
    }

    /// Each key's range ([`RANGES`]), then the checks that tie keys together.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::ranges::check(self, RANGES)
            .map_err(|KeyError { key, value, reason }| ConfigError { key, value, reason })?;
        let n = self.nodes();
        for (i, d) in self.disks.iter().enumerate() {
            if d.node < 1 || d.node > n {
                return Err(err(
                    &format!("disks[{i}].node"),
                    d.node,
                    &format!("must be a shaft node 1..={n}"),
                ));
            }
            if d.bore_m >= d.outer_diameter_m {
                return Err(err(
                    &format!("disks[{i}].bore_m"),
                    d.bore_m,
                    "must be less than outer_diameter_m",
                ));
            }
        }
        let b = &self.bearing;
        for (i, &node) in b.nodes.iter().enumerate() {
            if node < 1 || node > n {
                return Err(err(
                    &format!("bearing.nodes[{i}]"),
                    node,
                    &format!("must be a shaft node 1..={n}"),
                ));
            }
        }
        if b.nodes[0] >= b.nodes[1] {
            return Err(err(
                "bearing.nodes",
                format!("{:?}", b.nodes),
                "must be two increasing nodes",
            ));
        }
        if b.kind == BearingKind::JonesHarris && b.preload_n <= 0.0 {
            return Err(err(
                "bearing.preload_n",
                b.preload_n,
                "must be above 0 N for a Jones-Harris bearing",
            ));
        }
        if b.pitch_diameter_m <= b.ball_diameter_m {
            return Err(err(
                "bearing.pitch_diameter_m",
                b.pitch_diameter_m,
                "must exceed the ball diameter",
            ));
        }
        if b.table_max_rpm / b.table_step_rpm > 10_000.0 {
            return Err(err(
                "bearing.table_step_rpm",
                b.table_step_rpm,
                "gives more than 10000 table rows",
            ));
        }
        if self.pedestal.mass_kg > 0.0 && self.pedestal.stiffness_n_per_m <= 0.0 {
            return Err(err(
                "pedestal.stiffness_n_per_m",
                self.pedestal.stiffness_n_per_m,
                "must be above 0 N/m for a pedestal with mass",
            ));
        }
        let u = &self.unbalance;
        if u.disk < 1 || u.disk > self.disks.len() {
            return Err(err(
                "unbalance.disk",
                u.disk,
                &format!("must name a disk 1..={}", self.disks.len()),
            ));
        }
        Ok(())
    }
}

impl DiskConfig {
    /// Thickness that gives the configured mass, m.
    pub fn thickness_m(&self) -> f64 {
        let (ro, ri) = (self.outer_diameter_m / 2.0, self.bore_m / 2.0);
        self.mass_kg / (self.density_kg_per_m3 * std::f64::consts::PI * (ro * ro - ri * ri))
    }

    /// Polar moment of inertia, kg m^2.
    pub fn polar_inertia(&self) -> f64 {
        let (ro, ri) = (self.outer_diameter_m / 2.0, self.bore_m / 2.0);
        0.5 * self.mass_kg * (ro * ro + ri * ri)
    }

    /// Diametral moment of inertia about the disk centre, kg m^2.
    pub fn diametral_inertia(&self) -> f64 {
        let t = self.thickness_m();
        0.5 * self.polar_inertia() + self.mass_kg * t * t / 12.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_disk_is_the_stated_one() {
        let c = TwinConfig::default();
        c.validate().unwrap();
        let d = &c.disks[0];
        assert!(
            (d.thickness_m() - 12.6e-3).abs() < 0.1e-3,
            "{}",
            d.thickness_m()
        );
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let e = toml::from_str::<TwinConfig>("[shaft]\nlenght_m = 1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("lenght_m"), "{e}");
        let c: TwinConfig = toml::from_str("[bearing]\nnodes = [10, 3]\n").unwrap();
        assert_eq!(c.validate().unwrap_err().key, "bearing.nodes");
        let c: TwinConfig = toml::from_str("[shaft]\ndiameter_m = -1.0\n").unwrap();
        assert_eq!(c.validate().unwrap_err().key, "shaft.diameter_m");
    }
}
