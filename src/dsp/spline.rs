//! Cubic-spline envelopes: not-a-knot interpolation through sparse knots, evaluated on the
//! integer sample grid.
//!
//! EMD spends most of its time here, so the solve is the O(m) Thomas algorithm on the
//! tridiagonal moment system and evaluation is one Horner polynomial per sample with
//! per-interval coefficients. Not-a-knot end conditions match scipy's `CubicSpline` and
//! `splrep`, which the peers (PyEMD, emd) use, and MATLAB's `spline` used by Rilling's code.

/// Reusable buffers for [`eval_spline`] and [`eval_spline_pair`]; their contents on entry
/// never matter.
#[derive(Debug, Default, Clone)]
pub struct SplineScratch {
    a: System,
    b: System,
    pieces: Vec<Piece>,
}

/// One cubic piece `a + t (b + t (c + t d))`, `t = x - x0`.
#[derive(Debug, Default, Clone, Copy)]
struct Piece {
    /// First sample after the piece (the last piece runs to the end).
    end: usize,
    x0: f64,
    a: f64,
    b: f64,
    c: f64,
    d: f64,
}

/// One tridiagonal moment system: after [`System::forward`], `inv` holds the reciprocal
/// pivots and `rhs` the eliminated right-hand side; after [`System::back`], `moments` holds
/// the second derivatives at every knot.
#[derive(Debug, Default, Clone)]
struct System {
    lower: Vec<f64>,
    diag: Vec<f64>,
    upper: Vec<f64>,
    rhs: Vec<f64>,
    inv: Vec<f64>,
    moments: Vec<f64>,
    /// Reciprocal knot spacings `1 / (x[i+1] - x[i])` and secant slopes, computed once and
    /// shared by assembly and the piece coefficients (divisions are the costly part).
    ih: Vec<f64>,
    slope: Vec<f64>,
    /// Lane-interleaved copies for the blocked solve: `[t * LANES + lane]`.
    lanes: LaneBuffers,
    /// Rows of the current system (the arrays hold padding around them).
    k: usize,
}

#[derive(Debug, Default, Clone)]
struct LaneBuffers {
    lower: Vec<[f64; LANES]>,
    diag: Vec<[f64; LANES]>,
    upper: Vec<[f64; LANES]>,
    rhs: Vec<[f64; LANES]>,
    inv: Vec<[f64; LANES]>,
}

/// Independent blocks solved side by side in SIMD lanes (two AVX2 vectors: two chains).
const LANES: usize = 8;
/// Rows each block solves beyond its own at both ends. The moment system is diagonally dominant
/// by at least two to one, so the error of starting a block mid-system shrinks at least by half
/// per row: after 64 rows it is below 1e-19 relative, far under rounding.
const OVERLAP: usize = 64;
/// Systems with fewer rows use the sequential Thomas algorithm.
const BLOCKED_MIN_ROWS: usize = 16 * OVERLAP;

/// Evaluate the not-a-knot cubic spline through `(xs[i], ys[i])` at `out[j]` for
/// `j = 0..out.len()`, extrapolating with the end polynomials outside the knots.
///
/// Two knots give the line through them, three the parabola (scipy does the same).
///
/// # Panics
/// If `xs.len() != ys.len()`, fewer than two knots are given, or `xs` is not strictly increasing
/// (checked in debug builds only; the EMD caller guarantees it).
pub fn eval_spline(xs: &[f64], ys: &[f64], out: &mut [f64], scratch: &mut SplineScratch) {
    check(xs, ys);
    if xs.len() >= 4 {
        scratch.a.assemble(xs, ys);
        scratch.a.solve();
        scratch.a.end_moments(xs);
        eval_pieces(xs, ys, &scratch.a, out, &mut scratch.pieces);
    } else {
        eval_small(xs, ys, out);
    }
}

