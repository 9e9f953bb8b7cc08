//! Assembly of the rotor-bearing model: shaft elements, disks, bearings, pedestals, coupling.
//!
//! Global DoFs: 6 per shaft node (see [`super::beam`]), then x and y of each pedestal. Bearings
//! join a shaft node's [z, x, y, bx, by] to the pedestal's x, y (axial and tilt to ground). Without a
//! pedestal (mass 0) the bearing goes straight to ground. The torsion coupling is a spring from
//! node 1's torsion to ground (the drive). Damping: C = beta K_shaft + pedestal dampers, beta set so
//! the first bending mode at rest has the configured ratio.
//!
//! The Jones-Harris bearings are linearised about the static equilibrium under gravity and preload,
//! solved once per speed on a grid ([`BearingTable`]); nothing solves a bearing per time step.

use nalgebra::{DMatrix, DVector};

use super::beam::{self, Section, AXIAL, BX, BY, DOF_PER_NODE, TORSION, X, Y};
use super::bearing::{BallBearing, BearingError, BearingTable, Mat5};
use super::config::{BearingKind, ConfigError, TwinConfig};

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Bearing(#[from] BearingError),
    #[error("the rotor model is singular: {0}")]
    Singular(String),
}

/// The assembled model; speed-dependent parts are evaluated by [`Rotor::system`].
#[derive(Debug, Clone)]
pub struct Rotor {
    pub config: TwinConfig,
    pub ndof: usize,
    pub mass: DMatrix<f64>,
    /// Gyroscopic matrix per rad/s of spin (skew-symmetric).
    pub gyro: DMatrix<f64>,
    /// Shaft, coupling and pedestal springs (bearings excluded).
    pub stiffness_base: DMatrix<f64>,
    /// Shaft elements only, for the damping model and the crack.
    pub stiffness_shaft: DMatrix<f64>,
    pub damping_beta_s: f64,
    pub pedestal_damping: DMatrix<f64>,
    bearings: Vec<BearingModel>,
    /// Shaft-frame static load of each bearing (force of the shaft on it), N [x, y].
    pub bearing_loads_n: Vec<[f64; 2]>,
}

#[derive(Debug, Clone)]
struct BearingModel {
    node: usize,
    /// Pedestal x DoF (y is +1), if the seat is modelled.
    pedestal: Option<usize>,
    stiffness: BearingStiffness,
}

#[derive(Debug, Clone)]
enum BearingStiffness {
    Linear(Mat5),
    Table(BearingTable),
}

/// Matrices of the linear(ised) model at one speed.
#[derive(Debug, Clone)]
pub struct System {
    pub rpm: f64,
    pub mass: DMatrix<f64>,
    /// C + Omega G.
    pub damping: DMatrix<f64>,
    pub stiffness: DMatrix<f64>,
}

/// The section of one of the config's equal shaft elements.
pub fn element_section(c: &TwinConfig) -> Section {
    Section {
        length_m: c.shaft.length_m / c.shaft.elements as f64,
        diameter_m: c.shaft.diameter_m,
        density: c.shaft.density_kg_per_m3,
        youngs: c.shaft.youngs_modulus_pa,
        poisson: c.shaft.poisson,
    }
}

/// Index of DoF `d` of 1-based shaft node `node`.
pub fn dof(node: usize, d: usize) -> usize {
    (node - 1) * DOF_PER_NODE + d
}

impl Rotor {
    pub fn new(config: &TwinConfig) -> Result<Self, ModelError> {
        Self::for_speeds(config, 0.0, config.bearing.table_max_rpm)
    }

