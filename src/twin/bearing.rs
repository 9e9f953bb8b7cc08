//! Quasi-static Jones-Harris model of an angular-contact ball bearing (7200C by default).
//!
//! Conventions (Harris & Kotzalas, *Rolling Bearing Analysis*; Jones 1960):
//! - Inner ring rotates, outer ring fixed. Per ball at azimuth psi, the inner groove curvature
//!   centre sits at (A1, A2) from the outer one: A1 = B D sin a0 + da + Ri t(psi) (axial),
//!   A2 = B D cos a0 + dr(psi) (radial), B = fi + fo - 1, with the ring's radial displacement
//!   dr(psi) = dx cos psi + dy sin psi and tilt t(psi) = t1 cos psi + t2 sin psi.
//! - Unknowns per ball: ball centre (X1, X2) from the outer groove centre and the two Hertz
//!   deflections; two closure equations and two ball equilibrium equations with centrifugal force
//!   Fc and gyroscopic moment Mg, written with Mg/D and outer-raceway control (lambda_o = 2,
//!   lambda_i = 0). Cage speed wm/w = (1 - g cos ai) / (1 + cos(ai - ao)), ball spin from
//!   Harris's outer-control formula with tan b = sin ao / (cos ao + g), g = D/dm.
//! - Hertz constants from the Hamrock-Brewe approximations at the free contact angle.
//! - Ring equilibrium (axial, both radial directions, both tilts) by damped Newton-Raphson with a
//!   central-difference Jacobian; the stiffness matrix is that Jacobian at the solution.
//!
//! Everything here is in the bearing's local frame: axial along the direction the preload pushes
//! the inner ring. [`BearingTable`] maps it to the shaft's DoFs and tabulates it against speed.

use nalgebra::{SMatrix, SVector};

use super::config::BearingConfig;

pub type Mat5 = SMatrix<f64, 5, 5>;
pub type Vec5 = SVector<f64, 5>;
type Mat4 = SMatrix<f64, 4, 4>;
type Vec4 = SVector<f64, 4>;

/// Fixed geometry and material constants of one bearing.
#[derive(Debug, Clone)]
pub struct BallBearing {
    z: usize,
    d: f64,
    dm: f64,
    fi: f64,
    fo: f64,
    a0: f64,
    /// Radius of the locus of inner groove curvature centres, m.
    ri: f64,
    k_inner: f64,
    k_outer: f64,
    ball_mass: f64,
    ball_inertia: f64,
}

/// State of one ball at the solved equilibrium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallState {
    pub inner_angle_rad: f64,
    pub outer_angle_rad: f64,
    pub inner_load_n: f64,
    pub outer_load_n: f64,
}

