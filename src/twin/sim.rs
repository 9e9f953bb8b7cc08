//! Time integration of the twin: the simulator that stands in for the rig.
//!
//! Newmark average acceleration (gamma = 1/2, beta = 1/4: unconditionally stable, no numerical
//! damping) on the full model. The crack's stiffness change touches only the 12 DoFs of its
//! element, so each step solves (A + U B U^T) q = r exactly by the Woodbury identity with the
//! precomputed A^-1 (A = K + a0 M + a1 C at the current speed, refactored when the speed moves by
//! more than [`REFACTOR_RPM`]). The breathing state of a step is taken from the previous step's
//! displacement (one step of lag, 1/8192 s by default). B = T D T^T, with D the 6x6 change of
//! the element's end stiffness and T its equilibrium matrix ([`super::crack`]), so the update
//! is taken as V D V^T with V = U T: a 6x6 system a step, not 12x12. The run starts from the
//! static gravity solution (with the crack breathing) plus the healthy steady unbalance
//! response, then a run-in is simulated and discarded.
//!
//! Outputs per sample: disk-2 horizontal and vertical displacement (m, with foundation sway and
//! probe noise), bearing-2 housing vertical acceleration (m/s^2, with noise), plus speed and the
//! keyphasor (shaft angle 0 = unbalance direction at +x).

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use super::beam::{self, Mat12, Section, BX, BY, DOF_PER_NODE, X, Y};
use super::crack::{
    equilibrium_matrix, expand, rotate_end_to_fixed, CrackTable, Equilibrium, Mat6, ModeIII,
};
use super::linalg::{cpu_has_avx2_fma, gemv_blocked, subtract_columns, Dia, DiaScratch};
use super::rotor::{dof, ModelError, Rotor};
use super::scenario::{Breathing, ModeIIIForm, Scenario};
use crate::dsp::rng::Rng;
use crate::source::{ChannelInfo, Frame, SampleSource, SourceError};

/// Speed change (rpm) that triggers a refactorisation of the effective matrix.
pub const REFACTOR_RPM: f64 = 2.0;
/// Rows of the crack table over one turn of the closure line.
const CRACK_ROWS: usize = 180;
/// Depth quantum of cached crack tables for growing cracks.
const DEPTH_STEP: f64 = 0.0025;
/// Crack tables kept at most (each about 50 kB; a crack grown to 40 % passes 160 depths).
const MAX_TABLES: usize = 4;

type Vec12 = SVector<f64, 12>;

/// One integration step's breathing state, for tests and the orbit figure.
#[derive(Debug, Clone, Copy, Default)]
pub struct CrackState {
    pub depth_ratio: f64,
    /// Tension angle in the crack frame, rad (0 fully open, pi closed).
    pub phi: f64,
}

pub struct Simulator {
    sc: Scenario,
    rotor: Rotor,
    channels: Vec<ChannelInfo>,
    dt: f64,
    c: [f64; 8],
    mass: DMatrix<f64>,
    damping: DMatrix<f64>,
    stiffness: DMatrix<f64>,
    mass_dia: Dia,
    damping_dia: Dia,
    dia_scratch: DiaScratch,
    /// The CPU has AVX2 and FMA: the step runs its AVX2 build ([`Simulator::step_avx2`]).
    avx2: bool,
    ainv: DMatrix<f64>,
    /// A^-1 V (n x 6) and V^T A^-1 V, V = U T the crack element's end forces in the model.
    z: DMatrix<f64>,
    s: Mat6,
    /// T, the crack element's equilibrium matrix.
    equilibrium: Equilibrium,
    rpm_factored: f64,
    section: Section,
    crack_dofs: [usize; 12],
    healthy_el: Mat12,
    /// Crack tables by depth key, at most [`MAX_TABLES`]: searched in a line, without the
    /// hashing a map would do every step.
    tables: Vec<(i64, CrackTable)>,
    gravity: DVector<f64>,
    q: DVector<f64>,
    v: DVector<f64>,
    a: DVector<f64>,
    /// Simulated time, s; output time is t - run_in.
    t: f64,
    theta: f64,
    state: CrackState,
    rng: Rng,
    next_pulse_t: f64,
    pulses: Vec<f64>,
    /// Impacts: their own stream, so switching them on leaves every other random part as it was.
    impact_rng: Rng,
    next_impact_t: f64,
    /// Start time (s) and direction (rad) of the impacts still under way.
    impacts: Vec<(f64, f64)>,
    foundation: [[f64; 2]; 2],
    ar: (f64, f64, f64),
    /// Misalignment harmonic phases and fluctuation phases (rad), drawn from the assembly seed.
    mis_phase: [f64; 3],
    mis_fluct_phase: [f64; 3],
    emitted: u64,
    total: u64,
    frame_len: usize,
    epoch_ns: u64,
    scratch_r: DVector<f64>,
    scratch_y: DVector<f64>,
    tmp1: DVector<f64>,
    tmp2: DVector<f64>,
}