/// Evaluate two splines (the upper and lower envelopes) at once. The tridiagonal solves are
/// serial chains of divisions, so running the two side by side lets the CPU overlap them.
///
/// # Panics
/// As [`eval_spline`], for either spline.
#[inline(always)]
pub fn eval_spline_pair(
    (xa, ya, outa): (&[f64], &[f64], &mut [f64]),
    (xb, yb, outb): (&[f64], &[f64], &mut [f64]),
    scratch: &mut SplineScratch,
) {
    check(xa, ya);
    check(xb, yb);
    if xa.len() < 4 || xb.len() < 4 {
        eval_spline(xa, ya, outa, scratch);
        eval_spline(xb, yb, outb, scratch);
        return;
    }
    let SplineScratch { a, b, pieces } = scratch;
    a.assemble(xa, ya);
    b.assemble(xb, yb);
    a.solve();
    b.solve();
    a.end_moments(xa);
    b.end_moments(xb);
    eval_pieces(xa, ya, a, outa, pieces);
    eval_pieces(xb, yb, b, outb, pieces);
}

#[inline(always)]
fn check(xs: &[f64], ys: &[f64]) {
    let m = xs.len();
    assert_eq!(m, ys.len(), "knot positions and values differ in length");
    assert!(m >= 2, "a spline needs at least two knots, got {m}");
    debug_assert!(xs.windows(2).all(|w| w[1] > w[0]), "knots must increase strictly");
}

/// Line (two knots) or parabola (three knots).
#[inline(always)]
fn eval_small(xs: &[f64], ys: &[f64], out: &mut [f64]) {
    let n = out.len();
    if xs.len() == 2 {
        let slope = (ys[1] - ys[0]) / (xs[1] - xs[0]);
        eval_piece(xs[0], ys[0], slope, 0.0, 0.0, 0, n, out);
    } else {
        let (h0, h1) = (xs[1] - xs[0], xs[2] - xs[1]);
        let (d0, d1) = ((ys[1] - ys[0]) / h0, (ys[2] - ys[1]) / h1);
        let c = (d1 - d0) / (h0 + h1);
        let b = d0 - c * h0;
        eval_piece(xs[0], ys[0], b, c, 0.0, 0, n, out);
    }
}

impl System {
    /// Rows for the interior moments M_1 .. M_{m-2}; the not-a-knot conditions eliminate M_0
    /// and M_{m-1}, which keeps the system tridiagonal.
    #[inline(always)]
    fn assemble(&mut self, xs: &[f64], ys: &[f64]) {
        let m = xs.len();
        let k = m - 2;
        // Rows live at OVERLAP..OVERLAP+k, with decoupled identity rows around them so that the
        // blocked solve can read any lane's window without bounds logic.
        let len = k + 2 * OVERLAP + LANES;
        for v in [&mut self.lower, &mut self.diag, &mut self.upper, &mut self.rhs, &mut self.inv] {
            if v.len() < len {
                v.resize(len, 0.0);
            }
        }
        for i in (0..OVERLAP).chain(OVERLAP + k..len) {
            self.lower[i] = 0.0;
            self.diag[i] = 1.0;
            self.upper[i] = 0.0;
            self.rhs[i] = 0.0;
        }
        self.moments.resize(m, 0.0);
        self.ih.resize(m - 1, 0.0);
        self.slope.resize(m - 1, 0.0);
        for (((ih, sl), x), y) in self.ih.iter_mut().zip(self.slope.iter_mut()).zip(xs.windows(2)).zip(ys.windows(2)) {
            *ih = 1.0 / (x[1] - x[0]);
            *sl = (y[1] - y[0]) * *ih;
        }
        let o = OVERLAP;
        for r in 0..k {
            let (hl, hr) = (xs[r + 1] - xs[r], xs[r + 2] - xs[r + 1]);
            self.lower[o + r] = hl;
            self.diag[o + r] = 2.0 * (hl + hr);
            self.upper[o + r] = hr;
            self.rhs[o + r] = 6.0 * (self.slope[r + 1] - self.slope[r]);
        }
        // M_0 = ((h0 + h1) M_1 - h0 M_2) / h1 folded into the first row.
        let (h0, h1) = (xs[1] - xs[0], xs[2] - xs[1]);
        self.diag[o] = (h0 + h1) * (h0 + 2.0 * h1) / h1;
        self.upper[o] = (h1 - h0) * (h1 + h0) / h1;
        // M_{m-1} = ((h_{m-2} + h_{m-3}) M_{m-2} - h_{m-2} M_{m-3}) / h_{m-3} into the last.
        let (hl, hr) = (xs[m - 2] - xs[m - 3], xs[m - 1] - xs[m - 2]);
        self.lower[o + k - 1] = (hl - hr) * (hl + hr) / hl;
        self.diag[o + k - 1] = (hl + hr) * (2.0 * hl + hr) / hl;
        // Couplings outside the system: unused by the sequential solve, zero for the blocked one.
        self.lower[o] = 0.0;
        self.upper[o + k - 1] = 0.0;
        self.k = k;
    }