/// The solved ring equilibrium.
#[derive(Debug, Clone)]
pub struct Equilibrium {
    /// Ring displacement [axial, x, y, tilt1, tilt2] (m, rad), local frame.
    pub displacement: Vec5,
    /// Stiffness -d(force on ring)/d(displacement), local frame (N/m, N/rad, N m/rad).
    pub stiffness: Mat5,
    pub balls: Vec<BallState>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BearingError {
    #[error("bearing equilibrium did not converge at {rpm} rpm under load {load:?} (residual {residual:.3e} N)")]
    NoConvergence {
        rpm: f64,
        load: [f64; 5],
        residual: f64,
    },
}

/// Hertz constant Q = K delta^1.5 (N/m^1.5) of a ball on a raceway (Hamrock-Brewe fits).
fn hertz_constant(inv_rx: f64, inv_ry: f64, e_prime: f64) -> f64 {
    let (rx, ry) = (1.0 / inv_rx, 1.0 / inv_ry);
    let r = 1.0 / (inv_rx + inv_ry);
    let ratio = ry / rx;
    let k = 1.0339 * ratio.powf(0.636);
    let e2 = 1.0003 + 0.5968 / ratio;
    let f1 = 1.5277 + 0.6023 * ratio.ln();
    std::f64::consts::PI * k * e_prime * (2.0 * e2 * r / 9.0).sqrt() / f1.powf(1.5)
}

impl BallBearing {
    pub fn new(c: &BearingConfig) -> Self {
        let (d, dm) = (c.ball_diameter_m, c.pitch_diameter_m);
        let a0 = c.free_contact_angle_deg.to_radians();
        let g = d * a0.cos() / dm;
        let e_prime = c.youngs_modulus_pa / (1.0 - c.poisson * c.poisson);
        let k_inner = hertz_constant(
            2.0 / d + 2.0 * g / (d * (1.0 - g)),
            2.0 / d - 1.0 / (c.inner_curvature * d),
            e_prime,
        );
        let k_outer = hertz_constant(
            2.0 / d - 2.0 * g / (d * (1.0 + g)),
            2.0 / d - 1.0 / (c.outer_curvature * d),
            e_prime,
        );
        let ball_mass = c.ball_density_kg_per_m3 * std::f64::consts::PI * d.powi(3) / 6.0;
        let ball_inertia = c.ball_density_kg_per_m3 * std::f64::consts::PI * d.powi(5) / 60.0;
        Self {
            z: c.balls,
            d,
            dm,
            fi: c.inner_curvature,
            fo: c.outer_curvature,
            a0,
            ri: dm / 2.0 + (c.inner_curvature - 0.5) * d * a0.cos(),
            k_inner,
            k_outer,
            ball_mass,
            ball_inertia,
        }
    }

    pub fn free_contact_angle_rad(&self) -> f64 {
        self.a0
    }

    fn azimuth(&self, m: usize) -> f64 {
        2.0 * std::f64::consts::PI * m as f64 / self.z as f64
    }

    /// Centrifugal force and gyroscopic moment of a ball at shaft speed w (rad/s) and contact
    /// angles (ai, ao).
    fn ball_dynamics(&self, w: f64, ai: f64, ao: f64) -> (f64, f64) {
        if w == 0.0 {
            return (0.0, 0.0);
        }
        let g = self.d / self.dm;
        let wm = w * (1.0 - g * ai.cos()) / (1.0 + (ai - ao).cos());
        let tb = ao.sin() / (ao.cos() + g);
        let b = tb.atan();
        let wr = w
            / (g * ((ao.cos() + tb * ao.sin()) / (1.0 + g * ao.cos())
                + (ai.cos() + tb * ai.sin()) / (1.0 - g * ai.cos())));
        let fc = 0.5 * self.ball_mass * self.dm * wm * wm;
        let mg = self.ball_inertia * wr.abs() * wm.abs() * b.sin();
        (fc, mg)
    }

    /// Residual of one ball's four equations; u = [X1, X2, di, do].
    fn ball_residual(&self, u: &Vec4, a1: f64, a2: f64, w: f64) -> (Vec4, BallState) {
        let (ri0, ro0) = ((self.fi - 0.5) * self.d, (self.fo - 0.5) * self.d);
        let (x1, x2, di, dox) = (u[0], u[1], u[2], u[3]);
        let (li, lo) = (ri0 + di, ro0 + dox);
        let (sai, cai) = ((a1 - x1) / li, (a2 - x2) / li);
        let (sao, cao) = (x1 / lo, x2 / lo);
        let (ai, ao) = (sai.atan2(cai), sao.atan2(cao));
        let qi = self.k_inner * di.max(0.0).powf(1.5);
        let qo = self.k_outer * dox.max(0.0).powf(1.5);
        let (fc, mg) = self.ball_dynamics(w, ai, ao);
        let (lam_i, lam_o) = (0.0, 2.0);
        let r = Vec4::new(
            (a1 - x1).powi(2) + (a2 - x2).powi(2) - li * li,
            x1 * x1 + x2 * x2 - lo * lo,
            qi * sai - qo * sao - mg / self.d * (lam_i * cai - lam_o * cao),
            qi * cai - qo * cao + mg / self.d * (lam_i * sai - lam_o * sao) + fc,
        );
        (
            r,
            BallState {
                inner_angle_rad: ai,
                outer_angle_rad: ao,
                inner_load_n: qi,
                outer_load_n: qo,
            },
        )
    }

