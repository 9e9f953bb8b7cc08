//! The twin's blocked linear algebra, the kernels of the simulator's Newmark step: the banded
//! mass and damping products in diagonal storage ([`Dia`]), the row-blocked dense product with
//! A^-1 ([`gemv_blocked`]), the Woodbury update's subtraction of the crack columns
//! ([`subtract_columns`]), and the CPU check that picks the step's AVX2 build
//! ([`cpu_has_avx2_fma`]). Each kernel adds its terms in the order of the plain product it
//! stands for, so the simulator's output is the same to the bit with or without them; they are
//! `#[inline(always)]` so that they compile into the caller's `#[target_feature]` build.

use nalgebra::{DMatrix, DVector, SVector};

/// A square matrix by its diagonals: diagonal `d` holds `A[i][i + d]` for every row, zero
/// where the matrix is (and where column `i + d` is outside it). The beam's mass and damping
/// matrices are banded (7 and 21 diagonals of 76 rows), so a product runs down the rows in
/// vectors, four diagonals a pass, where a row-by-row sparse dot product was a gather and a
/// serial add chain per row.
#[derive(Debug, Clone, Default)]
pub(super) struct Dia {
    n: usize,
    /// The diagonals with a non-zero entry, ascending.
    offsets: Vec<isize>,
    /// Diagonal `k` at `vals[k * n..(k + 1) * n]`, indexed by row.
    vals: Vec<f64>,
    /// The largest |offset|: zeros on each side of `x` stand for the columns outside.
    pad: usize,
}

/// The product's working vectors: the two row sums and the zero-padded `x`.
#[derive(Debug, Clone, Default)]
pub(super) struct DiaScratch {
    sums: Vec<f64>,
    xp: Vec<f64>,
}

impl Dia {
    pub(super) fn from_dense(m: &DMatrix<f64>) -> Self {
        let n = m.nrows();
        let mut d = Dia {
            n,
            ..Default::default()
        };
        let at = |i: usize, off: isize| {
            usize::try_from(i as isize + off)
                .ok()
                .filter(|&j| j < n)
                .map_or(0.0, |j| m[(i, j)])
        };
        for off in -(n as isize - 1)..n as isize {
            if (0..n).any(|i| at(i, off) != 0.0) {
                d.offsets.push(off);
                d.vals.extend((0..n).map(|i| at(i, off)));
                d.pad = d.pad.max(off.unsigned_abs());
            }
        }
        d
    }

    /// `sums[i] = sum over columns j of A[i][j] x[j]`, each row's terms added in column order
    /// from -0.0, as `Iterator::sum` adds a sparse row's: the diagonals go in ascending order,
    /// and a zero entry adds a zero, which leaves any sum but a zero one as it was.
    #[inline(always)]
    fn row_sums(&self, x: &[f64], xp: &mut Vec<f64>, sums: &mut [f64]) {
        let (n, pad) = (self.n, self.pad);
        xp.clear();
        xp.resize(pad, 0.0);
        xp.extend_from_slice(&x[..n]);
        xp.resize(n + 2 * pad, 0.0);
        let sums = &mut sums[..n];
        sums.fill(-0.0);
        // Diagonal k's values and the stretch of x it multiplies, both exactly n long.
        let diag = |k: usize| {
            (
                &self.vals[k * n..(k + 1) * n],
                &xp[(self.offsets[k] + pad as isize) as usize..][..n],
            )
        };
        let mut k = 0;
        while k + 4 <= self.offsets.len() {
            let ((d0, x0), (d1, x1), (d2, x2), (d3, x3)) =
                (diag(k), diag(k + 1), diag(k + 2), diag(k + 3));
            for i in 0..n {
                sums[i] =
                    (((sums[i] + d0[i] * x0[i]) + d1[i] * x1[i]) + d2[i] * x2[i]) + d3[i] * x3[i];
            }
            k += 4;
        }
        while k < self.offsets.len() {
            let (d0, x0) = diag(k);
            for i in 0..n {
                sums[i] += d0[i] * x0[i];
            }
            k += 1;
        }
    }