fn mode3(m: ModeIIIForm) -> ModeIII {
    match m {
        ModeIIIForm::Dimarogonas => ModeIII::Dimarogonas,
        ModeIIIForm::Unit => ModeIII::Unit,
    }
}

impl Simulator {
    /// Builds the model, starts from statics plus steady unbalance, and runs the run-in.
    pub fn new(sc: &Scenario) -> Result<Self, ModelError> {
        sc.validate()?;
        let (lo, hi) = sc.speed_range();
        let rotor = Rotor::for_speeds(&sc.twin, lo, hi)?;
        let n = rotor.ndof;
        let dt = 1.0 / (sc.rate_hz * sc.substeps as f64);
        let (g, b) = (0.5, 0.25);
        let c = [
            1.0 / (b * dt * dt),
            g / (b * dt),
            1.0 / (b * dt),
            1.0 / (2.0 * b) - 1.0,
            g / b - 1.0,
            dt / 2.0 * (g / b - 2.0),
            dt * (1.0 - g),
            g * dt,
        ];
        let section = super::rotor::element_section(&sc.twin);
        let e0 = (sc.crack.element - 1) * DOF_PER_NODE;
        let crack_dofs = std::array::from_fn(|i| e0 + i);
        let healthy_el = beam::shaft_element(&section).stiffness;
        let gravity = rotor.gravity_load();
        // Foundation sway: AR(2) from a resonator sampled at the output rate, unit-variance gain.
        let f = &sc.interference.foundation;
        let (w, z) = (
            2.0 * std::f64::consts::PI * f.freq_hz / sc.rate_hz,
            f.damping_ratio,
        );
        let rr = (-z * w).exp();
        let a1 = 2.0 * rr * (w * (1.0 - z * z).sqrt()).cos();
        let a2 = -rr * rr;
        let var = (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2).powi(2) - a1 * a1));
        let ar = (a1, a2, f.rms_m / var.sqrt());
        let total = (sc.duration_s * sc.rate_hz).round() as u64;
        let names = [
            ("disk2_x", "m", "disk 2 horizontal displacement"),
            ("disk2_y", "m", "disk 2 vertical displacement"),
            (
                "bearing2_accel_y",
                "m/s^2",
                "bearing 2 housing vertical acceleration",
            ),
        ];
        let channels = names
            .iter()
            .map(|(n, u, l)| ChannelInfo {
                name: n.to_string(),
                units: u.to_string(),
                location: l.to_string(),
            })
            .collect();
        let mut sim = Self {
            sc: sc.clone(),
            channels,
            dt,
            c,
            mass: rotor.mass.clone(),
            mass_dia: Dia::from_dense(&rotor.mass),
            damping_dia: Dia::default(),
            dia_scratch: DiaScratch::default(),
            avx2: cpu_has_avx2_fma(),
            damping: DMatrix::zeros(n, n),
            stiffness: DMatrix::zeros(n, n),
            ainv: DMatrix::zeros(n, n),
            z: DMatrix::zeros(n, 6),
            s: Mat6::zeros(),
            equilibrium: equilibrium_matrix(section.length_m),
            rpm_factored: f64::NAN,
            section,
            crack_dofs,
            healthy_el,
            tables: Vec::new(),
            gravity,
            q: DVector::zeros(n),
            v: DVector::zeros(n),
            a: DVector::zeros(n),
            t: 0.0,
            theta: 0.0,
            state: CrackState::default(),
            rng: Rng::stream(sc.seed, 0x7717),
            next_pulse_t: 0.0,
            pulses: Vec::new(),
            impact_rng: Rng::stream(sc.seed, 0x1a9),
            next_impact_t: f64::NAN,
            impacts: Vec::new(),
            foundation: [[0.0; 2]; 2],
            ar,
            mis_phase: [0.0; 3],
            mis_fluct_phase: [0.0; 3],
            emitted: 0,
            total,
            frame_len: 1024,
            epoch_ns: 0,
            scratch_r: DVector::zeros(n),
            scratch_y: DVector::zeros(n),
            tmp1: DVector::zeros(n),
            tmp2: DVector::zeros(n),
            rotor,
        };
        let mut prng = Rng::stream(sc.interference.misalignment.assembly_seed, 0x3a1);
        for k in 0..3 {
            sim.mis_phase[k] = 2.0 * std::f64::consts::PI * prng.uniform();
            sim.mis_fluct_phase[k] = 2.0 * std::f64::consts::PI * prng.uniform();
        }
        sim.factor(sc.rpm_at(0.0))?;
        sim.initial_state()?;
        let steps = (sc.run_in_s / sim.dt).round() as u64;
        for _ in 0..steps {
            sim.step();
        }
        Ok(sim)
    }

    pub fn rotor(&self) -> &Rotor {
        &self.rotor
    }

    pub fn scenario(&self) -> &Scenario {
        &self.sc
    }

    pub fn crack_state(&self) -> CrackState {
        self.state
    }

    /// Output time of the next sample, s.
    pub fn time_s(&self) -> f64 {
        self.t - self.sc.run_in_s
    }

    fn omega(rpm: f64) -> f64 {
        rpm * std::f64::consts::PI / 30.0
    }

    fn factor(&mut self, rpm: f64) -> Result<(), ModelError> {
        let sys = self.rotor.system(rpm);
        self.damping = sys.damping;
        self.damping_dia = Dia::from_dense(&self.damping);
        self.stiffness = sys.stiffness;
        let a = &self.stiffness + &self.mass * self.c[0] + &self.damping * self.c[1];
        self.ainv = a
            .try_inverse()
            .ok_or_else(|| ModelError::Singular(format!("effective matrix at {rpm} rpm")))?;
        let mut z12 = DMatrix::zeros(self.ainv.nrows(), 12);
        for (j, &d) in self.crack_dofs.iter().enumerate() {
            z12.set_column(j, &self.ainv.column(d));
        }
        let s12 = SMatrix::<f64, 12, 12>::from_fn(|i, j| z12[(self.crack_dofs[i], j)]);
        let z = z12 * self.equilibrium;
        self.z = DMatrix::from_column_slice(z.nrows(), 6, z.as_slice());
        self.s = self.equilibrium.transpose() * s12 * self.equilibrium;
        self.rpm_factored = rpm;
        Ok(())
    }

    fn table(&mut self, depth: f64) -> Option<&CrackTable> {
        if depth <= 0.0 {
            return None;
        }
        let key = (depth / DEPTH_STEP).round() as i64;
        if key == 0 {
            return None;
        }
        // A growing crack passes through ever new depths: only the few nearest are kept, so a
        // months-long run holds a bounded cache (a table is a pure function of its depth, so a
        // rebuilt one is identical).
        if let Some(i) = self.tables.iter().position(|(k, _)| *k == key) {
            return Some(&self.tables[i].1);
        }
        if self.tables.len() >= MAX_TABLES {
            if let Some(far) = (0..self.tables.len())
                .max_by_key(|&i| (self.tables[i].0.abs_diff(key), self.tables[i].0))
            {
                self.tables.swap_remove(far);
            }
        }
        let (s, sc) = (self.section, &self.sc);
        let table = CrackTable::build(
            &s,
            sc.twin.shaft.diameter_m,
            key as f64 * DEPTH_STEP,
            sc.crack.position_ratio,
            mode3(sc.crack.mode_iii),
            CRACK_ROWS,
        );
        self.tables.push((key, table));
        self.tables.last().map(|(_, t)| t)
    }

    /// Crack-mouth angle in the fixed frame, rad.
    fn mouth_angle(&self) -> f64 {
        self.theta + self.sc.crack.angle_deg.to_radians()
    }

    /// Tension angle in the crack frame from the bending moment at the crack for displacement
    /// `q`, with `(c, s)` the cosine and sine of the mouth angle.
    fn tension_angle(&self, q: &DVector<f64>, (c, s): (f64, f64)) -> f64 {
        // Only the node-b forces the moment needs: four rows of the element's K q.
        let force = |row: usize| {
            (0..12)
                .map(|j| self.healthy_el[(row, j)] * q[self.crack_dofs[j]])
                .sum::<f64>()
        };
        let arm = self.section.length_m * (1.0 - self.sc.crack.position_ratio);
        let o = DOF_PER_NODE;
        let mx = force(o + BX) + force(o + X) * arm;
        let my = force(o + BY) + force(o + Y) * arm;
        let (md, me) = (mx * c + my * s, -mx * s + my * c);
        (-me).atan2(-md)
    }

    /// The crack's end-stiffness change D in the fixed frame for displacement `q` (none when
    /// healthy).
    fn crack_delta(&mut self, q: &DVector<f64>) -> Option<Mat6> {
        let depth = self.sc.depth_at(self.time_s());
        let th = self.mouth_angle();
        let (c, s) = (th.cos(), th.sin());
        let phi = match self.sc.crack.breathing {
            Breathing::Ccl => self.tension_angle(q, (c, s)),
            // Gravity's tension side is -y: its angle in the crack frame.
            Breathing::Mayes => (-c).atan2(-s),
            Breathing::Open => 0.0,
        };
        self.state = CrackState {
            depth_ratio: depth,
            phi,
        };
        let mode = self.sc.crack.breathing;
        let table = self.table(depth)?;
        let local = match mode {
            Breathing::Ccl => table.at(phi),
            Breathing::Mayes => table.open * ((1.0 + phi.cos()) / 2.0),
            Breathing::Open => table.open,
        };
        Some(rotate_end_to_fixed(&local, (c, s)))
    }

    fn initial_state(&mut self) -> Result<(), ModelError> {
        let rpm = self.sc.rpm_at(0.0);
        let k = self.stiffness.clone();
        let mut q = k
            .clone()
            .lu()
            .solve(&self.gravity)
            .ok_or_else(|| ModelError::Singular("static".into()))?;
        for _ in 0..6 {
            let Some(d) = self.crack_delta(&q) else { break };
            let dk = expand(&self.equilibrium, &d);
            let mut kc = k.clone();
            for i in 0..12 {
                for j in 0..12 {
                    kc[(self.crack_dofs[i], self.crack_dofs[j])] += dk[(i, j)];
                }
            }
            q = kc
                .lu()
                .solve(&self.gravity)
                .ok_or_else(|| ModelError::Singular("static with crack".into()))?;
        }
        let x = super::modal::unbalance_response(&self.rotor, rpm)?;
        let w = Self::omega(rpm);
        self.q = q + x.map(|c| c.re);
        self.v = x.map(|c| (c * nalgebra::Complex::new(0.0, w)).re);
        self.a = x.map(|c| -(c * w * w).re);
        Ok(())
    }

    /// External force at simulated time `t` and shaft angle `theta`.
    fn force(&mut self, t: f64, theta: f64, rpm: f64, rpm_dot: f64, out: &mut DVector<f64>) {
        out.copy_from(&self.gravity);
        let c = &self.sc.twin;
        let w = Self::omega(rpm);
        let wd = rpm_dot * std::f64::consts::PI / 30.0;
        let node = self.rotor.measured_node();
        let me = c.unbalance.mass_kg * c.unbalance.radius_m;
        let ph = theta + c.unbalance.phase_deg.to_radians();
        out[dof(node, X)] += me * (w * w * ph.cos() - wd * ph.sin());
        out[dof(node, Y)] += me * (w * w * ph.sin() + wd * ph.cos());
        // Profiles run on output time, as the crack's depth does.
        let t_out = t - self.sc.run_in_s;
        let added = self.sc.added_unbalance_at(t_out) * c.unbalance.radius_m;
        if added != 0.0 {
            let ph = ph + self.sc.unbalance_change.phase_deg.to_radians();
            out[dof(node, X)] += added * (w * w * ph.cos() - wd * ph.sin());
            out[dof(node, Y)] += added * (w * w * ph.sin() + wd * ph.cos());
        }
        let inter = &self.sc.interference;
        if !inter.enabled {
            return;
        }
        let m = &inter.misalignment;
        if m.enabled {
            let scale = (rpm / m.reference_rpm).powf(m.speed_exponent)
                * self.sc.misalignment_factor_at(t_out);
            for (k, &f) in m.force_n.iter().enumerate() {
                let order = (k + 2) as f64;
                // Each harmonic fluctuates with its own phase, slowly.
                let fl = 1.0
                    + m.fluctuation_depth
                        * (2.0 * std::f64::consts::PI * t / m.fluctuation_period_s
                            + self.mis_fluct_phase[k])
                            .sin();
                let a = f * scale * fl;
                let ang = order * theta + self.mis_phase[k];
                out[dof(1, X)] += a * ang.cos();
                out[dof(1, Y)] += a * ang.sin();
            }
        }
        let b = &inter.bearing_defect;
        if b.enabled && rpm > 1.0 && t >= b.onset_s {
            let bc = &c.bearing;
            let bpfo = bc.balls as f64 / 2.0 * rpm / 60.0
                * (1.0
                    - bc.ball_diameter_m / bc.pitch_diameter_m
                        * bc.free_contact_angle_deg.to_radians().cos());
            let period = 1.0 / bpfo;
            if self.next_pulse_t == 0.0 {
                self.next_pulse_t = t;
            }
            while self.next_pulse_t <= t {
                self.pulses.push(self.next_pulse_t);
                self.next_pulse_t += period * (1.0 + b.jitter * self.rng.gaussian()).max(0.1);
            }
            let width = b.pulse_ms * 1e-3;
            self.pulses.retain(|&p| t - p < width);
            let ped_y = if c.pedestal.mass_kg > 0.0 {
                c.nodes() * DOF_PER_NODE + 3
            } else {
                dof(c.bearing.nodes[1], Y)
            };
            for &p in &self.pulses {
                out[ped_y] -= b.impulse_n * (std::f64::consts::PI * (t - p) / width).sin();
            }
        }
        let im = &inter.impacts;
        if im.enabled {
            // Poisson arrivals: exponential gaps (1 - u keeps the logarithm finite).
            if self.next_impact_t.is_nan() {
                self.next_impact_t = t - (1.0 - self.impact_rng.uniform()).ln() / im.rate_hz;
            }
            while self.next_impact_t <= t {
                let dir = std::f64::consts::TAU * self.impact_rng.uniform();
                self.impacts.push((self.next_impact_t, dir));
                self.next_impact_t -= (1.0 - self.impact_rng.uniform()).ln() / im.rate_hz;
            }
            let width = im.pulse_ms * 1e-3;
            self.impacts.retain(|&(p, _)| t - p < width);
            for &(p, dir) in &self.impacts {
                let f = im.force_n * (std::f64::consts::PI * (t - p) / width).sin();
                out[dof(node, X)] += f * dir.cos();
                out[dof(node, Y)] += f * dir.sin();
            }
        }
    }

    /// One Newmark step of `dt`.
    fn step(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU has AVX2 and FMA (`Simulator::new`).
            return unsafe { self.step_avx2() };
        }
        self.step_body()
    }

    /// [`Simulator::step`] compiled for AVX2: four-lane vectors in the dense and banded
    /// products. No operation changes (Rust never fuses a multiply and an add, and every row
    /// keeps its order of additions), so the output is the same to the bit as the baseline
    /// build's.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn step_avx2(&mut self) {
        self.step_body()
    }

    #[inline(always)]
    fn step_body(&mut self) {
        let t1 = self.t + self.dt;
        let out_t1 = t1 - self.sc.run_in_s;
        let rpm0 = self.sc.rpm_at(self.t - self.sc.run_in_s);
        let rpm1 = self.sc.rpm_at(out_t1);
        if (rpm1 - self.rpm_factored).abs() > REFACTOR_RPM {
            // A singular effective matrix cannot arise for positive mass; keep the old one if so.
            let _ = self.factor(rpm1);
        }
        let theta1 = self.theta + 0.5 * (Self::omega(rpm0) + Self::omega(rpm1)) * self.dt;
        let rpm_dot = (rpm1 - rpm0) / self.dt;
        let mut r = std::mem::take(&mut self.scratch_r);
        self.force(t1, theta1, rpm1, rpm_dot, &mut r);
        let c = self.c;
        // r += M (a0 q + a2 v + a3 a) + C (a1 q + a4 v + a5 a)
        self.tmp1.copy_from(&self.q);
        self.tmp1 *= c[0];
        self.tmp1.axpy(c[2], &self.v, 1.0);
        self.tmp1.axpy(c[3], &self.a, 1.0);
        self.tmp2.copy_from(&self.q);
        self.tmp2 *= c[1];
        self.tmp2.axpy(c[4], &self.v, 1.0);
        self.tmp2.axpy(c[5], &self.a, 1.0);
        Dia::mul_add_pair(
            &self.mass_dia,
            &self.tmp1,
            &self.damping_dia,
            &self.tmp2,
            &mut r,
            &mut self.dia_scratch,
        );
        let mut y = std::mem::take(&mut self.scratch_y);
        gemv_blocked(&self.ainv, &r, &mut y);
        // Breathing state from the current displacement, at the new shaft angle.
        self.theta = theta1;
        let q_prev = std::mem::take(&mut self.q);
        let delta = self.crack_delta(&q_prev);
        self.q = q_prev;
        if let Some(d) = delta {
            // Woodbury: q = y - Z (I + D S)^-1 D V^T y.
            let yc = self
                .equilibrium
                .tr_mul(&Vec12::from_fn(|i, _| y[self.crack_dofs[i]]));
            let m = Mat6::identity() + d * self.s;
            if let Some(w) = m.lu().solve(&(d * yc)) {
                subtract_columns(&self.z, &w, &mut y);
            }
        }
        // a' = a0 (q' - q) - a2 v - a3 a ; v' = v + a6 a + a7 a'
        self.tmp1.copy_from(&y);
        self.tmp1 -= &self.q;
        self.tmp1 *= c[0];
        self.tmp1.axpy(-c[2], &self.v, 1.0);
        self.tmp1.axpy(-c[3], &self.a, 1.0);
        self.v.axpy(c[6], &self.a, 1.0);
        self.v.axpy(c[7], &self.tmp1, 1.0);
        std::mem::swap(&mut self.a, &mut self.tmp1);
        std::mem::swap(&mut self.q, &mut y);
        self.scratch_y = y;
        self.scratch_r = r;
        self.t = t1;
    }

    /// Disk-2 displacement (x, y) in m, without sway or noise.
    pub fn disk2(&self) -> (f64, f64) {
        let node = self.rotor.measured_node();
        (self.q[dof(node, X)], self.q[dof(node, Y)])
    }

    fn housing_accel(&self) -> f64 {
        let c = &self.sc.twin;
        if c.pedestal.mass_kg > 0.0 {
            self.a[c.nodes() * DOF_PER_NODE + 3]
        } else {
            self.a[dof(c.bearing.nodes[1], Y)]
        }
    }

    /// Advances `n` output samples and returns one channel of them (0 x, 1 y, 2 accel),
    /// appending the keyphasor crossings on the way to `marks_ns` (output time, ns).
    pub fn next_samples(&mut self, n: usize, channel: usize, marks_ns: &mut Vec<u64>) -> Vec<f64> {
        (0..n)
            .map(|_| {
                let (v, mark) = self.next_sample();
                marks_ns.extend(mark.map(|t| (t * 1e9).round() as u64));
                v[channel]
            })
            .collect()
    }

    /// Advances one output sample; returns [x, y, accel] with interference applied and the
    /// keyphasor crossing inside the sample interval (output time, s), if any.
    pub fn next_sample(&mut self) -> ([f64; 3], Option<f64>) {
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut mark = None;
        for _ in 0..self.sc.substeps {
            let (t0, th0) = (self.time_s(), self.theta);
            self.step();
            let k0 = (th0 / two_pi).floor();
            let k1 = (self.theta / two_pi).floor();
            if k1 > k0 {
                let f = (k1 * two_pi - th0) / (self.theta - th0);
                mark = Some(t0 + f * self.dt);
            }
        }
        let (mut x, mut y) = self.disk2();
        let mut acc = self.housing_accel();
        let inter = &self.sc.interference;
        if inter.enabled {
            if inter.foundation.enabled && inter.foundation.rms_m > 0.0 {
                let (a1, a2, g) = self.ar;
                for (k, out) in [&mut x, &mut y].into_iter().enumerate() {
                    let s = &mut self.foundation[k];
                    let next = a1 * s[0] + a2 * s[1] + g * self.rng.gaussian();
                    s[1] = s[0];
                    s[0] = next;
                    *out += next;
                }
            }
            if inter.noise.enabled {
                x += inter.noise.displacement_rms_m * self.rng.gaussian();
                y += inter.noise.displacement_rms_m * self.rng.gaussian();
                acc += inter.noise.acceleration_rms_m_per_s2 * self.rng.gaussian();
            }
        }
        self.emitted += 1;
        ([x, y, acc], mark)
    }

    /// Samples still to come.
    pub fn remaining(&self) -> u64 {
        self.total.saturating_sub(self.emitted)
    }

    pub fn set_frame_len(&mut self, n: usize) {
        self.frame_len = n.max(1);
    }

    /// Time of the first sample, ns (the daemon's twin runs on Unix time from its start, like
    /// an acquisition; `simulate` recordings start at 0). Only times move: the samples are the
    /// same whatever the epoch.
    pub fn set_epoch_ns(&mut self, t: u64) {
        self.epoch_ns = t;
    }
}