    /// A model whose bearing table covers only `lo_rpm..=hi_rpm` (plus rest): what a simulation at
    /// known speeds needs, at a fraction of the set-up cost.
    pub fn for_speeds(config: &TwinConfig, lo_rpm: f64, hi_rpm: f64) -> Result<Self, ModelError> {
        config.validate()?;
        let c = config;
        let nodes = c.nodes();
        let has_ped = c.pedestal.mass_kg > 0.0;
        let ndof = nodes * DOF_PER_NODE + if has_ped { 4 } else { 0 };
        let mut mass = DMatrix::zeros(ndof, ndof);
        let mut gyro = DMatrix::zeros(ndof, ndof);
        let mut ks = DMatrix::zeros(ndof, ndof);
        let sec = element_section(c);
        let el = beam::shaft_element(&sec);
        for e in 0..c.shaft.elements {
            beam::scatter(&mut mass, &el.mass, e);
            beam::scatter(&mut ks, &el.stiffness, e);
            beam::scatter(&mut gyro, &el.gyro, e);
        }
        for d in &c.disks {
            beam::add_disk(
                &mut mass,
                &mut gyro,
                d.node - 1,
                d.mass_kg,
                d.diametral_inertia(),
                d.polar_inertia(),
            );
        }
        let mut kbase = ks.clone();
        kbase[(dof(1, TORSION), dof(1, TORSION))] += c.coupling_torsional_stiffness_nm_per_rad;
        let mut cped = DMatrix::zeros(ndof, ndof);
        let ped0 = nodes * DOF_PER_NODE;
        if has_ped {
            let (mp, kp) = (c.pedestal.mass_kg, c.pedestal.stiffness_n_per_m);
            let cp = 2.0 * c.pedestal.damping_ratio * (kp * mp).sqrt();
            for i in ped0..ndof {
                mass[(i, i)] += mp;
                kbase[(i, i)] += kp;
                cped[(i, i)] += cp;
            }
        }
        let mut rotor = Self {
            config: c.clone(),
            ndof,
            mass,
            gyro,
            stiffness_base: kbase,
            stiffness_shaft: ks,
            damping_beta_s: 0.0,
            pedestal_damping: cped,
            bearings: Vec::new(),
            bearing_loads_n: Vec::new(),
        };
        rotor.bearing_loads_n = rotor.gravity_reactions();
        for (i, &node) in c.bearing.nodes.iter().enumerate() {
            let pedestal = has_ped.then_some(ped0 + 2 * i);
            let stiffness = match c.bearing.kind {
                BearingKind::Linear => {
                    let (k, ka) = (
                        c.bearing.linear_stiffness_n_per_m,
                        c.bearing.linear_axial_stiffness_n_per_m,
                    );
                    BearingStiffness::Linear(Mat5::from_diagonal(&[ka, k, k, 0.0, 0.0].into()))
                }
                BearingKind::JonesHarris => {
                    // Opposed pair: the first bearing's preload pushes its inner ring along -z, the
                    // second's along +z, so the preload closes both.
                    let sign = if i == 0 { -1.0 } else { 1.0 };
                    let b = BallBearing::new(&c.bearing);
                    let load = rotor.bearing_loads_n[i];
                    BearingStiffness::Table(BearingTable::build_range(
                        &b,
                        sign,
                        c.bearing.preload_n,
                        load,
                        (lo_rpm, hi_rpm),
                        c.bearing.table_step_rpm,
                    )?)
                }
            };
            rotor.bearings.push(BearingModel {
                node,
                pedestal,
                stiffness,
            });
        }
        rotor.damping_beta_s = rotor.calibrate_damping()?;
        Ok(rotor)
    }

    /// Static reactions of the two bearings under gravity, from statics of the rigid shaft
    /// (two supports: determinate). Returned as the force of the shaft on each bearing.
    fn gravity_reactions(&self) -> Vec<[f64; 2]> {
        let c = &self.config;
        let f = self.gravity_load();
        let [n1, n2] = c.bearing.nodes;
        let (z1, z2) = (c.node_position_m(n1), c.node_position_m(n2));
        let (mut total, mut moment) = (0.0, 0.0);
        for n in 1..=c.nodes() {
            let fy = f[dof(n, Y)];
            total += fy;
            // Moment about bearing 1 of the vertical loads (BY moments are dy/dz-conjugate).
            moment += fy * (c.node_position_m(n) - z1) + f[dof(n, BY)];
        }
        let r2 = -moment / (z2 - z1);
        let r1 = -total - r2;
        // Reactions push the shaft up by r; the shaft pushes the bearing down by -r.
        vec![[0.0, -r1], [0.0, -r2]]
    }

    /// Consistent gravity load on the shaft and disks (pedestals excluded: their weight goes
    /// straight to ground), N.
    pub fn gravity_load(&self) -> DVector<f64> {
        let mut u = DVector::zeros(self.ndof);
        for n in 1..=self.config.nodes() {
            u[dof(n, Y)] = 1.0;
        }
        -(&self.mass * u) * self.config.gravity_m_per_s2
    }

