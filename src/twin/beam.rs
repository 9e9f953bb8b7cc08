//! Timoshenko shaft element with 6 DoF per node and rigid disks.
//!
//! Per node the DoFs are, in order, [`AXIAL`] (z, along the shaft), [`X`] (horizontal), [`Y`]
//! (vertical, gravity along -y), [`TORSION`] (about z), [`BX`] and [`BY`]: the cross-section
//! rotations in the x-z and y-z planes, signed like the slopes dx/dz and dy/dz (so `BX` is a
//! rotation about +y and `BY` about -x). With that sign both bending planes share one set of
//! element matrices. The spin is about +z; forward whirl runs from +x to +y.
//!
//! Bending: consistent translational and rotary mass and shear-deformable stiffness of a uniform
//! Timoshenko element (shape functions exact for the static Timoshenko beam, as in Friswell et al.,
//! *Dynamics of Rotating Machines*, ch. 5), gyroscopic matrix twice the rotary mass, cross-coupled.
//! Axial and torsion: linear bar elements with consistent mass.

use nalgebra::{DMatrix, SMatrix};

pub const DOF_PER_NODE: usize = 6;
pub const AXIAL: usize = 0;
pub const X: usize = 1;
pub const Y: usize = 2;
pub const TORSION: usize = 3;
pub const BX: usize = 4;
pub const BY: usize = 5;

pub type Mat12 = SMatrix<f64, 12, 12>;
type Mat4 = SMatrix<f64, 4, 4>;

/// Material and section of a uniform solid circular shaft element.
#[derive(Debug, Clone, Copy)]
pub struct Section {
    pub length_m: f64,
    pub diameter_m: f64,
    pub density: f64,
    pub youngs: f64,
    pub poisson: f64,
}

impl Section {
    pub fn area(&self) -> f64 {
        std::f64::consts::PI * self.diameter_m.powi(2) / 4.0
    }
    /// Second moment of area about a diameter, m^4.
    pub fn inertia(&self) -> f64 {
        std::f64::consts::PI * self.diameter_m.powi(4) / 64.0
    }
    pub fn shear_modulus(&self) -> f64 {
        self.youngs / (2.0 * (1.0 + self.poisson))
    }
    /// Cowper's shear coefficient of a solid circle.
    pub fn shear_coefficient(&self) -> f64 {
        6.0 * (1.0 + self.poisson) / (7.0 + 6.0 * self.poisson)
    }
    /// Shear deformation parameter phi = 12 E I / (k G A L^2).
    pub fn shear_parameter(&self) -> f64 {
        12.0 * self.youngs * self.inertia()
            / (self.shear_coefficient()
                * self.shear_modulus()
                * self.area()
                * self.length_m.powi(2))
    }
}

/// Element matrices in one bending plane, DoFs [w1, b1, w2, b2].
fn bending(s: &Section) -> (Mat4, Mat4, Mat4) {
    let l = s.length_m;
    let p = s.shear_parameter();
    let ei = s.youngs * s.inertia();
    let k = ei / ((1.0 + p) * l.powi(3));
    #[rustfmt::skip]
    let kb = Mat4::new(
        12.0, 6.0 * l, -12.0, 6.0 * l,
        6.0 * l, (4.0 + p) * l * l, -6.0 * l, (2.0 - p) * l * l,
        -12.0, -6.0 * l, 12.0, -6.0 * l,
        6.0 * l, (2.0 - p) * l * l, -6.0 * l, (4.0 + p) * l * l,
    ) * k;
    let mt = s.density * s.area() * l / (840.0 * (1.0 + p).powi(2));
    let (m1, m2, m3) = (
        312.0 + 588.0 * p + 280.0 * p * p,
        (44.0 + 77.0 * p + 35.0 * p * p) * l,
        108.0 + 252.0 * p + 140.0 * p * p,
    );
    let (m4, m5, m6) = (
        (26.0 + 63.0 * p + 35.0 * p * p) * l,
        (8.0 + 14.0 * p + 7.0 * p * p) * l * l,
        (6.0 + 14.0 * p + 7.0 * p * p) * l * l,
    );
    #[rustfmt::skip]
    let mtm = Mat4::new(
        m1, m2, m3, -m4,
        m2, m5, m4, -m6,
        m3, m4, m1, -m2,
        -m4, -m6, -m2, m5,
    ) * mt;
    let mr = s.density * s.inertia() / (30.0 * (1.0 + p).powi(2) * l);
    let (r1, r2, r3) = (
        36.0,
        (3.0 - 15.0 * p) * l,
        (4.0 + 5.0 * p + 10.0 * p * p) * l * l,
    );
    let r4 = (-1.0 - 5.0 * p + 5.0 * p * p) * l * l;
    #[rustfmt::skip]
    let mrm = Mat4::new(
        r1, r2, -r1, r2,
        r2, r3, -r2, r4,
        -r1, -r2, r1, -r2,
        r2, r4, -r2, r3,
    ) * mr;
    (mtm, mrm, kb)
}