impl SampleSource for Simulator {
    fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    fn rate_hz(&self) -> f64 {
        self.sc.rate_hz
    }

    fn next_frame(&mut self, out: &mut Frame) -> Result<bool, SourceError> {
        let n = (self.remaining() as usize).min(self.frame_len);
        if n == 0 {
            return Ok(false);
        }
        out.rate_hz = self.sc.rate_hz;
        out.first_sample_time_ns =
            self.epoch_ns + (self.emitted as f64 / self.sc.rate_hz * 1e9).round() as u64;
        out.samples.resize_with(3, Vec::new);
        for s in &mut out.samples {
            s.clear();
        }
        out.keyphasor_ns.clear();
        let t_start = self.emitted as f64 / self.sc.rate_hz;
        for _ in 0..n {
            let (v, mark) = self.next_sample();
            for (k, s) in out.samples.iter_mut().enumerate() {
                s.push(v[k] as f32);
            }
            if let Some(m) = mark {
                out.keyphasor_ns
                    .push(self.epoch_ns + (m.max(0.0) * 1e9).round() as u64);
            }
        }
        let t_mid = t_start + 0.5 * n as f64 / self.sc.rate_hz;
        out.speed_rpm = self.sc.rpm_at(t_mid);
        Ok(true)
    }
}

