//! Breathing transverse crack: local compliance from stress-intensity factors, the cracked
//! element's stiffness, and its tabulation against the crack-closure-line position.
//!
//! Crack frame (rotates with the shaft): the depth direction d points from the shaft centre to
//! the crack mouth; the edge direction e runs along the crack front. On the crack face, xi is the
//! coordinate along e, eta along d; the crack occupies eta > R - a. It is cut into strips of
//! constant xi, each of height h = 2 sqrt(R^2 - xi^2) and local depth alpha_max = a - R +
//! sqrt(R^2 - xi^2). Section forces at the crack s = [N, V_d, V_e, T, M1, M2]: M1 bends in the d-z
//! plane and opens the mouth (stress + M1 eta / I), M2 bends in the e-z plane (stress M2 xi / I).
//! Stress-intensity factors per unit load (Tada-Paris-Irwin corrections F1, F2, F_II, F_III):
//! N, M2 -> K_I with F1; M1 -> K_I with F2; V_d -> K_II; V_e -> K_III; T -> K_II (odd in xi) and
//! K_III. The released energy U = (1/E') integral over the open area of
//! [K_I^2 + K_II^2 + m K_III^2], E' = E / (1 - nu^2), with m = 1 + nu (the Dimarogonas form, our
//! default; [`ModeIII::Unit`] gives the form the Papadopoulos-Dimarogonas table follows), and the
//! compliance C_ij = d^2 U / ds_i ds_j (Castigliano).
//!
//! The open part is where the bending stress is tensile: the closure line passes through the
//! centre, normal to the direction phi of greatest tension (phi = 0: tension at the mouth, fully
//! open; phi = pi: fully closed). The element's flexibility at its node-b end, clamped at node a,
//! is g = g0 + J^T C J, with J the lever-arm map from end forces to crack section forces; its
//! stiffness is T g^-1 T^T (T the 12x6 equilibrium matrix). With C = 0 this is exactly the
//! healthy Timoshenko element, which the tests check. So the crack changes the element's
//! stiffness by T D T^T with D = g^-1 - g0^-1, 6x6: the table keeps D, and the simulator's
//! Woodbury update solves a 6x6 system a step where the 12x12 change would need a 12x12 one.

use nalgebra::{SMatrix, SVector};

use super::beam::{Mat12, Section, AXIAL, BX, BY, DOF_PER_NODE, TORSION, X, Y};

pub type Mat6 = SMatrix<f64, 6, 6>;
type Vec6 = SVector<f64, 6>;
/// Element end forces at both nodes (12) from the node-b end forces (6).
pub type Equilibrium = SMatrix<f64, 12, 6>;

/// Strain-energy weight of mode III.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModeIII {
    /// (1 + nu) K_III^2 / E' (Dimarogonas; our default).
    Dimarogonas,
    /// K_III^2 / E' (the form the Papadopoulos-Dimarogonas compliance table follows).
    Unit,
}

fn tan_factor(l: f64) -> f64 {
    let t = std::f64::consts::FRAC_PI_2 * l;
    if t < 1e-8 {
        1.0
    } else {
        (t.tan() / t).sqrt()
    }
}

/// Tada correction for tension.
pub fn f1(l: f64) -> f64 {
    let t = std::f64::consts::FRAC_PI_2 * l;
    tan_factor(l) * (0.752 + 2.02 * l + 0.37 * (1.0 - t.sin()).powi(3)) / t.cos()
}

/// Tada correction for bending.
pub fn f2(l: f64) -> f64 {
    let t = std::f64::consts::FRAC_PI_2 * l;
    tan_factor(l) * (0.923 + 0.199 * (1.0 - t.sin()).powi(4)) / t.cos()
}

pub fn f_ii(l: f64) -> f64 {
    (1.122 - 0.561 * l + 0.085 * l * l + 0.18 * l * l * l) / (1.0 - l).sqrt()
}