/// Global index inside the 12-DoF element of bending DoF `i` (0..4) in the plane of `w`/`b`.
fn bend_index(i: usize, w: usize, b: usize) -> usize {
    let node = i / 2;
    node * DOF_PER_NODE + if i.is_multiple_of(2) { w } else { b }
}

/// Mass, stiffness and gyroscopic (per rad/s of spin) matrices of one shaft element.
pub struct ElementMatrices {
    pub mass: Mat12,
    pub stiffness: Mat12,
    pub gyro: Mat12,
}

pub fn shaft_element(s: &Section) -> ElementMatrices {
    let (mt, mr, kb) = bending(s);
    let mut mass = Mat12::zeros();
    let mut stiffness = Mat12::zeros();
    let mut gyro = Mat12::zeros();
    for (w, b) in [(X, BX), (Y, BY)] {
        for i in 0..4 {
            for j in 0..4 {
                let (gi, gj) = (bend_index(i, w, b), bend_index(j, w, b));
                mass[(gi, gj)] += mt[(i, j)] + mr[(i, j)];
                stiffness[(gi, gj)] += kb[(i, j)];
            }
        }
    }
    // Gyroscopic coupling: x-plane rows take +2 Mr on y-plane columns, y-plane rows -2 Mr.
    for i in 0..4 {
        for j in 0..4 {
            let g = 2.0 * mr[(i, j)];
            gyro[(bend_index(i, X, BX), bend_index(j, Y, BY))] += g;
            gyro[(bend_index(i, Y, BY), bend_index(j, X, BX))] -= g;
        }
    }
    let l = s.length_m;
    let (ea, gj) = (s.youngs * s.area(), s.shear_modulus() * 2.0 * s.inertia());
    let (ma, mj) = (
        s.density * s.area() * l / 6.0,
        s.density * 2.0 * s.inertia() * l / 6.0,
    );
    for (dof, k, m) in [(AXIAL, ea / l, ma), (TORSION, gj / l, mj)] {
        let (a, b) = (dof, DOF_PER_NODE + dof);
        stiffness[(a, a)] += k;
        stiffness[(b, b)] += k;
        stiffness[(a, b)] -= k;
        stiffness[(b, a)] -= k;
        mass[(a, a)] += 2.0 * m;
        mass[(b, b)] += 2.0 * m;
        mass[(a, b)] += m;
        mass[(b, a)] += m;
    }
    ElementMatrices {
        mass,
        stiffness,
        gyro,
    }
}

/// Adds a rigid disk at `node` (0-based) to global mass and gyroscopic matrices.
pub fn add_disk(
    mass: &mut DMatrix<f64>,
    gyro: &mut DMatrix<f64>,
    node: usize,
    m: f64,
    id: f64,
    ip: f64,
) {
    let o = node * DOF_PER_NODE;
    for d in [AXIAL, X, Y] {
        mass[(o + d, o + d)] += m;
    }
    mass[(o + TORSION, o + TORSION)] += ip;
    mass[(o + BX, o + BX)] += id;
    mass[(o + BY, o + BY)] += id;
    gyro[(o + BX, o + BY)] += ip;
    gyro[(o + BY, o + BX)] -= ip;
}

/// Scatters a 12x12 element matrix into a global matrix at element `e` (nodes e, e+1).
pub fn scatter(global: &mut DMatrix<f64>, local: &Mat12, e: usize) {
    let o = e * DOF_PER_NODE;
    for i in 0..12 {
        for j in 0..12 {
            global[(o + i, o + j)] += local[(i, j)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn section() -> Section {
        Section {
            length_m: 0.45 / 11.0,
            diameter_m: 0.01,
            density: 7850.0,
            youngs: 2.11e11,
            poisson: 0.3,
        }
    }

    #[test]
    fn mass_and_stiffness_symmetric_gyro_skew() {
        let e = shaft_element(&section());
        assert!((e.mass - e.mass.transpose()).abs().max() < 1e-15 * e.mass.abs().max());
        assert!(
            (e.stiffness - e.stiffness.transpose()).abs().max() < 1e-12 * e.stiffness.abs().max()
        );
        assert!((e.gyro + e.gyro.transpose()).abs().max() < 1e-15 * e.gyro.abs().max());
        // Mass positive definite, stiffness positive semidefinite with 6 rigid-body modes.
        assert!(e.mass.cholesky().is_some());
        let ev = e.stiffness.symmetric_eigenvalues();
        let zero = ev
            .iter()
            .filter(|v| v.abs() < 1e-9 * e.stiffness.abs().max())
            .count();
        assert_eq!(zero, 6, "{ev}");
        assert!(ev.iter().all(|&v| v > -1e-6));
    }

    #[test]
    fn element_carries_the_total_translational_mass() {
        let s = section();
        let e = shaft_element(&s);
        let m = s.density * s.area() * s.length_m;
        for d in [AXIAL, X, Y] {
            let mut u = nalgebra::SVector::<f64, 12>::zeros();
            u[d] = 1.0;
            u[DOF_PER_NODE + d] = 1.0;
            let got = (u.transpose() * e.mass * u)[0];
            assert!((got - m).abs() < 1e-12 * m, "dof {d}: {got} vs {m}");
        }
    }
}