#[cfg(test)]
mod step_tests {
    use super::*;

    /// Slow reference: each step's displacement is the cracked system's own solution,
    /// (K + a0 M + a1 C + U R T D T^T R^T U^T) q = r by a dense LU, where the step took the 6x6
    /// Woodbury update.
    #[test]
    fn the_rank_six_woodbury_step_solves_the_cracked_system() {
        let sc = crate::twin::tests_sim::quiet(2000.0, 0.4);
        let mut sim = Simulator::new(&sc).unwrap();
        let n = sim.q.len();
        let (mut open, mut closed) = (0, 0);
        for step in 0..400 {
            // Constant speed and no interference: the load is a function of time and angle.
            let (t1, rpm) = (sim.t + sim.dt, sc.rpm_at(sim.time_s()));
            let theta1 = sim.theta + 0.5 * (Simulator::omega(rpm) + Simulator::omega(rpm)) * sim.dt;
            let mut r = DVector::zeros(n);
            sim.force(t1, theta1, rpm, 0.0, &mut r);
            let c = sim.c;
            r += &sim.mass * (&sim.q * c[0] + &sim.v * c[2] + &sim.a * c[3])
                + &sim.damping * (&sim.q * c[1] + &sim.v * c[4] + &sim.a * c[5]);
            sim.step();
            let st = sim.crack_state();
            let th = sim.mouth_angle();
            let eq = sim.equilibrium;
            let dk = crate::twin::crack::rotate_to_fixed(
                &expand(&eq, &sim.table(st.depth_ratio).unwrap().at(st.phi)),
                th,
            );
            let mut full = &sim.stiffness + &sim.mass * c[0] + &sim.damping * c[1];
            for i in 0..12 {
                for j in 0..12 {
                    full[(sim.crack_dofs[i], sim.crack_dofs[j])] += dk[(i, j)];
                }
            }
            let want = full.lu().solve(&r).unwrap();
            let err = (&sim.q - &want).amax() / want.amax();
            assert!(err < 1e-9, "step {step}: relative error {err:e}");
            if dk.amax() > 1e-3 * sim.stiffness.amax() {
                open += 1
            } else {
                closed += 1
            }
        }
        assert!(
            open > 50 && closed > 20,
            "the crack breathes over the steps checked: {open} open, {closed} closed"
        );
    }