    fn bearing_matrix(&self, rpm: f64) -> DMatrix<f64> {
        let mut k = DMatrix::zeros(self.ndof, self.ndof);
        for b in &self.bearings {
            let kb = match &b.stiffness {
                BearingStiffness::Linear(m) => *m,
                BearingStiffness::Table(t) if rpm == 0.0 => t.rest(),
                BearingStiffness::Table(t) => t.at(rpm),
            };
            let shaft = [AXIAL, X, Y, BX, BY].map(|d| dof(b.node, d));
            let housing: [Option<usize>; 5] = match b.pedestal {
                Some(p) => [None, Some(p), Some(p + 1), None, None],
                None => [None; 5],
            };
            for i in 0..5 {
                for j in 0..5 {
                    let v = kb[(i, j)];
                    k[(shaft[i], shaft[j])] += v;
                    if let Some(hj) = housing[j] {
                        k[(shaft[i], hj)] -= v;
                    }
                    if let Some(hi) = housing[i] {
                        k[(hi, shaft[j])] -= v;
                        if let Some(hj) = housing[j] {
                            k[(hi, hj)] += v;
                        }
                    }
                }
            }
        }
        k
    }

    /// Bearing stiffness (5x5, shaft DoFs [z, x, y, bx, by]) of bearing `i` at `rpm`.
    pub fn bearing_stiffness(&self, i: usize, rpm: f64) -> Mat5 {
        match &self.bearings[i].stiffness {
            BearingStiffness::Linear(m) => *m,
            BearingStiffness::Table(t) if rpm == 0.0 => t.rest(),
            BearingStiffness::Table(t) => t.at(rpm),
        }
    }

    /// Stiffness at `rpm` without damping or gyroscopics.
    pub fn stiffness(&self, rpm: f64) -> DMatrix<f64> {
        &self.stiffness_base + self.bearing_matrix(rpm)
    }

    /// The linear model at `rpm`: M, C + Omega G, K.
    pub fn system(&self, rpm: f64) -> System {
        let omega = rpm * std::f64::consts::PI / 30.0;
        let damping = &self.stiffness_shaft * self.damping_beta_s
            + &self.pedestal_damping
            + &self.gyro * omega;
        System {
            rpm,
            mass: self.mass.clone(),
            damping,
            stiffness: self.stiffness(rpm),
        }
    }

    fn calibrate_damping(&self) -> Result<f64, ModelError> {
        let z = self.config.damping.first_bending_ratio;
        if z == 0.0 {
            return Ok(0.0);
        }
        let modes = super::modal::undamped_modes(&self.mass, &self.stiffness(0.0))?;
        let (w, phi) = modes
            .iter()
            .find(|m| super::modal::classify(self, &m.1) == super::modal::ModeKind::Lateral)
            .ok_or_else(|| ModelError::Singular("no lateral mode found".into()))?;
        // Mass-normalised mode: zeta = (beta phi'Ks phi + phi'Cp phi) / (2 w); the bearings store
        // part of the strain energy, so beta is not simply 2 zeta / w.
        let m = (phi.transpose() * &self.mass * phi)[0];
        let ks = (phi.transpose() * &self.stiffness_shaft * phi)[0] / m;
        let cp = (phi.transpose() * &self.pedestal_damping * phi)[0] / m;
        Ok(((2.0 * z * w - cp) / ks).max(0.0))
    }

    /// Static deflection under gravity (and nothing else), m / rad per DoF.
    pub fn static_deflection(&self) -> Result<DVector<f64>, ModelError> {
        let k = self.stiffness(0.0);
        let f = self.gravity_load();
        k.lu()
            .solve(&f)
            .ok_or_else(|| ModelError::Singular("static stiffness".into()))
    }

    /// Unbalance force amplitude vector (complex phasors, e^{i Omega t}) at `rpm`.
    pub fn unbalance_phasor(&self, rpm: f64) -> DVector<nalgebra::Complex<f64>> {
        use nalgebra::Complex;
        let c = &self.config;
        let w = rpm * std::f64::consts::PI / 30.0;
        let node = c.disks[c.unbalance.disk - 1].node;
        let f = c.unbalance.mass_kg * c.unbalance.radius_m * w * w;
        let ph = Complex::from_polar(f, c.unbalance.phase_deg.to_radians());
        let mut v = DVector::from_element(self.ndof, Complex::new(0.0, 0.0));
        v[dof(node, X)] = ph;
        v[dof(node, Y)] = ph * Complex::new(0.0, -1.0);
        v
    }

    /// The node of the configured unbalance disk (disk 2 by default), 1-based.
    pub fn measured_node(&self) -> usize {
        self.config.disks[self.config.unbalance.disk - 1].node
    }
}