    /// Solve for the interior moments, sequentially or in lane blocks for large systems.
    #[inline(always)]
    fn solve(&mut self) {
        if self.k >= BLOCKED_MIN_ROWS {
            self.solve_blocked();
        } else {
            self.forward();
            self.back();
        }
    }

    /// Thomas algorithm on `LANES` overlapping blocks at once. Lane `j` owns rows
    /// `j*B .. (j+1)*B` and eliminates from `OVERLAP` rows before to `OVERLAP` rows after them;
    /// rows outside the system are decoupled identity rows. The lanes run in lockstep, so the
    /// serial division chain of one block hides behind the others.
    #[inline(always)]
    fn solve_blocked(&mut self) {
        let k = self.k;
        let b = k.div_ceil(LANES);
        let steps = b + 2 * OVERLAP;
        let lb = &mut self.lanes;
        for v in [&mut lb.lower, &mut lb.diag, &mut lb.upper, &mut lb.rhs, &mut lb.inv] {
            if v.len() < steps {
                v.resize(steps, [0.0; LANES]);
            }
        }
        // Lane j's step t is padded row j*b + t: rows before 0 and after k-1 are the identity
        // padding. Row-major copy: each lane-interleaved row is written whole, once.
        for t in 0..steps {
            for j in 0..LANES {
                let g = j * b + t;
                lb.lower[t][j] = self.lower[g];
                lb.diag[t][j] = self.diag[g];
                lb.upper[t][j] = self.upper[g];
                lb.rhs[t][j] = self.rhs[g];
            }
        }
        // The first row of each lane is treated as having no lower neighbour.
        let mut ip = [0.0; LANES];
        let mut rp = [0.0; LANES];
        for j in 0..LANES {
            ip[j] = 1.0 / lb.diag[0][j];
            rp[j] = lb.rhs[0][j];
        }
        lb.inv[0] = ip;
        for t in 1..steps {
            let (lo, di, upp, rh) = (lb.lower[t], lb.diag[t], lb.upper[t - 1], lb.rhs[t]);
            for j in 0..LANES {
                let w = lo[j] * ip[j];
                ip[j] = 1.0 / (di[j] - w * upp[j]);
                rp[j] = rh[j] - w * rp[j];
            }
            lb.inv[t] = ip;
            lb.rhs[t] = rp;
        }
        // Back substitution, last row of each lane treated as having no upper neighbour; the
        // solution overwrites `lower`, which is no longer needed.
        let mut next = [0.0; LANES];
        for j in 0..LANES {
            next[j] = lb.rhs[steps - 1][j] * lb.inv[steps - 1][j];
        }
        lb.lower[steps - 1] = next;
        for t in (0..steps - 1).rev() {
            let (rh, up, iv) = (lb.rhs[t], lb.upper[t], lb.inv[t]);
            for j in 0..LANES {
                next[j] = (rh[j] - up[j] * next[j]) * iv[j];
            }
            lb.lower[t] = next;
        }
        // Keep only the rows each lane owns.
        for j in 0..LANES {
            let g0 = j * b;
            let len = b.min(k.saturating_sub(g0));
            for (d, s) in self.moments[g0 + 1..g0 + 1 + len].iter_mut().zip(&lb.lower[OVERLAP..OVERLAP + len]) {
                *d = s[j];
            }
        }
    }

    /// Forward elimination. Only the pivot recurrence `p_r = d_r - l_r u_{r-1} / p_{r-1}` is
    /// serial (one division and one subtraction); values are carried in registers, not
    /// reloaded from the arrays just written.
    #[inline(always)]
    fn forward(&mut self) {
        let (k, o) = (self.k, OVERLAP);
        let (lower, diag, upper, rhs, inv) = (&self.lower[o..o + k], &self.diag[o..o + k], &self.upper[o..o + k], &mut self.rhs[o..o + k], &mut self.inv[o..o + k]);
        let mut p = diag[0];
        let mut ip = 1.0 / p;
        inv[0] = ip;
        let mut r_prev = rhs[0];
        for r in 1..k {
            let w = lower[r] * ip;
            p = diag[r] - w * upper[r - 1];
            ip = 1.0 / p;
            inv[r] = ip;
            r_prev = rhs[r] - w * r_prev;
            rhs[r] = r_prev;
        }
    }