pub fn f_iii(l: f64) -> f64 {
    tan_factor(l)
}

/// Gauss-Legendre nodes and weights on [-1, 1].
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 0 { 1.0 } else { p1 };
            let pn1 = if n == 1 { 1.0 } else { p0 };
            dp = n as f64 * (x * pn - pn1) / (x * x - 1.0);
            let dx = pn / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

/// Local compliance of the crack (6x6 over s = [N, V_d, V_e, T, M1, M2]) for the part of the face
/// open under greatest tension at angle `phi` (rad) in the crack frame.
pub struct CrackFace {
    radius: f64,
    depth: f64,
    e_prime: f64,
    m3: f64,
    xi_nodes: Vec<(f64, f64)>,
    alpha_nodes: Vec<(f64, f64)>,
}

impl CrackFace {
    /// `depth_ratio` = a / D.
    pub fn new(
        diameter_m: f64,
        depth_ratio: f64,
        youngs: f64,
        poisson: f64,
        mode3: ModeIII,
    ) -> Self {
        let radius = diameter_m / 2.0;
        Self {
            radius,
            depth: depth_ratio * diameter_m,
            e_prime: youngs / (1.0 - poisson * poisson),
            m3: match mode3 {
                ModeIII::Dimarogonas => 1.0 + poisson,
                ModeIII::Unit => 1.0,
            },
            xi_nodes: gauss_legendre(96),
            alpha_nodes: gauss_legendre(24),
        }
    }

    /// Compliance for the open part at tension angle `phi`; `None` for a fully open face.
    pub fn compliance(&self, phi: Option<f64>) -> Mat6 {
        let (r, a) = (self.radius, self.depth);
        let mut c = Mat6::zeros();
        if a <= 0.0 {
            return c;
        }
        let b = (r * r - (r - a).powi(2)).max(0.0).sqrt();
        let pi = std::f64::consts::PI;
        let (area, i4) = (pi * r * r, pi * r.powi(4) / 4.0);
        for &(u, wu) in &self.xi_nodes {
            let xi = b * u;
            let top = (r * r - xi * xi).sqrt();
            let h = 2.0 * top;
            let amax = a - r + top;
            if amax <= 0.0 {
                continue;
            }
            // Open sub-interval of the strip in alpha (depth from the mouth).
            let (lo, hi) = match phi {
                None => (0.0, amax),
                Some(phi) => {
                    let (cp, sp) = (phi.cos(), phi.sin());
                    // Open where cp (top - alpha) + sp xi > 0.
                    if cp.abs() < 1e-12 {
                        if sp * xi > 0.0 {
                            (0.0, amax)
                        } else {
                            (0.0, 0.0)
                        }
                    } else {
                        let root = top + sp * xi / cp;
                        if cp > 0.0 {
                            (0.0, root.clamp(0.0, amax))
                        } else {
                            (root.clamp(0.0, amax), amax)
                        }
                    }
                }
            };
            if hi <= lo {
                continue;
            }
            for &(v, wv) in &self.alpha_nodes {
                let al = lo + (hi - lo) * (v + 1.0) / 2.0;
                let w = wu * b * wv * (hi - lo) / 2.0;
                let l = al / h;
                let s = (pi * al).sqrt();
                // K per unit section force, by mode.
                let k1 = Vec6::new(
                    s * f1(l) / area,
                    0.0,
                    0.0,
                    0.0,
                    top / i4 * s * f2(l),
                    xi / i4 * s * f1(l),
                );
                let k2 = Vec6::new(
                    0.0,
                    s * f_ii(l) / area,
                    0.0,
                    2.0 * xi / (pi * r.powi(4)) * s * f_ii(l),
                    0.0,
                    0.0,
                );
                let k3 = Vec6::new(
                    0.0,
                    0.0,
                    s * f_iii(l) / area,
                    2.0 * top / (pi * r.powi(4)) * s * f_iii(l),
                    0.0,
                    0.0,
                );
                c += (k1 * k1.transpose() + k2 * k2.transpose() + k3 * k3.transpose() * self.m3)
                    * (2.0 * w / self.e_prime);
            }
        }
        c
    }
}

