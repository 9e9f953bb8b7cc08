//! Modes, Campbell diagram, critical speeds and unbalance response of the linear model.
//!
//! Damped modes come from the state-space eigenvalues (real Schur form); each eigenvector is then
//! found by inverse iteration on the quadratic pencil lambda^2 M + lambda (C + Omega G) + K. Modes
//! are classified by where their kinetic energy sits (lateral, torsional, axial) and whirl by the
//! sign of Im(conj(X) Y) summed over the shaft: forward whirl runs with the spin (+x towards +y).

use nalgebra::{Complex, DMatrix, DVector};
use serde::Serialize;

use super::beam::{AXIAL, BX, BY, DOF_PER_NODE, TORSION, X, Y};
use super::rotor::{dof, ModelError, Rotor, System};

type C64 = Complex<f64>;

/// Slowest spin at which modes are solved (see [`modes`]).
pub const MIN_MODAL_RPM: f64 = 30.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ModeKind {
    Lateral,
    Torsional,
    Axial,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Whirl {
    Forward,
    Backward,
}

#[derive(Debug, Clone, Serialize)]
pub struct Mode {
    pub kind: ModeKind,
    pub whirl: Whirl,
    /// Damped natural frequency, Hz.
    pub freq_hz: f64,
    pub zeta: f64,
    /// Node (1-based) with the largest lateral amplitude, and the amplitudes at the disks relative
    /// to it: a short mode-shape summary.
    pub peak_node: usize,
    pub disk_amplitudes: Vec<f64>,
    #[serde(skip)]
    pub shape: DVector<C64>,
}

/// Undamped modes at rest (no gyroscopics): (omega rad/s, real shape), ascending. Rigid-body
/// modes (if any) come first with omega near zero.
pub fn undamped_modes(
    mass: &DMatrix<f64>,
    stiffness: &DMatrix<f64>,
) -> Result<Vec<(f64, DVector<f64>)>, ModelError> {
    let l = mass
        .clone()
        .cholesky()
        .ok_or_else(|| ModelError::Singular("mass matrix not positive definite".into()))?;
    let linv = l
        .l()
        .try_inverse()
        .ok_or_else(|| ModelError::Singular("mass factor".into()))?;
    let a = &linv * stiffness * linv.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let eig = a.symmetric_eigen();
    let mut out: Vec<(f64, DVector<f64>)> = (0..eig.eigenvalues.len())
        .map(|i| {
            (
                eig.eigenvalues[i].max(0.0).sqrt(),
                linv.transpose() * eig.eigenvectors.column(i),
            )
        })
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

fn energy_by_kind<T: Copy>(rotor: &Rotor, shape: &DVector<T>, mag2: impl Fn(T) -> f64) -> [f64; 3] {
    let mut e = [0.0; 3];
    for i in 0..rotor.ndof {
        let w = rotor.mass[(i, i)] * mag2(shape[i]);
        let k = if i >= rotor.config.nodes() * DOF_PER_NODE {
            0
        } else {
            match i % DOF_PER_NODE {
                X | Y | BX | BY => 0,
                TORSION => 1,
                AXIAL => 2,
                _ => unreachable!(),
            }
        };
        e[k] += w;
    }
    e
}

fn kind_of(e: [f64; 3]) -> ModeKind {
    let m = e.iter().cloned().fold(0.0, f64::max);
    if e[0] == m {
        ModeKind::Lateral
    } else if e[1] == m {
        ModeKind::Torsional
    } else {
        ModeKind::Axial
    }
}

/// Kind of a real mode shape.
pub fn classify(rotor: &Rotor, shape: &DVector<f64>) -> ModeKind {
    kind_of(energy_by_kind(rotor, shape, |v| v * v))
}

fn pencil(sys: &System, lambda: C64) -> DMatrix<C64> {
    let n = sys.mass.nrows();
    DMatrix::from_fn(n, n, |i, j| {
        sys.mass[(i, j)] * lambda * lambda + sys.damping[(i, j)] * lambda + sys.stiffness[(i, j)]
    })
}

/// Eigenvector of the quadratic pencil at eigenvalue `lambda` by two steps of inverse iteration.
fn eigenvector(sys: &System, lambda: C64) -> DVector<C64> {
    let n = sys.mass.nrows();
    let shift = lambda * (1.0 + 1e-10) + C64::new(1e-9, 1e-9);
    let lu = pencil(sys, shift).lu();
    let mut v = DVector::from_fn(n, |i, _| {
        C64::new(1.0 + (i as f64 * 0.37).sin(), (i as f64 * 0.71).cos())
    });
    for _ in 0..3 {
        v = lu.solve(&v).unwrap_or(v);
        let norm = v.norm();
        if norm > 0.0 {
            v /= C64::new(norm, 0.0);
        }
    }
    v
}

/// Damped modes at `rpm` with positive frequency, ascending, at most `max_modes`. Overdamped roots
/// (the stiffness-proportional damping overdamps modes above about 2 / beta) are left out.
pub fn modes(rotor: &Rotor, rpm: f64, max_modes: usize) -> Result<Vec<Mode>, ModelError> {
    // At rest each lateral pair is degenerate and its whirl undefined; below 30 rpm the model is
    // solved at 30 rpm, where gyroscopics split each pair clearly enough to tell the whirl
    // (frequencies move by less than 0.05 %).
    let sys = rotor.system(rpm.max(MIN_MODAL_RPM));
    let n = rotor.ndof;
    let minv = sys
        .mass
        .clone()
        .cholesky()
        .ok_or_else(|| ModelError::Singular("mass".into()))?
        .inverse();
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    a.view_mut((0, n), (n, n)).fill_with_identity();
    a.view_mut((n, 0), (n, n))
        .copy_from(&(-(&minv * &sys.stiffness)));
    a.view_mut((n, n), (n, n))
        .copy_from(&(-(&minv * &sys.damping)));
    let mut lams: Vec<C64> = a
        .complex_eigenvalues()
        .iter()
        .cloned()
        .filter(|l| l.im > 1e-3 && -l.re < 0.95 * l.norm())
        .collect();
    lams.sort_by(|x, y| x.im.total_cmp(&y.im));
    let nodes = rotor.config.nodes();
    let mut out = Vec::new();
    for lam in lams.into_iter().take(max_modes) {
        let v = eigenvector(&sys, lam);
        let kind = kind_of(energy_by_kind(rotor, &v, |c| c.norm_sqr()));
        let mut cross = 0.0;
        for node in 1..=nodes {
            cross += (v[dof(node, X)].conj() * v[dof(node, Y)]).im;
        }
        let whirl = if cross < 0.0 {
            Whirl::Forward
        } else {
            Whirl::Backward
        };
        let amp = |node: usize| (v[dof(node, X)].norm_sqr() + v[dof(node, Y)].norm_sqr()).sqrt();
        let peak_node = (1..=nodes)
            .max_by(|&a, &b| amp(a).total_cmp(&amp(b)))
            .unwrap_or(1);
        let peak = amp(peak_node).max(f64::MIN_POSITIVE);
        let disk_amplitudes = rotor
            .config
            .disks
            .iter()
            .map(|d| amp(d.node) / peak)
            .collect();
        out.push(Mode {
            kind,
            whirl,
            freq_hz: lam.im / (2.0 * std::f64::consts::PI),
            zeta: -lam.re / lam.norm(),
            peak_node,
            disk_amplitudes,
            shape: v,
        });
    }
    Ok(out)
}

#[derive(Debug, Clone, Serialize)]
pub struct CriticalSpeed {
    pub order: usize,
    pub whirl: Whirl,
    pub rpm: f64,
}

/// Campbell data: for each speed, the lateral modes (freq Hz, whirl).
pub fn campbell(
    rotor: &Rotor,
    rpms: &[f64],
    max_modes: usize,
) -> Result<Vec<Vec<(f64, Whirl)>>, ModelError> {
    rpms.iter()
        .map(|&r| {
            Ok(modes(rotor, r, max_modes)?
                .into_iter()
                .filter(|m| m.kind == ModeKind::Lateral)
                .map(|m| (m.freq_hz, m.whirl))
                .collect())
        })
        .collect()
}

/// Frequency of the `k`-th (0-based) lateral mode of the given whirl at `rpm`.
fn lateral_freq(
    rotor: &Rotor,
    rpm: f64,
    whirl: Whirl,
    k: usize,
) -> Result<Option<f64>, ModelError> {
    Ok(modes(rotor, rpm, 4 * (k + 4))?
        .into_iter()
        .filter(|m| m.kind == ModeKind::Lateral && m.whirl == whirl)
        .nth(k)
        .map(|m| m.freq_hz))
}

/// Critical speeds below `max_rpm`: where the `k`-th lateral mode of each whirl crosses the
/// synchronous (1X) line, for the first `count` modes. Found by fixed-point iteration
/// rpm = 60 f(rpm), which converges because the frequencies change slowly with speed.
pub fn critical_speeds(
    rotor: &Rotor,
    count: usize,
    max_rpm: f64,
) -> Result<Vec<CriticalSpeed>, ModelError> {
    let mut out = Vec::new();
    for whirl in [Whirl::Forward, Whirl::Backward] {
        for k in 0..count {
            let Some(mut f) = lateral_freq(rotor, 0.0, whirl, k)? else {
                continue;
            };
            let mut rpm = 60.0 * f;
            let mut ok = true;
            for _ in 0..40 {
                if rpm > 1.5 * max_rpm {
                    ok = false;
                    break;
                }
                match lateral_freq(rotor, rpm, whirl, k)? {
                    Some(g) => f = g,
                    None => {
                        ok = false;
                        break;
                    }
                }
                let next = 60.0 * f;
                let done = (next - rpm).abs() < 1e-4 * rpm;
                rpm = next;
                if done {
                    break;
                }
            }
            if ok && rpm <= max_rpm {
                out.push(CriticalSpeed {
                    order: k + 1,
                    whirl,
                    rpm,
                });
            }
        }
    }
    out.sort_by(|a, b| a.rpm.total_cmp(&b.rpm));
    Ok(out)
}

/// Steady unbalance response phasors at `rpm` (x = Re(X e^{i Omega t})).
pub fn unbalance_response(rotor: &Rotor, rpm: f64) -> Result<DVector<C64>, ModelError> {
    let sys = rotor.system(rpm);
    let w = rpm * std::f64::consts::PI / 30.0;
    let d = pencil(&sys, C64::new(0.0, w));
    d.lu()
        .solve(&rotor.unbalance_phasor(rpm))
        .ok_or_else(|| ModelError::Singular(format!("dynamic stiffness at {rpm} rpm")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::twin::config::{BearingKind, TwinConfig};

    #[test]
    fn forward_whirl_stiffens_with_speed_backward_softens() {
        let mut c = TwinConfig::default();
        c.bearing.kind = BearingKind::Linear;
        let r = Rotor::new(&c).unwrap();
        let f0 = lateral_freq(&r, 0.0, Whirl::Forward, 0).unwrap().unwrap();
        let b0 = lateral_freq(&r, 0.0, Whirl::Backward, 0).unwrap().unwrap();
        assert!((f0 - b0).abs() < 1e-3 * f0, "{f0} {b0}");
        let f1 = lateral_freq(&r, 10000.0, Whirl::Forward, 0)
            .unwrap()
            .unwrap();
        let b1 = lateral_freq(&r, 10000.0, Whirl::Backward, 0)
            .unwrap()
            .unwrap();
        assert!(
            f1 > f0 * 1.001 && b1 < b0 / 1.001,
            "forward {f0}->{f1}, backward {b0}->{b1}"
        );
    }

    #[test]
    fn damping_is_calibrated_on_the_first_bending_mode() {
        let mut c = TwinConfig::default();
        c.bearing.kind = BearingKind::Linear;
        let r = Rotor::new(&c).unwrap();
        let m = modes(&r, 0.0, 12).unwrap();
        let first = m.iter().find(|m| m.kind == ModeKind::Lateral).unwrap();
        assert!((first.zeta - 0.01).abs() < 5e-4, "zeta {}", first.zeta);
    }
}