    /// Solves one ball by Newton from `u` (updated in place, warm start).
    fn solve_ball(&self, u: &mut Vec4, a1: f64, a2: f64, w: f64) -> BallState {
        // Scale: geometry equations in m^2, force equations in N.
        for _ in 0..60 {
            let (r, _) = self.ball_residual(u, a1, a2, w);
            let mut j = Mat4::zeros();
            for k in 0..4 {
                let h = 1e-12_f64.max(u[k].abs() * 1e-7);
                let mut up = *u;
                up[k] += h;
                let mut um = *u;
                um[k] -= h;
                let col = (self.ball_residual(&up, a1, a2, w).0
                    - self.ball_residual(&um, a1, a2, w).0)
                    / (2.0 * h);
                j.set_column(k, &col);
            }
            let Some(step) = j.lu().solve(&r) else { break };
            // Limit the step so deflections cannot jump far past zero.
            let lim = 2e-6;
            let scale = (step.abs().max() / lim).max(1.0);
            *u -= step / scale;
            if step.abs().max() < 1e-16 {
                break;
            }
        }
        self.ball_residual(u, a1, a2, w).1
    }

    /// Force the balls exert on the inner ring (local frame), and the balls' states, for ring
    /// displacement `dsp` at speed `w` rad/s. `guess` holds each ball's warm start.
    fn ring_force(&self, dsp: &Vec5, w: f64, guess: &mut [Vec4]) -> (Vec5, Vec<BallState>) {
        let bd = (self.fi + self.fo - 1.0) * self.d;
        let mut f = Vec5::zeros();
        let mut balls = Vec::with_capacity(self.z);
        for (m, u) in guess.iter_mut().enumerate() {
            let psi = self.azimuth(m);
            let (c, s) = (psi.cos(), psi.sin());
            let a1 = bd * self.a0.sin() + dsp[0] + self.ri * (dsp[3] * c + dsp[4] * s);
            let a2 = bd * self.a0.cos() + dsp[1] * c + dsp[2] * s;
            let st = self.solve_ball(u, a1, a2, w);
            let qa = st.inner_load_n * st.inner_angle_rad.sin();
            let qr = st.inner_load_n * st.inner_angle_rad.cos();
            f -= Vec5::new(qa, qr * c, qr * s, qa * self.ri * c, qa * self.ri * s);
            balls.push(st);
        }
        (f, balls)
    }

    fn initial_guess(&self) -> Vec<Vec4> {
        let ro0 = (self.fo - 0.5) * self.d;
        vec![Vec4::new(ro0 * self.a0.sin(), ro0 * self.a0.cos(), 1e-7, 1e-7); self.z]
    }

    fn jacobian(&self, dsp: &Vec5, w: f64, guess: &[Vec4]) -> Mat5 {
        let mut k = Mat5::zeros();
        for i in 0..5 {
            let h = if i < 3 { 1e-9 } else { 1e-9 / self.ri };
            let (mut gp, mut gm) = (guess.to_vec(), guess.to_vec());
            let mut p = *dsp;
            p[i] += h;
            let fp = self.ring_force(&p, w, &mut gp).0;
            let mut q = *dsp;
            q[i] -= h;
            let fm = self.ring_force(&q, w, &mut gm).0;
            k.set_column(i, &(-(fp - fm) / (2.0 * h)));
        }
        k
    }