/// Equilibrium matrix: element end forces at both nodes (12) from the node-b end forces (6,
/// order [z, x, y, torsion, bx, by]) of an element of length `l`.
pub fn equilibrium_matrix(l: f64) -> Equilibrium {
    let mut t = Equilibrium::zeros();
    let b = DOF_PER_NODE;
    for k in 0..6 {
        t[(b + k, k)] = 1.0;
        t[(k, k)] = -1.0;
    }
    // Moments at node a balance the end moments and the end shears' lever arm.
    t[(BX, X)] = -l;
    t[(BY, Y)] = -l;
    t
}

/// Cantilever flexibility of the healthy Timoshenko element at node b (clamped at node a).
fn healthy_flexibility(s: &Section) -> Mat6 {
    let l = s.length_m;
    let ei = s.youngs * s.inertia();
    let kga = s.shear_coefficient() * s.shear_modulus() * s.area();
    let mut g = Mat6::zeros();
    g[(AXIAL, AXIAL)] = l / (s.youngs * s.area());
    g[(TORSION, TORSION)] = l / (s.shear_modulus() * 2.0 * s.inertia());
    for (w, b) in [(X, BX), (Y, BY)] {
        g[(w, w)] = l.powi(3) / (3.0 * ei) + l / kga;
        g[(w, b)] = l * l / (2.0 * ei);
        g[(b, w)] = l * l / (2.0 * ei);
        g[(b, b)] = l / ei;
    }
    g
}

/// Map from node-b end forces (crack-frame element DoFs: x = d, y = e) to crack section forces
/// s = [N, V_d, V_e, T, M1, M2] at distance `arm` from node b. The bending moment at the crack is
/// m = M_b + V_b arm (generalised, conjugate to the slope); the mouth opens under negative
/// curvature in the d-z plane, so M1 = -m_d and likewise M2 = -m_e.
fn section_map(arm: f64) -> Mat6 {
    let mut j = Mat6::zeros();
    j[(0, AXIAL)] = 1.0;
    j[(1, X)] = 1.0;
    j[(2, Y)] = 1.0;
    j[(3, TORSION)] = 1.0;
    j[(4, BX)] = -1.0;
    j[(4, X)] = -arm;
    j[(5, BY)] = -1.0;
    j[(5, Y)] = -arm;
    j
}

/// The element's stiffness at its node-b end (clamped at node a) with a crack compliance `c`:
/// the inverse of its end flexibility g = g0 + J^T C J (crack frame).
fn end_stiffness(s: &Section, position_ratio: f64, c: &Mat6) -> Mat6 {
    let j = section_map(s.length_m * (1.0 - position_ratio));
    let g = healthy_flexibility(s) + j.transpose() * c * j;
    g.try_inverse()
        .expect("element flexibility is positive definite")
}

/// The cracked element's stiffness (crack frame) for a crack compliance `c`: the 12x12 form,
/// the reference the tests hold the table's 6x6 changes to.
pub fn cracked_element(s: &Section, position_ratio: f64, c: &Mat6) -> Mat12 {
    expand(
        &equilibrium_matrix(s.length_m),
        &end_stiffness(s, position_ratio, c),
    )
}

/// The crack's change of the element's end stiffness, D = g^-1 - g0^-1 (crack frame,
/// symmetric), from the healthy end stiffness: the element's stiffness changes by T D T^T.
fn end_stiffness_change(s: &Section, position_ratio: f64, c: &Mat6, healthy: &Mat6) -> Mat6 {
    let d = end_stiffness(s, position_ratio, c) - healthy;
    (d + d.transpose()) * 0.5
}