    /// Back substitution into `moments[1..=k]`.
    #[inline(always)]
    fn back(&mut self) {
        let (k, o) = (self.k, OVERLAP);
        let (upper, rhs, inv) = (&self.upper[o..o + k], &self.rhs[o..o + k], &self.inv[o..o + k]);
        let mo = &mut self.moments[1..=k];
        let mut next = rhs[k - 1] * inv[k - 1];
        mo[k - 1] = next;
        for r in (0..k - 1).rev() {
            next = (rhs[r] - upper[r] * next) * inv[r];
            mo[r] = next;
        }
    }

    #[inline(always)]
    fn end_moments(&mut self, xs: &[f64]) {
        let m = xs.len();
        let mo = &mut self.moments;
        let (h0, h1) = (xs[1] - xs[0], xs[2] - xs[1]);
        mo[0] = ((h0 + h1) * mo[1] - h0 * mo[2]) / h1;
        let (ha, hb) = (xs[m - 1] - xs[m - 2], xs[m - 2] - xs[m - 3]);
        mo[m - 1] = ((ha + hb) * mo[m - 2] - ha * mo[m - 3]) / hb;
    }
}

/// Evaluate the piecewise cubic of a solved system on the sample grid.
#[inline(always)]
fn eval_pieces(xs: &[f64], ys: &[f64], sys: &System, out: &mut [f64], pieces: &mut Vec<Piece>) {
    let n = out.len();
    let np = xs.len() - 1;
    let mo = &sys.moments;
    // Coefficients first, in a loop without dependencies between pieces.
    pieces.resize(np, Piece::default());
    for (i, p) in pieces.iter_mut().enumerate() {
        let h = xs[i + 1] - xs[i];
        let (mi, mj) = (mo[i], mo[i + 1]);
        let end = if i + 1 == np { n } else { first_at_or_after(xs[i + 1]).min(n) };
        *p = Piece { end, x0: xs[i], a: ys[i], b: sys.slope[i] - h * (2.0 * mi + mj) * (1.0 / 6.0), c: 0.5 * mi, d: (mj - mi) * sys.ih[i] * (1.0 / 6.0) };
    }
    if np * DENSE_PIECE_LEN > n {
        eval_dense(pieces, out);
    } else {
        eval_sparse(pieces, out);
    }
}

/// Below this mean piece length (samples) the per-sample path is faster: short pieces make the
/// per-piece loop exit unpredictable.
const DENSE_PIECE_LEN: usize = 6;

/// Per-piece loops: piece i covers samples `xs[i] <= j < xs[i+1]`; the first piece also takes
/// `j < xs[0]` and the last `j >= xs[m-1]` (extrapolation).
#[inline(always)]
fn eval_sparse(pieces: &[Piece], out: &mut [f64]) {
    let n = out.len();
        let mut lo = 0usize;
    for p in pieces.iter() {
        let hi = p.end;
        if hi > lo {
            eval_piece(p.x0, p.a, p.b, p.c, p.d, lo, hi, out);
            lo = hi;
        }
        if lo >= n {
            break;
        }
    }
}

/// Short pieces: each is evaluated in whole chunks of eight samples (two AVX2 vectors),
/// written unconditionally; the next piece overwrites what spills past its start. Pieces go left
/// to right, so every sample ends with its own piece's value. When no piece is longer than a
/// chunk (the usual case for dense knots) there is no inner loop, hence no unpredictable exit.
#[inline(always)]
fn eval_dense(pieces: &[Piece], out: &mut [f64]) {
    const C: usize = 8;
    let n = out.len();
        let mut lo = 0usize;
    for p in pieces.iter() {
        let hi = p.end;
        let base = lo as f64 - p.x0;
        let mut j = lo;
        loop {
            if j + C <= n {
                let t0 = base + (j - lo) as f64;
                let chunk: &mut [f64; C] = (&mut out[j..j + C]).try_into().unwrap();
                for (q, o) in chunk.iter_mut().enumerate() {
                    let t = t0 + q as f64;
                    *o = p.a + t * (p.b + t * (p.c + t * p.d));
                }
            } else {
                for (q, o) in out[j..hi.max(j)].iter_mut().enumerate() {
                    let t = base + (j - lo + q) as f64;
                    *o = p.a + t * (p.b + t * (p.c + t * p.d));
                }
            }
            j += C;
            if j >= hi {
                break;
            }
        }
        lo = lo.max(hi);
        if lo >= n {
            break;
        }
    }
}