    /// Ring equilibrium under external load `load` = [Fa, Fx, Fy, M1, M2] on the inner ring (N, N m)
    /// at `rpm`.
    pub fn equilibrium(&self, load: Vec5, rpm: f64) -> Result<Equilibrium, BearingError> {
        let w = rpm * std::f64::consts::PI / 30.0;
        let mut guess = self.initial_guess();
        // Start from the axial-only solution of a Hertz line: Z Ki (d sin a0)^1.5 sin a0 = Fa.
        let fa = load[0].abs().max(1e-3);
        let per_ball = fa / (self.z as f64 * self.a0.sin());
        let kc = 1.0 / (self.k_inner.powf(-2.0 / 3.0) + self.k_outer.powf(-2.0 / 3.0)).powf(1.5);
        let mut dsp = Vec5::new(
            (per_ball / kc).powf(2.0 / 3.0) / self.a0.sin() * load[0].signum(),
            0.0,
            0.0,
            0.0,
            0.0,
        );
        let tol = 1e-9 * (1.0 + load.abs().max());
        let mut residual = f64::INFINITY;
        for _ in 0..100 {
            let (f, _) = self.ring_force(&dsp, w, &mut guess);
            let r = f + load;
            residual = r.abs().max();
            if residual < tol {
                let stiffness = self.jacobian(&dsp, w, &guess);
                let (_, balls) = self.ring_force(&dsp, w, &mut guess);
                return Ok(Equilibrium {
                    displacement: dsp,
                    stiffness,
                    balls,
                });
            }
            let k = self.jacobian(&dsp, w, &guess);
            let Some(step) = k.lu().solve(&r) else { break };
            // Damped step: never move more than 5 um or 1 mrad at once.
            let lim = Vec5::new(5e-6, 5e-6, 5e-6, 1e-3, 1e-3);
            let scale = (0..5).map(|i| step[i].abs() / lim[i]).fold(1.0, f64::max);
            dsp += step / scale;
        }
        Err(BearingError::NoConvergence {
            rpm,
            load: load.into(),
            residual,
        })
    }
}

/// Stiffness of one bearing in the shaft's DoFs [z, x, y, bx, by], tabulated against speed.
#[derive(Debug, Clone)]
pub struct BearingTable {
    step_rpm: f64,
    /// Grid index of the first row.
    first: usize,
    rows: Vec<Mat5>,
    /// The row at rest, always kept (damping calibration, statics).
    rest: Mat5,
}

/// Local-to-shaft map: axial along +z (`sign` = +1) or -z (opposed bearing); tilt t = -sign * b.
pub fn local_to_shaft(sign: f64) -> Mat5 {
    Mat5::from_diagonal(&Vec5::new(sign, 1.0, 1.0, -sign, -sign))
}

impl BearingTable {
    /// Solves the bearing under its preload (axial, along `sign` z) and the shaft load `load_xy`
    /// (N, force of the shaft on the bearing, shaft frame) from 0 to `max_rpm`.
    pub fn build(
        bearing: &BallBearing,
        sign: f64,
        preload_n: f64,
        load_xy: [f64; 2],
        max_rpm: f64,
        step_rpm: f64,
    ) -> Result<Self, BearingError> {
        Self::build_range(bearing, sign, preload_n, load_xy, (0.0, max_rpm), step_rpm)
    }

    /// As [`BearingTable::build`], with rows only for the speeds `range` (rpm) needs (plus rest).
    pub fn build_range(
        bearing: &BallBearing,
        sign: f64,
        preload_n: f64,
        load_xy: [f64; 2],
        range: (f64, f64),
        step_rpm: f64,
    ) -> Result<Self, BearingError> {
        let t = local_to_shaft(sign);
        let load = Vec5::new(preload_n, load_xy[0], load_xy[1], 0.0, 0.0);
        let solve = |rpm: f64| {
            bearing
                .equilibrium(load, rpm)
                .map(|e| t.transpose() * e.stiffness * t)
        };
        let first = (range.0.max(0.0) / step_rpm).floor() as usize;
        let last = ((range.1.max(range.0) / step_rpm).ceil() as usize).max(first + 1);
        let rows = (first..=last)
            .map(|i| solve(i as f64 * step_rpm))
            .collect::<Result<Vec<_>, _>>()?;
        let rest = if first == 0 { rows[0] } else { solve(0.0)? };
        Ok(Self {
            step_rpm,
            first,
            rows,
            rest,
        })
    }