/// The crack's end-stiffness change tabulated against the tension angle phi in the crack frame.
#[derive(Debug, Clone)]
pub struct CrackTable {
    /// End-stiffness change D (cracked - healthy, crack frame, see [`expand`]) at phi = 2 pi k / n.
    pub delta: Vec<Mat6>,
    /// Fully open and fully closed (= zero) changes, for the Mayes option.
    pub open: Mat6,
    /// Fraction of the crack face open at each tabulated angle.
    pub open_fraction: Vec<f64>,
}

impl CrackTable {
    pub fn build(
        s: &Section,
        diameter_m: f64,
        depth_ratio: f64,
        position_ratio: f64,
        mode3: ModeIII,
        n: usize,
    ) -> Self {
        let face = CrackFace::new(diameter_m, depth_ratio, s.youngs, s.poisson, mode3);
        let healthy = end_stiffness(s, position_ratio, &Mat6::zeros());
        let open_c = face.compliance(None);
        let open = end_stiffness_change(s, position_ratio, &open_c, &healthy);
        let mut delta = Vec::with_capacity(n);
        let mut open_fraction = Vec::with_capacity(n);
        for k in 0..n {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let c = face.compliance(Some(phi));
            delta.push(end_stiffness_change(s, position_ratio, &c, &healthy));
            open_fraction.push(if open_c[(4, 4)] > 0.0 {
                c[(4, 4)] / open_c[(4, 4)]
            } else {
                0.0
            });
        }
        Self {
            delta,
            open,
            open_fraction,
        }
    }

    /// End-stiffness change at tension angle `phi` (rad), linear between rows, crack frame.
    pub fn at(&self, phi: f64) -> Mat6 {
        let n = self.delta.len();
        let x =
            phi.rem_euclid(2.0 * std::f64::consts::PI) / (2.0 * std::f64::consts::PI) * n as f64;
        let i = (x.floor() as usize) % n;
        let f = x - x.floor();
        self.delta[i] * (1.0 - f) + self.delta[(i + 1) % n] * f
    }
}

/// The element's stiffness change T d T^T for an end-stiffness change `d`.
pub fn expand(t: &Equilibrium, d: &Mat6) -> Mat12 {
    let out = t * d * t.transpose();
    (out + out.transpose()) * 0.5
}

/// Rotation of an element's lateral DoFs from the crack frame (d, e) to the fixed frame (x, y)
/// for crack-mouth angle `theta` (rad from +x towards +y): K_fixed = R K_crack R^T.
pub fn frame_rotation(theta: f64) -> Mat12 {
    let (c, s) = (theta.cos(), theta.sin());
    let mut r = Mat12::identity();
    for node in 0..2 {
        let o = node * DOF_PER_NODE;
        for (a, b) in [(X, Y), (BX, BY)] {
            r[(o + a, o + a)] = c;
            r[(o + a, o + b)] = -s;
            r[(o + b, o + a)] = s;
            r[(o + b, o + b)] = c;
        }
    }
    r
}

/// `R k R^T` for R = [`frame_rotation`]`(theta)`, using R's 2x2 block structure (O(n^2)).
pub fn rotate_to_fixed(k: &Mat12, theta: f64) -> Mat12 {
    rotate_pairs(
        k,
        &[
            (X, Y),
            (BX, BY),
            (DOF_PER_NODE + X, DOF_PER_NODE + Y),
            (DOF_PER_NODE + BX, DOF_PER_NODE + BY),
        ],
        (theta.cos(), theta.sin()),
    )
}

/// An end-stiffness change from the crack frame to the fixed frame: the end forces' lateral
/// pairs turn as the element's DoFs do (R T = T R6), so `expand` of the result is
/// [`rotate_to_fixed`] of the expanded change. `(c, s)`: the cosine and sine of the mouth angle.
pub fn rotate_end_to_fixed(d: &Mat6, (c, s): (f64, f64)) -> Mat6 {
    rotate_pairs(d, &[(X, Y), (BX, BY)], (c, s))
}

