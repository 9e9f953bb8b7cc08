//! Timoshenko shafts assembled from [`beam`] elements against the closed-form frequency equations.

use nalgebra::{DMatrix, Matrix4};

use super::beam::{self, Section, BX, DOF_PER_NODE, X};
use super::modal::undamped_modes;

/// A thick shaft (L/d = 5) so shear deformation and rotary inertia matter.
fn section(elements: usize) -> (Section, f64) {
    let l = 0.05;
    (
        Section {
            length_m: l / elements as f64,
            diameter_m: 0.01,
            density: 7850.0,
            youngs: 2.11e11,
            poisson: 0.3,
        },
        l,
    )
}

fn assemble(s: &Section, elements: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = (elements + 1) * DOF_PER_NODE;
    let (mut m, mut k, mut g) = (
        DMatrix::zeros(n, n),
        DMatrix::zeros(n, n),
        DMatrix::zeros(n, n),
    );
    let el = beam::shaft_element(s);
    for e in 0..elements {
        beam::scatter(&mut m, &el.mass, e);
        beam::scatter(&mut k, &el.stiffness, e);
        beam::scatter(&mut g, &el.gyro, e);
    }
    (m, k)
}

/// x-z bending DoFs with the listed DoFs removed (boundary conditions).
fn bending_plane(m: &DMatrix<f64>, k: &DMatrix<f64>, nodes: usize, fixed: &[usize]) -> Vec<f64> {
    let keep: Vec<usize> = (0..nodes)
        .flat_map(|n| [n * DOF_PER_NODE + X, n * DOF_PER_NODE + BX])
        .filter(|d| !fixed.contains(d))
        .collect();
    let pick =
        |a: &DMatrix<f64>| DMatrix::from_fn(keep.len(), keep.len(), |i, j| a[(keep[i], keep[j])]);
    undamped_modes(&pick(m), &pick(k))
        .unwrap()
        .into_iter()
        .map(|x| x.0)
        .collect()
}

struct Props {
    ei: f64,
    kga: f64,
    rho_a: f64,
    rho_i: f64,
}

fn props(s: &Section) -> Props {
    Props {
        ei: s.youngs * s.inertia(),
        kga: s.shear_coefficient() * s.shear_modulus() * s.area(),
        rho_a: s.density * s.area(),
        rho_i: s.density * s.inertia(),
    }
}

/// Simply supported Timoshenko beam, mode n: the lower root of
/// rhoA rhoI w^4 - (kGA rhoI k^2 + rhoA EI k^2 + rhoA kGA) w^2 + kGA EI k^4 = 0, k = n pi / L.
fn simply_supported(p: &Props, l: f64, n: usize) -> f64 {
    let k = n as f64 * std::f64::consts::PI / l;
    let a = p.rho_a * p.rho_i;
    let b = -(p.kga * p.rho_i * k * k + p.rho_a * p.ei * k * k + p.rho_a * p.kga);
    let c = p.kga * p.ei * k.powi(4);
    ((-b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a)).sqrt()
}

/// Clamped-free Timoshenko beam: determinant of the boundary conditions on the general solution
/// w = A1 cosh az + A2 sinh az + A3 cos bz + A4 sin bz (below the second-spectrum cutoff).
fn cantilever_det(p: &Props, l: f64, w: f64) -> f64 {
    let c = p.rho_a * w * w / p.kga;
    // EI s^2 + (EI c + rhoI w^2) s + c (rhoI w^2 - kGA) = 0, s = lambda^2.
    let (qa, qb, qc) = (
        p.ei,
        p.ei * c + p.rho_i * w * w,
        c * (p.rho_i * w * w - p.kga),
    );
    let disc = (qb * qb - 4.0 * qa * qc).sqrt();
    let (s1, s2) = ((-qb + disc) / (2.0 * qa), (-qb - disc) / (2.0 * qa));
    let (a, b) = (s1.sqrt(), (-s2).sqrt());
    let (pp, q) = ((a * a + c) / a, (c - b * b) / b);
    let (ch, sh, co, si) = ((a * l).cosh(), (a * l).sinh(), (b * l).cos(), (b * l).sin());
    #[rustfmt::skip]
    let m = Matrix4::new(
        1.0, 0.0, 1.0, 0.0,                                   // w(0) = 0
        0.0, pp, 0.0, -q,                                     // psi(0) = 0
        pp * a * ch, pp * a * sh, q * b * co, q * b * si,     // psi'(L) = 0
        a * sh - pp * sh, a * ch - pp * ch, -b * si - q * si, b * co + q * co, // w'(L) - psi(L) = 0
    );
    m.determinant()
}