    /// `out += m xm + c xc`, per row `(out + m-sum) + c-sum`: the sums and additions of two
    /// sparse `out += A x` passes, so the same to the bit but for the sign of an all-zero row's
    /// sum.
    #[inline(always)]
    pub(super) fn mul_add_pair(
        m: &Dia,
        xm: &DVector<f64>,
        c: &Dia,
        xc: &DVector<f64>,
        out: &mut DVector<f64>,
        scratch: &mut DiaScratch,
    ) {
        let n = m.n;
        debug_assert_eq!(c.n, n, "both matrices factored at the model's size");
        scratch.sums.resize(2 * n, 0.0);
        let (sm, sc) = scratch.sums.split_at_mut(n);
        m.row_sums(xm.as_slice(), &mut scratch.xp, sm);
        c.row_sums(xc.as_slice(), &mut scratch.xp, sc);
        for ((o, &a), &b) in out.as_mut_slice()[..n].iter_mut().zip(&*sm).zip(&*sc) {
            *o = (*o + a) + b;
        }
    }
}

/// AVX2 and FMA on this CPU (std caches the detection).
pub(super) fn cpu_has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `y = a x`, row-blocked: sixteen rows' sums stay in registers over all columns (nalgebra's
/// gemv reloads and stores `y` for every column), eight independent add chains of two lanes,
/// enough to hide the add's latency. Rows left over take one more block of sixteen ending at
/// the last row, overlapping the block before: a row's sum does not depend on its block, and
/// the rows one by one were each an add chain as long as a row (the model's 76 rows left 4,
/// as slow as the 64 before them). Smaller matrices go by eight, then one. Each row is summed
/// in column order as nalgebra does, so the result is the same to the bit.
#[inline(always)]
pub(super) fn gemv_blocked(a: &DMatrix<f64>, x: &DVector<f64>, y: &mut DVector<f64>) {
    let (n, m) = (a.nrows(), a.ncols());
    let (data, x) = (a.as_slice(), &x.as_slice()[..m]);
    let y = &mut y.as_mut_slice()[..n];
    let mut i = 0;
    i = rows_blocked::<16>(data, n, x, y, i);
    if i < n && n >= 16 {
        i = rows_blocked::<16>(data, n, x, y, n - 16);
    }
    i = rows_blocked::<8>(data, n, x, y, i);
    for r in i..n {
        let mut acc = 0.0;
        for (col, &xj) in data.chunks_exact(n).zip(x) {
            acc += col[r] * xj;
        }
        y[r] = acc;
    }
}

/// `y[i..] = a[i.., :] x` by blocks of `B` rows while whole blocks remain; returns the first
/// row not done. `data` is column-major with `n` rows.
#[inline(always)]
fn rows_blocked<const B: usize>(
    data: &[f64],
    n: usize,
    x: &[f64],
    y: &mut [f64],
    mut i: usize,
) -> usize {
    while i + B <= n {
        let mut acc = [0.0f64; B];
        for (col, &xj) in data.chunks_exact(n).zip(x) {
            let col: &[f64; B] = col[i..i + B].try_into().expect("B rows");
            for k in 0..B {
                acc[k] += col[k] * xj;
            }
        }
        y[i..i + B].copy_from_slice(&acc);
        i += B;
    }
    i
}