/// `R m R^T` for the rotation whose cosine and sine are `(c, s)` of each index pair (a, b) of
/// `pairs`.
fn rotate_pairs<const N: usize>(
    k: &SMatrix<f64, N, N>,
    pairs: &[(usize, usize)],
    (c, s): (f64, f64),
) -> SMatrix<f64, N, N> {
    let mut m = *k;
    // Rows: m <- R m.
    for &(a, b) in pairs {
        for j in 0..N {
            let (ra, rb) = (m[(a, j)], m[(b, j)]);
            m[(a, j)] = c * ra - s * rb;
            m[(b, j)] = s * ra + c * rb;
        }
    }
    // Columns: m <- m R^T.
    for &(a, b) in pairs {
        for i in 0..N {
            let (ca, cb) = (m[(i, a)], m[(i, b)]);
            m[(i, a)] = c * ca - s * cb;
            m[(i, b)] = s * ca + c * cb;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::twin::beam::shaft_element;

    #[test]
    fn structured_rotation_equals_the_dense_product() {
        let k = cracked_element(
            &section(),
            0.5,
            &CrackFace::new(0.01, 0.4, 2.11e11, 0.3, ModeIII::Dimarogonas).compliance(Some(0.7)),
        );
        for th in [0.0, 0.3, 2.0, -1.1] {
            let r = frame_rotation(th);
            let dense = r * k * r.transpose();
            assert!((rotate_to_fixed(&k, th) - dense).abs().max() < 1e-12 * k.abs().max());
        }
    }

    fn section() -> Section {
        Section {
            length_m: 0.45 / 11.0,
            diameter_m: 0.01,
            density: 7850.0,
            youngs: 2.11e11,
            poisson: 0.3,
        }
    }

    /// The table's 6x6 change, expanded, is the cracked element minus the healthy one, and it
    /// turns to the fixed frame as the 12x12 change does.
    #[test]
    fn the_end_stiffness_change_is_the_elements_change_and_turns_with_it() {
        let s = section();
        let t = CrackTable::build(&s, 0.01, 0.4, 0.5, ModeIII::Dimarogonas, 72);
        let face = CrackFace::new(0.01, 0.4, 2.11e11, 0.3, ModeIII::Dimarogonas);
        let healthy = cracked_element(&s, 0.5, &Mat6::zeros());
        let eq = equilibrium_matrix(s.length_m);
        for (k, d) in [
            (0usize, t.delta[0]),
            (9, t.delta[9]),
            (30, t.delta[30]),
            (72, t.open),
        ] {
            let c = if k == 72 {
                face.compliance(None)
            } else {
                face.compliance(Some(2.0 * std::f64::consts::PI * k as f64 / 72.0))
            };
            let want = cracked_element(&s, 0.5, &c) - healthy;
            let scale = want.abs().max();
            assert!(
                scale > 1e-3 * healthy.abs().max(),
                "row {k}: the crack changes the element"
            );
            assert!(
                (expand(&eq, &d) - want).abs().max() < 1e-9 * scale,
                "row {k}"
            );
            for th in [0.0f64, 0.7, 2.5, -1.9] {
                let err = (expand(&eq, &rotate_end_to_fixed(&d, (th.cos(), th.sin())))
                    - rotate_to_fixed(&want, th))
                .abs()
                .max();
                assert!(err < 1e-9 * scale, "row {k}, theta {th}: {err}");
            }
        }
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let g = gauss_legendre(8);
        let s: f64 = g.iter().map(|(x, w)| w * x.powi(14)).sum();
        assert!((s - 2.0 / 15.0).abs() < 1e-14, "{s}");
    }

    #[test]
    fn closed_crack_is_the_healthy_element() {
        let s = section();
        let k = cracked_element(&s, 0.5, &Mat6::zeros());
        let e = shaft_element(&s).stiffness;
        let err = (k - e).abs().max() / e.abs().max();
        assert!(err < 1e-9, "{err}");
        let t = CrackTable::build(&s, 0.01, 0.4, 0.5, ModeIII::Dimarogonas, 72);
        assert!(
            expand(&equilibrium_matrix(s.length_m), &t.at(std::f64::consts::PI))
                .abs()
                .max()
                < 1e-9 * e.abs().max()
        );
        assert!(t.open_fraction[36] < 1e-12 && (t.open_fraction[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn flexibility_vanishes_with_depth_and_grows_monotonically() {
        let mut last = 0.0;
        for &d in &[0.0, 0.001, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5] {
            let c = CrackFace::new(0.01, d, 2.11e11, 0.3, ModeIII::Dimarogonas).compliance(None);
            let v = c[(4, 4)];
            if d == 0.0 {
                assert_eq!(v, 0.0);
            } else {
                assert!(v > last, "depth {d}: {v} <= {last}");
            }
            if d == 0.001 {
                assert!(
                    v < 1e-6
                        * CrackFace::new(0.01, 0.4, 2.11e11, 0.3, ModeIII::Dimarogonas)
                            .compliance(None)[(4, 4)]
                );
            }
            last = v;
        }
    }

    #[test]
    fn open_fraction_falls_as_the_closure_line_turns() {
        let t = CrackTable::build(&section(), 0.01, 0.4, 0.5, ModeIII::Dimarogonas, 72);
        for k in 0..36 {
            assert!(
                t.open_fraction[k + 1] <= t.open_fraction[k] + 1e-12,
                "{k}: {:?}",
                &t.open_fraction[..37]
            );
        }
        assert!(t.open_fraction[18] > 0.2 && t.open_fraction[18] < 0.8);
    }

    #[test]
    fn rotation_is_orthogonal_and_quarter_turn_swaps_planes() {
        let r = frame_rotation(std::f64::consts::FRAC_PI_2);
        assert!((r * r.transpose() - Mat12::identity()).abs().max() < 1e-14);
        let mut v = SVector::<f64, 12>::zeros();
        v[X] = 1.0;
        let w = r * v;
        assert!((w[Y] - 1.0).abs() < 1e-14 && w[X].abs() < 1e-14);
    }
}

#[cfg(test)]
mod table_tests {
    use super::*;

    /// The open-crack compliance against the Papadopoulos-Dimarogonas table (committed extract,
    /// tests/peers/papadopoulos_table.py). Dimensionless c = C E R^3 / (1 - nu^2) with R = 1 m.
    #[test]
    fn open_crack_matches_papadopoulos_dimarogonas_table() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/peers/fixtures/papadopoulos.json"
        ))
        .unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let (e, nu) = (2.0e11, 0.3);
        for row in v["rows"].as_array().unwrap() {
            let a_r = row["a_over_r"].as_f64().unwrap();
            if a_r > 1.0 + 1e-9 {
                continue;
            }
            let c = CrackFace::new(2.0, a_r / 2.0, e, nu, ModeIII::Unit).compliance(None)
                * (e / (1.0 - nu * nu));
            // (ours, table key): bending that opens the crack, tension-bending coupling, the two
            // shears (mode II, mode III in the table's unit-weight form).
            for (ours, key) in [
                (c[(4, 4)], "c55"),
                (c[(0, 4)], "c15"),
                (c[(1, 1)], "c33"),
                (c[(2, 2)], "c22"),
            ] {
                let t = row[key].as_f64().unwrap();
                let err = (ours / t - 1.0).abs();
                assert!(
                    err < 0.01,
                    "a/R {a_r} {key}: ours {ours:.5} table {t:.5} ({:.2} %)",
                    err * 100.0
                );
            }
        }
    }
}