    /// A growing crack passes through ever new depths: the cache keeps the nearest few tables,
    /// and a table built again is the one it dropped.
    #[test]
    fn a_growing_crack_keeps_a_bounded_cache_of_the_nearest_tables() {
        let mut sc = crate::twin::tests_sim::quiet(2000.0, 0.0);
        sc.crack.growth = vec![[0.0, 0.1], [0.25, 0.14]];
        let mut sim = Simulator::new(&sc).unwrap();
        let first = sim.table(0.1).unwrap().clone();
        for _ in 0..2048 {
            sim.next_sample();
        }
        let mut keys: Vec<i64> = sim.tables.iter().map(|(k, _)| *k).collect();
        keys.sort_unstable();
        let now = (sc.depth_at(sim.time_s()) / DEPTH_STEP).round() as i64;
        assert_eq!(keys.len(), MAX_TABLES, "{keys:?}");
        assert!(
            keys.windows(2).all(|w| w[0] < w[1]) && keys.contains(&now) && !keys.contains(&40),
            "the nearest distinct depths to {now}: {keys:?}"
        );
        let again = sim.table(0.1).unwrap();
        assert_eq!(again.delta, first.delta, "a rebuilt table is the same");
    }

    #[test]
    fn the_avx2_step_gives_the_baseline_steps_bits() {
        if !cpu_has_avx2_fma() {
            eprintln!("skipped: this CPU has no AVX2 and FMA, so the step has one build only");
            return;
        }
        // A breathing crack with interference: every part of the step runs.
        let mut sc = crate::twin::scenario::Scenario::default();
        sc.crack.depth_ratio = 0.4;
        let (mut wide, mut base) = (Simulator::new(&sc).unwrap(), Simulator::new(&sc).unwrap());
        base.avx2 = false;
        for i in 0..2000 {
            let (a, b) = (wide.next_sample().0, base.next_sample().0);
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "sample {i}");
        }
    }
}