fn cantilever_roots(p: &Props, l: f64, count: usize) -> Vec<f64> {
    let mut roots = Vec::new();
    let (mut w, dw) = (1.0, 1.0);
    let mut last = cantilever_det(p, l, w);
    while roots.len() < count {
        let next = cantilever_det(p, l, w + dw);
        if last.signum() != next.signum() {
            let (mut lo, mut hi) = (w, w + dw);
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if cantilever_det(p, l, mid).signum() == cantilever_det(p, l, lo).signum() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            roots.push(0.5 * (lo + hi));
        }
        w += dw;
        last = next;
    }
    roots
}

#[test]
fn simply_supported_timoshenko_shaft_matches_its_frequency_equation() {
    let ne = 40;
    let (s, l) = section(ne);
    let (m, k) = assemble(&s, ne);
    let fixed = [X, ne * DOF_PER_NODE + X];
    let fe = bending_plane(&m, &k, ne + 1, &fixed);
    let p = props(&s);
    for n in 1..=3 {
        let exact = simply_supported(&p, l, n);
        let err = fe[n - 1] / exact - 1.0;
        assert!(
            err.abs() < 2e-3,
            "mode {n}: FE {} vs {exact} rad/s ({err:e})",
            fe[n - 1]
        );
        // Euler-Bernoulli would be off by more than the tolerance: shear and rotary inertia count.
        let eb = (n as f64 * std::f64::consts::PI / l).powi(2) * (p.ei / p.rho_a).sqrt();
        assert!(eb / exact - 1.0 > 5e-3, "mode {n}: EB {eb} vs {exact}");
    }
}

#[test]
fn cantilever_timoshenko_shaft_matches_its_frequency_equation() {
    let ne = 24;
    let (s, l) = section(ne);
    let (m, k) = assemble(&s, ne);
    let fe = bending_plane(&m, &k, ne + 1, &[X, BX]);
    let p = props(&s);
    let exact = cantilever_roots(&p, l, 3);
    // Sanity of the reference: the slender limit is Euler-Bernoulli's 1.8751^2.
    let eb1 = 1.875104_f64.powi(2) / (l * l) * (p.ei / p.rho_a).sqrt();
    assert!(
        exact[0] < eb1 && exact[0] > 0.95 * eb1,
        "{} vs EB {eb1}",
        exact[0]
    );
    for n in 0..3 {
        let err = fe[n] / exact[n] - 1.0;
        assert!(
            err.abs() < 2e-3,
            "mode {}: FE {} vs {} rad/s ({err:e})",
            n + 1,
            fe[n],
            exact[n]
        );
    }
}

#[test]
fn free_free_shaft_has_six_rigid_body_modes() {
    let ne = 11;
    let (s, _) = section(ne);
    let (m, k) = assemble(&s, ne);
    let w = undamped_modes(&m, &k).unwrap();
    let first_elastic = w[6].0;
    assert!(first_elastic > 1000.0, "{first_elastic}");
    for (i, (wi, _)) in w.iter().take(6).enumerate() {
        assert!(*wi < 1e-4 * first_elastic, "rigid mode {i}: {wi} rad/s");
    }
}