    /// Stiffness at rest.
    pub fn rest(&self) -> Mat5 {
        self.rest
    }

    /// Stiffness at `rpm`, linear in speed between rows, clamped to the table's range.
    pub fn at(&self, rpm: f64) -> Mat5 {
        let x = (rpm.abs() / self.step_rpm - self.first as f64)
            .clamp(0.0, (self.rows.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.rows.len() - 2);
        let f = x - i as f64;
        self.rows[i] * (1.0 - f) + self.rows[i + 1] * f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bearing() -> BallBearing {
        BallBearing::new(&BearingConfig::default())
    }

    fn mean_angles(e: &Equilibrium) -> (f64, f64) {
        let n = e.balls.len() as f64;
        let ai = e.balls.iter().map(|b| b.inner_angle_rad).sum::<f64>() / n;
        let ao = e.balls.iter().map(|b| b.outer_angle_rad).sum::<f64>() / n;
        (ai.to_degrees(), ao.to_degrees())
    }

    #[test]
    fn free_angle_at_rest_and_vanishing_load() {
        let b = bearing();
        let e = b
            .equilibrium(Vec5::new(1e-4, 0.0, 0.0, 0.0, 0.0), 0.0)
            .unwrap();
        let (ai, ao) = mean_angles(&e);
        assert!(
            (ai - 15.0).abs() < 0.02 && (ao - 15.0).abs() < 0.02,
            "{ai} {ao}"
        );
    }

    #[test]
    fn speed_separates_angles_as_jones_harris_predicts() {
        let b = bearing();
        let load = Vec5::new(40.0, 0.0, 0.0, 0.0, 0.0);
        let (ai0, ao0) = mean_angles(&b.equilibrium(load, 0.0).unwrap());
        let (ai1, ao1) = mean_angles(&b.equilibrium(load, 10000.0).unwrap());
        assert!((ai0 - ao0).abs() < 1e-6, "{ai0} {ao0}");
        assert!(
            ao1 < ao0 - 0.05,
            "outer angle falls with speed: {ao0} -> {ao1}"
        );
        assert!(
            ai1 > ai0 + 0.05,
            "inner angle rises with speed: {ai0} -> {ai1}"
        );
        // Under load the angle settles above the free angle.
        assert!(ai0 > 15.0);
    }

    #[test]
    fn stiffness_grows_with_preload_and_is_symmetric_at_rest() {
        let b = bearing();
        let mut last = 0.0;
        for fa in [10.0, 40.0, 100.0, 200.0] {
            let e = b
                .equilibrium(Vec5::new(fa, 0.0, -6.0, 0.0, 0.0), 0.0)
                .unwrap();
            let k = e.stiffness;
            assert!(
                k[(0, 0)] > last && k[(1, 1)] > 0.0 && k[(2, 2)] > 0.0,
                "{k}"
            );
            last = k[(0, 0)];
            let asym = (k - k.transpose()).abs().max() / k.abs().max();
            assert!(asym < 1e-4, "asymmetry {asym} at {fa} N: {k}");
            // Under a vertical load the two radial stiffnesses differ.
            assert!((k[(1, 1)] - k[(2, 2)]).abs() > 1e-4 * k[(2, 2)]);
        }
    }

    #[test]
    fn table_interpolates_between_rows() {
        let b = bearing();
        let t = BearingTable::build(&b, 1.0, 40.0, [0.0, -6.0], 2000.0, 1000.0).unwrap();
        let mid = t.at(500.0);
        let (a, c) = (t.at(0.0), t.at(1000.0));
        assert!(((a + c) / 2.0 - mid).abs().max() < 1e-9 * a.abs().max());
        assert_eq!(t.at(5000.0), t.at(2000.0));
    }
}