/// Index of the first sample at or after position `x` (0 for negative positions), without a
/// libm call: EMD knots sit on whole samples, so this is usually just a conversion.
#[inline(always)]
fn first_at_or_after(x: f64) -> usize {
    if x <= 0.0 {
        return 0;
    }
    let t = x as usize;
    if (t as f64) < x {
        t + 1
    } else {
        t
    }
}

/// `out[j] = a + t (b + t (c + t d))` with `t = j - x0`, for `j` in `lo..hi`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn eval_piece(x0: f64, a: f64, b: f64, c: f64, d: f64, lo: usize, hi: usize, out: &mut [f64]) {
    let base = lo as f64 - x0;
    // An i32 counter converts to f64 in one instruction (usize does not) and vectorises.
    for (k, o) in (0i32..).zip(out[lo..hi].iter_mut()) {
        let t = base + k as f64;
        *o = a + t * (b + t * (c + t * d));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::rng::Rng;

    /// Slow reference: the full (m x m) not-a-knot system solved by dense Gaussian elimination,
    /// then the spline evaluated by searching for each sample's interval.
    fn reference(xs: &[f64], ys: &[f64], n: usize) -> Vec<f64> {
        let m = xs.len();
        let h: Vec<f64> = xs.windows(2).map(|w| w[1] - w[0]).collect();
        let mut a = vec![vec![0.0; m]; m];
        let mut r = vec![0.0; m];
        // Not-a-knot rows: third-derivative continuity at knots 1 and m-2.
        a[0][0] = -1.0 / h[0];
        a[0][1] = 1.0 / h[0] + 1.0 / h[1];
        a[0][2] = -1.0 / h[1];
        a[m - 1][m - 3] = -1.0 / h[m - 3];
        a[m - 1][m - 2] = 1.0 / h[m - 3] + 1.0 / h[m - 2];
        a[m - 1][m - 1] = -1.0 / h[m - 2];
        for i in 1..m - 1 {
            a[i][i - 1] = h[i - 1];
            a[i][i] = 2.0 * (h[i - 1] + h[i]);
            a[i][i + 1] = h[i];
            r[i] = 6.0 * ((ys[i + 1] - ys[i]) / h[i] - (ys[i] - ys[i - 1]) / h[i - 1]);
        }
        // Gaussian elimination with partial pivoting.
        for col in 0..m {
            let p = (col..m).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs())).unwrap();
            a.swap(col, p);
            r.swap(col, p);
            for row in col + 1..m {
                let f = a[row][col] / a[col][col];
                for k in col..m {
                    a[row][k] -= f * a[col][k];
                }
                r[row] -= f * r[col];
            }
        }
        let mut mo = vec![0.0; m];
        for row in (0..m).rev() {
            let s: f64 = (row + 1..m).map(|k| a[row][k] * mo[k]).sum();
            mo[row] = (r[row] - s) / a[row][row];
        }
        (0..n)
            .map(|j| {
                let x = j as f64;
                let i = xs.iter().rposition(|&k| k <= x).unwrap_or(0).min(m - 2);
                let t = x - xs[i];
                let hx = h[i];
                let b = (ys[i + 1] - ys[i]) / hx - hx * (2.0 * mo[i] + mo[i + 1]) / 6.0;
                ys[i] + t * (b + t * (mo[i] / 2.0 + t * (mo[i + 1] - mo[i]) / (6.0 * hx)))
            })
            .collect()
    }

    fn random_knots(rng: &mut Rng, m: usize) -> (Vec<f64>, Vec<f64>) {
        let mut xs = vec![-3.0 - (rng.next_u64() % 5) as f64];
        for _ in 1..m {
            let last = *xs.last().unwrap();
            xs.push(last + 1.0 + (rng.next_u64() % 7) as f64);
        }
        let ys = (0..m).map(|_| rng.gaussian()).collect();
        (xs, ys)
    }

    #[test]
    fn matches_dense_reference_on_random_knots() {
        let mut rng = Rng::new(7);
        let mut scratch = SplineScratch::default();
        for m in [4usize, 5, 6, 9, 30, 200] {
            for _ in 0..20 {
                let (xs, ys) = random_knots(&mut rng, m);
                let n = (xs[m - 1] + 3.0) as usize;
                let mut out = vec![f64::NAN; n];
                eval_spline(&xs, &ys, &mut out, &mut scratch);
                let want = reference(&xs, &ys, n);
                for (j, (a, b)) in out.iter().zip(&want).enumerate() {
                    assert!((a - b).abs() <= 1e-11 * (1.0 + b.abs()), "m={m} j={j}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn reproduces_a_cubic_exactly_and_interpolates_knots() {
        let f = |x: f64| 0.5 - 0.2 * x + 0.03 * x * x - 0.001 * x * x * x;
        let xs = [-2.0, 1.0, 3.0, 8.0, 9.0, 15.0, 21.0];
        let ys: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
        let mut out = vec![0.0; 25];
        // Dirty scratch must not matter.
        let dirty = System { lower: vec![3.0; 7], diag: vec![9e9; 3], upper: vec![-1.0; 40], rhs: vec![f64::NAN; 2], inv: vec![f64::NAN; 50], moments: vec![1.0; 99], ih: vec![2.0; 5], slope: vec![f64::NAN; 9], lanes: LaneBuffers::default(), k: 77 };
        let mut scratch = SplineScratch { a: dirty.clone(), b: dirty, pieces: vec![Piece::default(); 3] };
        eval_spline(&xs, &ys, &mut out, &mut scratch);
        for (j, v) in out.iter().enumerate() {
            assert!((v - f(j as f64)).abs() < 1e-10, "j={j}");
        }
    }

    #[test]
    fn blocked_solve_matches_sequential() {
        let mut rng = Rng::new(5);
        for m in [BLOCKED_MIN_ROWS + 2, 3000, 12_345] {
            let (mut xs, ys) = random_knots(&mut rng, m);
            // Extreme spacing ratios, as mirrored end knots make, stress the decay argument.
            xs[m / 2] = xs[m / 2 - 1] + 0.01 * (xs[m / 2 + 1] - xs[m / 2 - 1]);
            let (mut seq, mut blk) = (System::default(), System::default());
            seq.assemble(&xs, &ys);
            seq.forward();
            seq.back();
            blk.assemble(&xs, &ys);
            blk.solve_blocked();
            let scale = seq.moments.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for (i, (a, b)) in seq.moments[1..m - 1].iter().zip(&blk.moments[1..m - 1]).enumerate() {
                assert!((a - b).abs() <= 1e-13 * scale, "m={m} row {i}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn pair_equals_two_singles() {
        let mut rng = Rng::new(11);
        let mut s = SplineScratch::default();
        for (ma, mb) in [(4, 4), (4, 9), (57, 55), (300, 301), (3, 20), (2, 2)] {
            let (xa, ya) = random_knots(&mut rng, ma);
            let (xb, yb) = random_knots(&mut rng, mb);
            let n = 60;
            let (mut oa, mut ob, mut ra, mut rb) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            eval_spline_pair((&xa, &ya, &mut oa), (&xb, &yb, &mut ob), &mut s);
            eval_spline(&xa, &ya, &mut ra, &mut s);
            eval_spline(&xb, &yb, &mut rb, &mut s);
            assert_eq!((oa, ob), (ra, rb), "{ma} {mb}");
        }
    }

    #[test]
    fn two_and_three_knots_give_line_and_parabola() {
        let mut s = SplineScratch::default();
        let mut out = vec![0.0; 6];
        eval_spline(&[1.0, 3.0], &[1.0, 5.0], &mut out, &mut s);
        assert_eq!(out, vec![-1.0, 1.0, 3.0, 5.0, 7.0, 9.0]);
        let p = |x: f64| 2.0 + x - 0.5 * x * x;
        eval_spline(&[0.0, 2.0, 5.0], &[p(0.0), p(2.0), p(5.0)], &mut out, &mut s);
        for (j, v) in out.iter().enumerate() {
            assert!((v - p(j as f64)).abs() < 1e-12);
        }
    }
}