/// `y -= z w` for the `K` crack columns, row-blocked like [`gemv_blocked`]; each row takes the
/// columns in order, as `K` `axpy`s would, so the result is the same to the bit.
#[inline(always)]
pub(super) fn subtract_columns<const K: usize>(
    z: &DMatrix<f64>,
    w: &SVector<f64, K>,
    y: &mut DVector<f64>,
) {
    const B: usize = 8;
    let n = z.nrows();
    debug_assert_eq!(z.ncols(), K);
    let (data, y) = (z.as_slice(), y.as_mut_slice());
    let neg: [f64; K] = std::array::from_fn(|j| -w[j]);
    let mut i = 0;
    while i + B <= n {
        let mut acc: [f64; B] = y[i..i + B].try_into().expect("eight rows");
        for (j, &c) in neg.iter().enumerate() {
            let col = &data[j * n + i..j * n + i + B];
            for k in 0..B {
                acc[k] += c * col[k];
            }
        }
        y[i..i + B].copy_from_slice(&acc);
        i += B;
    }
    for r in i..n {
        for (j, &c) in neg.iter().enumerate() {
            y[r] += c * data[j * n + r];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference: the rows' sparse dot products, each summed in column order.
    fn sparse_mul_add(m: &DMatrix<f64>, x: &DVector<f64>, out: &mut DVector<f64>) {
        for i in 0..m.nrows() {
            out[i] += (0..m.ncols())
                .filter(|&j| m[(i, j)] != 0.0)
                .map(|j| m[(i, j)] * x[j])
                .sum::<f64>();
        }
    }

    #[test]
    fn the_paired_diagonal_products_are_two_sparse_passes_to_the_bit() {
        let mut rng = crate::dsp::rng::Rng::new(6);
        for n in [1usize, 5, 76, 80] {
            // Banded like the beam's matrices, with scattered zeros and a few far couplings
            // (a pedestal's), which give diagonals mostly of zeros.
            let sparse = |rng: &mut crate::dsp::rng::Rng| {
                DMatrix::from_fn(n, n, |i, j| {
                    let near = i.abs_diff(j) < 9 && rng.uniform() > 0.2;
                    let far = (i + 4 >= n || j + 4 >= n) && i % 16 == 3 && rng.uniform() > 0.5;
                    if near || far {
                        rng.gaussian() * 10f64.powi((rng.uniform() * 8.0) as i32 - 4)
                    } else {
                        0.0
                    }
                })
            };
            let (m, c) = (sparse(&mut rng), sparse(&mut rng));
            let (xm, xc) = (
                DVector::from_fn(n, |_, _| rng.gaussian()),
                DVector::from_fn(n, |_, _| rng.gaussian()),
            );
            let start = DVector::from_fn(n, |_, _| rng.gaussian());
            let (mut two, mut one) = (start.clone(), start);
            sparse_mul_add(&m, &xm, &mut two);
            sparse_mul_add(&c, &xc, &mut two);
            Dia::mul_add_pair(
                &Dia::from_dense(&m),
                &xm,
                &Dia::from_dense(&c),
                &xc,
                &mut one,
                &mut DiaScratch::default(),
            );
            assert_eq!(
                one.as_slice()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>(),
                two.as_slice()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>(),
                "n = {n}"
            );
        }
    }

    #[test]
    fn the_blocked_gemv_is_nalgebras_to_the_bit() {
        let mut rng = crate::dsp::rng::Rng::new(5);
        for n in [1usize, 7, 8, 13, 16, 17, 24, 31, 76, 84, 90] {
            let a = DMatrix::from_fn(n, n, |_, _| {
                rng.gaussian() * 10f64.powi((rng.uniform() * 12.0) as i32 - 6)
            });
            let x = DVector::from_fn(n, |_, _| rng.gaussian());
            let mut want = DVector::zeros(n);
            want.gemv(1.0, &a, &x, 0.0);
            let mut got = DVector::from_element(n, f64::NAN);
            gemv_blocked(&a, &x, &mut got);
            assert_eq!(got, want, "n = {n}");
            if n >= 12 {
                let z = DMatrix::from_fn(n, 6, |_, _| rng.gaussian());
                let w = SVector::<f64, 6>::from_fn(|_, _| rng.gaussian());
                let (mut y1, mut y2) = (x.clone(), x.clone());
                for j in 0..6 {
                    y1.axpy(-w[j], &z.column(j), 1.0);
                }
                subtract_columns(&z, &w, &mut y2);
                assert_eq!(y2, y1, "n = {n}: the Woodbury update");
            }
        }
    }
}
