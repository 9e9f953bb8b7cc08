//! Cubic-spline envelopes: not-a-knot interpolation through sparse knots, evaluated on the
//! integer sample grid.
//!
//! EMD spends most of its time here, so the solve is an O(m) LU elimination of the tridiagonal
//! moment system with no division on its serial chain (pivots from continuants), and pieces on
//! whole samples are written from tabulated weights (Horner for long or fractional ones). A
//! solved pair can be written out a stretch at a time ([`SplineScratch::solve_pair`]), so the
//! sift consumes each stretch while it is in cache, or, over a stretch of long pieces, left
//! to the caller to evaluate from the pieces themselves ([`PairEval::long_run`]).
//! Not-a-knot end conditions match scipy's `CubicSpline` and `splrep`, which the peers (PyEMD,
//! emd) use, and MATLAB's `spline` used by Rilling's code.

/// Reusable buffers for [`eval_spline`] and [`eval_spline_pair`]; their contents on entry
/// never matter.
#[derive(Debug, Default, Clone)]
pub struct SplineScratch {
    a: System,
    b: System,
}

/// One tridiagonal moment system for the interior moments M_1 .. M_{m-2}. Its rows are not
/// stored: the solve derives them from the knot positions and the secant slopes as it goes.
/// After [`System::solve`], `moments` holds the second derivatives at every knot.
#[derive(Debug, Default, Clone)]
struct System {
    /// Secant slopes `(y[i+1] - y[i]) / (x[i+1] - x[i])`.
    slope: Vec<f64>,
    /// Forward sweep output per row: `r'_r / p_r` and `u_r / p_r`.
    e: Vec<f64>,
    g: Vec<f64>,
    moments: Vec<f64>,
    /// Rows of the current system.
    k: usize,
    /// Every knot sits on a whole sample (as EMD's do), so pieces can use the weight table.
    whole: bool,
    /// Fewer than four knots: the line or parabola of [`eval_small`].
    small: bool,
    /// Evaluation progress ([`System::advance`]): whether the first piece is written, the
    /// next piece, and the first sample not yet final.
    started: bool,
    next_piece: usize,
    next_sample: usize,
}

/// Rows between rescalings of the continuants in the forward sweep. Each pivot is at most
/// 2 (h_l + h_r) + 2 h_l, so 32 rows grow them by far less than the f64 range even for knots
/// a whole window apart.
const RESCALE_ROWS: usize = 32;

/// State of the forward sweep: θ_{r-2}, θ_{r-1} (θ_{-1} = 1), the previous reciprocal pivot,
/// eliminated right-hand side and upper coupling.
struct Sweep {
    t2: f64,
    t1: f64,
    ip: f64,
    r: f64,
    u: f64,
}

impl Sweep {
    /// Eliminate the row `(l, d, u | rhs)`; returns `(r'/p, u/p)`.
    #[inline(always)]
    fn row(&mut self, l: f64, d: f64, u: f64, rhs: f64) -> (f64, f64) {
        let t = d.mul_add(self.t1, -(l * self.u) * self.t2);
        let ip = self.t1 / t;
        let r = (-(l * self.ip)).mul_add(self.r, rhs);
        (self.t2, self.t1, self.ip, self.r, self.u) = (self.t1, t, ip, r, u);
        (r * ip, u * ip)
    }

    /// Interior row r (knot r+1) from knots `x0, x1, x2` (r..r+2) and slopes `s0, s1` (r, r+1):
    /// `h_r M_r + 2 (h_r + h_{r+1}) M_{r+1} + h_{r+1} M_{r+2} = 6 (s_{r+1} - s_r)`.
    #[inline(always)]
    fn interior(&mut self, x0: f64, x1: f64, x2: f64, s0: f64, s1: f64) -> (f64, f64) {
        let (hl, hr) = (x1 - x0, x2 - x1);
        self.row(hl, 2.0 * (hl + hr), hr, 6.0 * (s1 - s0))
    }

    /// Scale θ_{r-1} and θ_{r-2} together by 2^-e, e the exponent of θ_{r-1}: exact, and it
    /// keeps θ far from overflow.
    #[inline(always)]
    fn rescale(&mut self) {
        let e = ((self.t1.to_bits() >> 52) & 0x7ff) as i64 - 1023;
        let scale = f64::from_bits(((1023 - e) as u64) << 52);
        (self.t2, self.t1) = (self.t2 * scale, self.t1 * scale);
    }
}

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
    let a = &mut scratch.a;
    a.prepare(xs, ys);
    if !a.small {
        a.solve(xs);
        a.end_moments(xs);
    }
    a.advance(xs, ys, out, out.len(), false);
}

/// Evaluate two splines (the upper and lower envelopes) at once. The tridiagonal solves are
/// serial chains, so sweeping the two in one loop lets the CPU overlap them.
///
/// # Panics
/// As [`eval_spline`], for either spline.
#[inline(always)]
pub fn eval_spline_pair(
    (xa, ya, outa): (&[f64], &[f64], &mut [f64]),
    (xb, yb, outb): (&[f64], &[f64], &mut [f64]),
    scratch: &mut SplineScratch,
) {
    let n = outa.len();
    scratch.solve_pair((xa, ya), (xb, yb)).until(n, outa, outb);
}

impl SplineScratch {
    /// Solve two splines (the upper and lower envelopes) for evaluation a stretch at a time,
    /// so a caller can consume each stretch while it is still in cache.
    ///
    /// # Panics
    /// As [`eval_spline`], for either spline.
    #[inline(always)]
    pub fn solve_pair<'a>(
        &'a mut self,
        (xa, ya): (&'a [f64], &'a [f64]),
        (xb, yb): (&'a [f64], &'a [f64]),
    ) -> PairEval<'a> {
        check(xa, ya);
        check(xb, yb);
        let SplineScratch { a, b } = self;
        a.prepare(xa, ya);
        b.prepare(xb, yb);
        match (a.small, b.small) {
            (false, false) => System::solve_pair(a, xa, b, xb),
            (false, true) => a.solve(xa),
            (true, false) => b.solve(xb),
            (true, true) => {}
        }
        for (sys, xs) in [(&mut *a, xa), (&mut *b, xb)] {
            if !sys.small {
                sys.end_moments(xs);
            }
        }
        PairEval {
            xa,
            ya,
            xb,
            yb,
            s: self,
            fma: false,
        }
    }
}

/// A solved spline pair ([`SplineScratch::solve_pair`]) being written out.
pub struct PairEval<'a> {
    xa: &'a [f64],
    ya: &'a [f64],
    xb: &'a [f64],
    yb: &'a [f64],
    s: &'a mut SplineScratch,
    /// Write the pieces with the AVX2 and FMA build of the loop ([`PairEval::dispatched`]).
    fma: bool,
}

impl PairEval<'_> {
    /// Write the pieces with the loop built for AVX2 and FMA, if `on` and the CPU has them:
    /// the dispatched sift builds ask for it, the portable build (the reference) does not.
    /// The same operations, so the same bits.
    #[inline(always)]
    pub fn dispatched(&mut self, on: bool) {
        #[cfg(target_arch = "x86_64")]
        {
            self.fma = on
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
        }
        let _ = on;
    }

    /// Make samples `..until` of both outputs final. Every call must pass the same two
    /// full-length outputs; samples at or past `until` may be written too (scratch values or
    /// final ones), so a caller may only overwrite samples below `until`.
    #[inline(always)]
    pub fn until(&mut self, until: usize, outa: &mut [f64], outb: &mut [f64]) {
        self.s.a.advance(self.xa, self.ya, outa, until, self.fma);
        self.s.b.advance(self.xb, self.yb, outb, until, self.fma);
    }

    /// If every piece of both splines over samples `t..end` is a long interior piece (more
    /// than [`TABLE_MAX_H`] samples, whole knots), the index of each spline's piece holding
    /// sample `t`: the caller may then evaluate the stretch itself from [`PairEval::piece`]
    /// (the same values [`PairEval::until`] writes, to the bit) and call
    /// [`PairEval::skip`]. `t` must be where the evaluation stands: the `until` of the last
    /// call, or the `end` of the last skip.
    #[inline(always)]
    pub fn long_run(&self, t: usize, end: usize) -> Option<(usize, usize)> {
        Some((
            self.s.a.long_run(self.xa, t, end)?,
            self.s.b.long_run(self.xb, t, end)?,
        ))
    }

    /// Piece `i` of the first (`second == false`) or second spline.
    #[inline(always)]
    pub fn piece(&self, second: bool, i: usize) -> Piece {
        if second {
            self.s.b.piece(self.xb, self.yb, i)
        } else {
            self.s.a.piece(self.xa, self.ya, i)
        }
    }

    /// Samples `..end` of a [`PairEval::long_run`] were evaluated by the caller: the next
    /// `until` starts there (samples below `end` are not written).
    #[inline(always)]
    pub fn skip(&mut self, end: usize) {
        self.s.a.skip(self.xa, end);
        self.s.b.skip(self.xb, end);
    }
}

/// A spline piece on whole samples: sample j in `x0..end` is `a + t (b + t (c + t d))` with
/// `t = j - x0`, in fused multiply-adds (`d.mul_add(t, c).mul_add(t, b).mul_add(t, a)`).
#[derive(Debug, Clone, Copy)]
pub struct Piece {
    pub x0: f64,
    pub end: usize,
    pub coef: [f64; 4],
}

#[inline(always)]
fn check(xs: &[f64], ys: &[f64]) {
    let m = xs.len();
    assert_eq!(m, ys.len(), "knot positions and values differ in length");
    assert!(m >= 2, "a spline needs at least two knots, got {m}");
    debug_assert!(
        xs.windows(2).all(|w| w[1] > w[0]),
        "knots must increase strictly"
    );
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

/// Interior rows `r..end` of a system as exact-length slices, bound once per block so the
/// sweep's loop has no bounds checks and keeps its pointers in registers: the knots r, r+1,
/// r+2 and slopes r, r+1 of each row, and the sweep's outputs.
struct Rows<'a> {
    x0: &'a [f64],
    x1: &'a [f64],
    x2: &'a [f64],
    s0: &'a [f64],
    s1: &'a [f64],
    e: &'a mut [f64],
    g: &'a mut [f64],
}

impl<'a> Rows<'a> {
    #[inline(always)]
    fn of(sys: &'a mut System, xs: &'a [f64], r: usize, end: usize) -> Self {
        let System { slope, e, g, .. } = sys;
        Rows {
            x0: &xs[r..end],
            x1: &xs[r + 1..end + 1],
            x2: &xs[r + 2..end + 2],
            s0: &slope[r..end],
            s1: &slope[r + 1..end + 1],
            e: &mut e[r..end],
            g: &mut g[r..end],
        }
    }

    /// Per row: `(((x_r, x_{r+1}), x_{r+2}), (s_r, s_{r+1})), (e_r, g_r)`.
    #[allow(clippy::type_complexity)]
    #[inline(always)]
    fn iter(
        self,
    ) -> impl Iterator<
        Item = (
            (((&'a f64, &'a f64), &'a f64), (&'a f64, &'a f64)),
            (&'a mut f64, &'a mut f64),
        ),
    > {
        self.x0
            .iter()
            .zip(self.x1)
            .zip(self.x2)
            .zip(self.s0.iter().zip(self.s1))
            .zip(self.e.iter_mut().zip(self.g.iter_mut()))
    }
}

impl System {
    /// Slopes for the rows of the interior moments M_1 .. M_{m-2}; the not-a-knot conditions
    /// eliminate M_0 and M_{m-1}, which keeps the system tridiagonal. Resets the evaluation.
    #[inline(always)]
    fn prepare(&mut self, xs: &[f64], ys: &[f64]) {
        (self.started, self.next_piece, self.next_sample) = (false, 0, 0);
        let m = xs.len();
        self.small = m < 4;
        if self.small {
            return;
        }
        let k = m - 2;
        for v in [&mut self.e, &mut self.g] {
            v.resize(k, 0.0);
        }
        self.moments.resize(m, 0.0);
        self.slope.resize(m - 1, 0.0);
        let mut fractional = false;
        // Exact-length slices and zipped iterators: no bounds checks, so the loop vectorises.
        for (((sl, &x0), &x1), (&y0, &y1)) in self.slope[..m - 1]
            .iter_mut()
            .zip(&xs[..m - 1])
            .zip(&xs[1..])
            .zip(ys[..m - 1].iter().zip(&ys[1..]))
        {
            *sl = (y1 - y0) / (x1 - x0);
            fractional |= (x0 + ROUND) - ROUND != x0;
        }
        // Positions must also convert to sample indices exactly.
        self.whole = !fractional
            && xs[m - 1] == (xs[m - 1] + ROUND) - ROUND
            && xs[0].abs() < 1e15
            && xs[m - 1].abs() < 1e15;
        self.k = k;
    }

    /// Solve for the interior moments: LU elimination whose pivots come from continuants.
    ///
    /// Row r (knot r+1) is `l_r M_r + d_r M_{r+1} + u_r M_{r+2} = 6 (s_{r+1} - s_r)` with
    /// `l_r = h_r`, `u_r = h_{r+1}`, `d_r = 2 (h_r + h_{r+1})`; the first and last rows carry
    /// the not-a-knot conditions. The Thomas algorithm's pivot recurrence
    /// `p_r = d_r - l_r u_{r-1} / p_{r-1}` puts a division on the serial chain (about 22 cycles
    /// a row). The pivots are ratios `p_r = θ_r / θ_{r-1}` of the leading principal minors,
    /// which obey the division-free recurrence `θ_r = d_r θ_{r-1} - l_r u_{r-1} θ_{r-2}`: the
    /// chain is one multiply-add a row and the divisions, off the chain, overlap. The recurrence
    /// follows the dominant solution of a diagonally dominant system, so it is stable; θ is
    /// rescaled by a power of two every [`RESCALE_ROWS`] rows, which leaves every ratio exact.
    /// The forward sweep stores `r'_r / p_r` and `u_r / p_r`, so back substitution is one
    /// multiply-add a row too.
    #[inline(always)]
    fn solve(&mut self, xs: &[f64]) {
        let k = self.k;
        let mut st = self.first_row(xs);
        self.rows(xs, &mut st, 1, k - 1);
        self.last_row(xs, &mut st);
        self.back(0.0, 0, k);
    }

    /// Both systems of a spline pair: the rows they share in number are swept in one loop,
    /// so the two serial chains overlap. Each value sees the operations of [`System::solve`]
    /// (rescaling by powers of two at other rows changes no rounding), so the result is
    /// bit-identical to two separate solves.
    #[inline(always)]
    fn solve_pair(a: &mut System, xa: &[f64], b: &mut System, xb: &[f64]) {
        let (ka, kb) = (a.k, b.k);
        let joint = ka.min(kb) - 1;
        let (mut sa, mut sb) = (a.first_row(xa), b.first_row(xb));
        let mut r = 1;
        while r < joint {
            let end = (r + RESCALE_ROWS).min(joint);
            let rows = Rows::of(a, xa, r, end)
                .iter()
                .zip(Rows::of(b, xb, r, end).iter());
            for (
                ((((&xa0, &xa1), &xa2), (&sa0, &sa1)), (ea, ga)),
                ((((&xb0, &xb1), &xb2), (&sb0, &sb1)), (eb, gb)),
            ) in rows
            {
                (*ea, *ga) = sa.interior(xa0, xa1, xa2, sa0, sa1);
                (*eb, *gb) = sb.interior(xb0, xb1, xb2, sb0, sb1);
            }
            sa.rescale();
            sb.rescale();
            r = end;
        }
        a.rows(xa, &mut sa, joint, ka - 1);
        b.rows(xb, &mut sb, joint, kb - 1);
        a.last_row(xa, &mut sa);
        b.last_row(xb, &mut sb);
        let (mut na, mut nb) = (a.back(0.0, joint, ka), b.back(0.0, joint, kb));
        let a_back = a.moments[1..=joint]
            .iter_mut()
            .zip(&a.e[..joint])
            .zip(&a.g[..joint]);
        let b_back = b.moments[1..=joint]
            .iter_mut()
            .zip(&b.e[..joint])
            .zip(&b.g[..joint]);
        for (((ma, &ea), &ga), ((mb, &eb), &gb)) in a_back.zip(b_back).rev() {
            na = (-ga).mul_add(na, ea);
            *ma = na;
            nb = (-gb).mul_add(nb, eb);
            *mb = nb;
        }
    }

    /// The first row: M_0 = ((h0 + h1) M_1 - h0 M_2) / h1 folded in.
    #[inline(always)]
    fn first_row(&mut self, xs: &[f64]) -> Sweep {
        let mut st = Sweep {
            t2: 0.0,
            t1: 1.0,
            ip: 0.0,
            r: 0.0,
            u: 0.0,
        };
        let (h0, h1) = (xs[1] - xs[0], xs[2] - xs[1]);
        (self.e[0], self.g[0]) = st.row(
            0.0,
            (h0 + h1) * (h0 + 2.0 * h1) / h1,
            (h1 - h0) * (h1 + h0) / h1,
            6.0 * (self.slope[1] - self.slope[0]),
        );
        st
    }

    /// Interior rows `r0..r1` of this system alone, rescaling every [`RESCALE_ROWS`] rows.
    #[inline(always)]
    fn rows(&mut self, xs: &[f64], st: &mut Sweep, r0: usize, r1: usize) {
        let mut r = r0;
        while r < r1 {
            let end = (r + RESCALE_ROWS).min(r1);
            for ((((&x0, &x1), &x2), (&s0, &s1)), (e, g)) in Rows::of(self, xs, r, end).iter() {
                (*e, *g) = st.interior(x0, x1, x2, s0, s1);
            }
            st.rescale();
            r = end;
        }
    }

    /// The last row: M_{m-1} = ((h_{m-2} + h_{m-3}) M_{m-2} - h_{m-2} M_{m-3}) / h_{m-3} folded in.
    #[inline(always)]
    fn last_row(&mut self, xs: &[f64], st: &mut Sweep) {
        let k = self.k;
        let m = k + 2;
        let (hl, hr) = (xs[m - 2] - xs[m - 3], xs[m - 1] - xs[m - 2]);
        (self.e[k - 1], self.g[k - 1]) = st.row(
            (hl - hr) * (hl + hr) / hl,
            (hl + hr) * (2.0 * hl + hr) / hl,
            0.0,
            6.0 * (self.slope[m - 2] - self.slope[m - 3]),
        );
    }

    /// Back substitution over rows `r1-1` down to `r0`, starting from M_{r1+1} = `next`;
    /// returns M_{r0+1}.
    #[inline(always)]
    fn back(&mut self, mut next: f64, r0: usize, r1: usize) -> f64 {
        for ((mo, &e), &g) in self.moments[r0 + 1..=r1]
            .iter_mut()
            .zip(&self.e[r0..r1])
            .zip(&self.g[r0..r1])
            .rev()
        {
            next = (-g).mul_add(next, e);
            *mo = next;
        }
        next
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
///
/// Piece i covers samples `xs[i] <= j < xs[i+1]`; the first piece also takes `j < xs[0]` and
/// the last `j >= xs[m-1]` (extrapolation). EMD's knots sit on whole samples and are mostly a
/// few samples apart, so a piece whose ends are whole samples at most [`TABLE_MAX_H`] apart is
/// written from tabulated weights of its two values and two moments (see [`WEIGHTS`]): no
/// per-piece coefficients and no loop with an unpredictable exit. Other pieces get their
/// Horner coefficients and a vectorised loop.
impl System {
    /// Make samples `..until` of `out` final (pieces evaluated in order from where the last
    /// call stopped); see [`PairEval::until`]. Fractional knots and small systems are written
    /// whole on the first call.
    #[inline(always)]
    fn advance(&mut self, xs: &[f64], ys: &[f64], out: &mut [f64], until: usize, fma: bool) {
        let n = out.len();
        if self.next_sample >= until.min(n) && self.started {
            return;
        }
        self.started = true;
        if self.small {
            eval_small(xs, ys, out);
            self.next_sample = n;
            return;
        }
        let np = xs.len() - 1;
        if !self.whole {
            let mut lo = 0usize;
            for i in 0..np {
                let hi = if i + 1 == np {
                    n
                } else {
                    first_at_or_after(xs[i + 1]).min(n)
                };
                if hi > lo {
                    general_piece(xs, ys, self, i, lo, hi, out);
                    lo = hi;
                }
                if lo >= n {
                    break;
                }
            }
            self.next_sample = n;
            return;
        }
        if self.next_piece == 0 && self.next_sample == 0 {
            // Skip the pieces left of sample 0; the first piece reaching past it (it may start
            // before 0) and the last one (it may extrapolate) take the general path.
            let mut i = 0;
            while i + 1 < np && xs[i + 1] <= 0.0 {
                i += 1;
            }
            let lo = if i + 1 == np {
                n
            } else {
                (xs[i + 1] as i64 as usize).min(n)
            };
            general_piece(xs, ys, self, i, 0, lo, out);
            (self.next_piece, self.next_sample) = (i + 1, lo);
        }
        // After a skip the evaluation may stand inside a long interior piece: its rest takes
        // the general path (the same offsets from its first knot, so the same values).
        if self.next_piece + 1 < np && self.next_sample as f64 > xs[self.next_piece] {
            let i = self.next_piece;
            let hi = (xs[i + 1] as usize).min(n);
            general_piece(xs, ys, self, i, self.next_sample, hi, out);
            (self.next_piece, self.next_sample) = (i + 1, hi);
            if hi >= until {
                return;
            }
        }
        let first = self.next_piece.min(np - 1);
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `fma` is set only on a CPU with AVX2 and FMA (`PairEval::dispatched`).
        let (done, mut lo) = if fma {
            unsafe { self.interior_fma(xs, ys, out, first, until) }
        } else {
            self.interior(xs, ys, out, first, until)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let (done, mut lo) = {
            let _ = fma;
            self.interior(xs, ys, out, first, until)
        };
        let next = first + done;
        if next >= np - 1 && lo < n && lo < until {
            general_piece(xs, ys, self, np - 1, lo, n, out);
            lo = n;
        }
        (self.next_piece, self.next_sample) = (next, lo);
    }
}

impl System {
    /// The interior pieces of [`System::advance`] from piece `first`, which starts at sample
    /// `next_sample`, until sample `until` is written or only the last piece is left;
    /// returns the pieces done and the sample reached.
    #[inline(always)]
    fn interior(
        &self,
        xs: &[f64],
        ys: &[f64],
        out: &mut [f64],
        first: usize,
        until: usize,
    ) -> (usize, usize) {
        let (n, np) = (out.len(), xs.len() - 1);
        // Pieces first..np-2 from exact slices of their right knots (no bounds checks), each
        // piece's left knot carried over from the piece before: three loads a piece, not six.
        let mut lo = self.next_sample;
        let mo = &self.moments;
        let (mut x0, mut yi, mut mi) = (xs[first], ys[first], mo[first]);
        let ends = xs[first + 1..np]
            .iter()
            .zip(&ys[first + 1..np])
            .zip(&mo[first + 1..np]);
        let mut done = 0;
        for ((&x1, &yj), &mj) in ends {
            if lo >= until {
                break;
            }
            // Here lo == x0: pieces follow each other on whole samples. The spacing is a whole
            // number below 2^52, so adding 2^52 puts it in the low mantissa bits.
            let hu = ((x1 - x0) + ROUND).to_bits().wrapping_sub(ROUND.to_bits()) as usize;
            if let (true, Some(chunk)) = (hu <= 8, out.get_mut(lo..lo + 8)) {
                // Whole chunks written unconditionally; what spills past the piece is
                // overwritten by the pieces after it, which go left to right and cover every
                // later sample.
                weighted::<8>(&WEIGHTS[hu], yi, yj, mi, mj, chunk);
            } else if let (true, Some(chunk)) =
                (hu <= TABLE_MAX_H, out.get_mut(lo..lo + TABLE_MAX_H))
            {
                weighted::<TABLE_MAX_H>(&WEIGHTS[hu], yi, yj, mi, mj, chunk);
            } else if lo + hu.next_multiple_of(4) <= n {
                long_piece(xs, ys, self, first + done, lo, hu, out);
            } else {
                general_piece(xs, ys, self, first + done, lo, (lo + hu).min(n), out);
            }
            lo += hu;
            done += 1;
            (x0, yi, mi) = (x1, yj, mj);
        }
        (done, lo)
    }

    /// [`System::interior`] compiled for AVX2 and FMA as a function of its own: inlined in
    /// the sift, the loop shared the registers of the whole tiled pass and reloaded three
    /// pointers from the stack every piece.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[inline(never)]
    unsafe fn interior_fma(
        &self,
        xs: &[f64],
        ys: &[f64],
        out: &mut [f64],
        first: usize,
        until: usize,
    ) -> (usize, usize) {
        self.interior(xs, ys, out, first, until)
    }
}

impl System {
    /// The piece holding sample `t`, searched from the evaluation's position.
    #[inline(always)]
    fn piece_at(&self, xs: &[f64], t: usize) -> usize {
        let np = xs.len() - 1;
        let tf = t as f64;
        let mut i = self.next_piece.min(np - 1);
        while i > 0 && xs[i] > tf {
            i -= 1;
        }
        while i + 1 < np && xs[i + 1] <= tf {
            i += 1;
        }
        i
    }

    /// See [`PairEval::long_run`]. Only after the first `advance` (the first pieces take the
    /// general path) and on whole knots.
    #[inline(always)]
    fn long_run(&self, xs: &[f64], t: usize, end: usize) -> Option<usize> {
        if self.small || !self.whole || !self.started {
            return None;
        }
        let np = xs.len() - 1;
        let i0 = self.piece_at(xs, t);
        let mut i = i0;
        let endf = end as f64;
        // Interior pieces 1..np-2 (the first and last take the general path in `advance`).
        while xs[i] < endf {
            if i == 0 || i + 1 >= np || xs[i] < 0.0 || xs[i + 1] - xs[i] <= TABLE_MAX_H as f64 {
                return None;
            }
            i += 1;
        }
        Some(i0)
    }

    #[inline(always)]
    fn piece(&self, xs: &[f64], ys: &[f64], i: usize) -> Piece {
        let (a, b, c, d) = horner_coefficients(xs, ys, self, i);
        Piece {
            x0: xs[i],
            end: xs[i + 1] as usize,
            coef: [a, b, c, d],
        }
    }

    /// See [`PairEval::skip`]: the evaluation continues at `end`, inside the piece holding it
    /// if need be (a long interior piece: `long_run` checked the pieces before `end`).
    #[inline(always)]
    fn skip(&mut self, xs: &[f64], end: usize) {
        if self.next_sample >= end {
            return;
        }
        self.next_piece = self.piece_at(xs, end);
        self.next_sample = end;
    }
}

/// Piece i on samples `lo..hi` from its Horner coefficients. A function marked for inlining,
/// not a closure: closures do not inherit the caller's target features, and `mul_add` built
/// without FMA is a libm call per sample.
#[inline(always)]
fn general_piece(
    xs: &[f64],
    ys: &[f64],
    sys: &System,
    i: usize,
    lo: usize,
    hi: usize,
    out: &mut [f64],
) {
    let (a, b, c, d) = horner_coefficients(xs, ys, sys, i);
    eval_piece(xs[i], a, b, c, d, lo, hi, out);
}

/// Piece i's cubic `a + t (b + t (c + t d))` in the offset `t` from its first knot.
#[inline(always)]
fn horner_coefficients(xs: &[f64], ys: &[f64], sys: &System, i: usize) -> (f64, f64, f64, f64) {
    let (h, mi, mj) = (xs[i + 1] - xs[i], sys.moments[i], sys.moments[i + 1]);
    let b = sys.slope[i] - h * (2.0 * mi + mj) * (1.0 / 6.0);
    (ys[i], b, 0.5 * mi, (mj - mi) / h * (1.0 / 6.0))
}

/// An interior piece of `hu` samples from its first knot `lo`, on whole samples, so the
/// offsets are 0, 1, 2, ...: [`general_piece`]'s values (the same offsets and Horner steps),
/// written as whole chunks of four that spill up to three samples past the piece, which the
/// pieces after it overwrite as the table's chunks do: no scalar tail with its serial Horner
/// chains. Sixteen samples a step over four offset vectors, so one vector's add does not bind
/// the loop.
#[inline(always)]
fn long_piece(
    xs: &[f64],
    ys: &[f64],
    sys: &System,
    i: usize,
    lo: usize,
    hu: usize,
    out: &mut [f64],
) {
    let (a, b, c, d) = horner_coefficients(xs, ys, sys, i);
    let out = &mut out[lo..lo + hu.next_multiple_of(4)];
    let mut t = [[0.0; 4]; 4];
    for (v, tv) in t.iter_mut().enumerate() {
        for (q, tq) in tv.iter_mut().enumerate() {
            *tq = (4 * v + q) as f64;
        }
    }
    let mut wide = out.chunks_exact_mut(16);
    for ch in &mut wide {
        for v in 0..4 {
            for q in 0..4 {
                ch[4 * v + q] = horner(a, b, c, d, t[v][q]);
                t[v][q] += 16.0;
            }
        }
    }
    for (ch, tv) in wide.into_remainder().chunks_exact_mut(4).zip(&t) {
        for q in 0..4 {
            ch[q] = horner(a, b, c, d, tv[q]);
        }
    }
}

/// 2^52: adding it to a non-negative f64 below 2^52 rounds to a whole number (and puts that
/// number in the low mantissa bits).
const ROUND: f64 = 4_503_599_627_370_496.0;

/// Longest piece (samples) written from the weight table.
const TABLE_MAX_H: usize = 16;

/// `WEIGHTS[h][c][s]`: the cubic through values y_i, y_j and second derivatives M_i, M_j at
/// the ends of a piece of length h, at offset s from its start, is
/// `W0 y_i + W1 y_j + W2 M_i + W3 M_j` with u = s/h: W0 = 1-u, W1 = u,
/// W2 = -h^2/6 u(1-u)(2-u), W3 = -h^2/6 u(1-u)(1+u) (offsets past h extrapolate; those samples
/// are overwritten). Row h = 0 is unused.
static WEIGHTS: [[[f64; TABLE_MAX_H]; 4]; TABLE_MAX_H + 1] = weight_table();

const fn weight_table() -> [[[f64; TABLE_MAX_H]; 4]; TABLE_MAX_H + 1] {
    let mut t = [[[0.0; TABLE_MAX_H]; 4]; TABLE_MAX_H + 1];
    let mut h = 1;
    while h <= TABLE_MAX_H {
        let hf = h as f64;
        let mut s = 0;
        while s < TABLE_MAX_H {
            let u = s as f64 / hf;
            let k = -hf * hf / 6.0 * u * (1.0 - u);
            t[h][0][s] = 1.0 - u;
            t[h][1][s] = u;
            t[h][2][s] = k * (2.0 - u);
            t[h][3][s] = k * (1.0 + u);
            s += 1;
        }
        h += 1;
    }
    t
}

/// `out[s] = W0[s] y_i + W1[s] y_j + W2[s] M_i + W3[s] M_j` for the first `W` offsets.
#[inline(always)]
fn weighted<const W: usize>(
    w: &[[f64; TABLE_MAX_H]; 4],
    yi: f64,
    yj: f64,
    mi: f64,
    mj: f64,
    out: &mut [f64],
) {
    let out: &mut [f64; W] = out.try_into().expect("chunk of W samples");
    for s in 0..W {
        out[s] = w[0][s].mul_add(yi, w[1][s].mul_add(yj, w[2][s].mul_add(mi, w[3][s] * mj)));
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
    let out = &mut out[lo..hi];
    // Whole chunks of four with the offsets carried as a vector (two AVX2 registers' worth of
    // independent Horner chains per chunk pair), then the tail.
    let mut t = [base, base + 1.0, base + 2.0, base + 3.0];
    let mut chunks = out.chunks_exact_mut(4);
    for ch in &mut chunks {
        for q in 0..4 {
            ch[q] = horner(a, b, c, d, t[q]);
            t[q] += 4.0;
        }
    }
    for (o, &tq) in chunks.into_remainder().iter_mut().zip(&t) {
        *o = horner(a, b, c, d, tq);
    }
}

/// `a + t (b + t (c + t d))` with fused multiply-adds: one rounding per step, so the value is
/// the same on every CPU (hardware FMA where the sift is dispatched, exact libm `fma` in the
/// portable build), and half the floating-point operations of separate multiply and add.
#[inline(always)]
fn horner(a: f64, b: f64, c: f64, d: f64, t: f64) -> f64 {
    d.mul_add(t, c).mul_add(t, b).mul_add(t, a)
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
            let p = (col..m)
                .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
                .unwrap();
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
        // Whole-sample knots (EMD's: the weight-table path, and with stretch 5 long pieces of
        // 5-35 samples, mostly not whole chunks, among short ones) and fractional ones (Horner
        // only).
        for (m, stretch) in [4usize, 5, 6, 9, 30, 200]
            .into_iter()
            .flat_map(|m| [(m, 1.0), (m, 5.0), (m, 0.73)])
        {
            for _ in 0..20 {
                let (mut xs, ys) = random_knots(&mut rng, m);
                for x in &mut xs {
                    *x *= stretch;
                }
                let n = (xs[m - 1] + 3.0) as usize;
                let mut out = vec![f64::NAN; n];
                eval_spline(&xs, &ys, &mut out, &mut scratch);
                let want = reference(&xs, &ys, n);
                for (j, (a, b)) in out.iter().zip(&want).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-11 * (1.0 + b.abs()),
                        "m={m} j={j}: {a} vs {b}"
                    );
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
        let dirty = System {
            slope: vec![f64::NAN; 9],
            e: vec![3.0; 2],
            g: vec![f64::NAN; 50],
            moments: vec![1.0; 99],
            k: 77,
            whole: true,
            small: true,
            started: true,
            next_piece: 4,
            next_sample: 11,
        };
        let mut scratch = SplineScratch {
            a: dirty.clone(),
            b: dirty,
        };
        eval_spline(&xs, &ys, &mut out, &mut scratch);
        for (j, v) in out.iter().enumerate() {
            assert!((v - f(j as f64)).abs() < 1e-10, "j={j}");
        }
    }

    /// Slow reference for large systems: the moment rows written out, then the textbook Thomas
    /// algorithm, a division per row.
    fn thomas(xs: &[f64], ys: &[f64]) -> Vec<f64> {
        let m = xs.len();
        let k = m - 2;
        let h: Vec<f64> = xs.windows(2).map(|w| w[1] - w[0]).collect();
        let s: Vec<f64> = (0..m - 1).map(|i| (ys[i + 1] - ys[i]) / h[i]).collect();
        let (mut l, mut d, mut u): (Vec<f64>, Vec<f64>, Vec<f64>) = (
            (0..k).map(|r| h[r]).collect(),
            (0..k).map(|r| 2.0 * (h[r] + h[r + 1])).collect(),
            (0..k).map(|r| h[r + 1]).collect(),
        );
        let rhs: Vec<f64> = (0..k).map(|r| 6.0 * (s[r + 1] - s[r])).collect();
        // Not-a-knot: M_0 and M_{m-1} eliminated into the first and last rows.
        d[0] = (h[0] + h[1]) * (h[0] + 2.0 * h[1]) / h[1];
        u[0] = (h[1] - h[0]) * (h[1] + h[0]) / h[1];
        let (hl, hr) = (h[m - 3], h[m - 2]);
        l[k - 1] = (hl - hr) * (hl + hr) / hl;
        d[k - 1] = (hl + hr) * (2.0 * hl + hr) / hl;
        let (mut c, mut z) = (vec![0.0; k], vec![0.0; k]);
        c[0] = u[0] / d[0];
        z[0] = rhs[0] / d[0];
        for r in 1..k {
            let p = d[r] - l[r] * c[r - 1];
            c[r] = u[r] / p;
            z[r] = (rhs[r] - l[r] * z[r - 1]) / p;
        }
        for r in (0..k - 1).rev() {
            z[r] -= c[r] * z[r + 1];
        }
        z
    }

    #[test]
    fn continuant_solve_matches_thomas_on_large_systems() {
        let mut rng = Rng::new(5);
        for (m, stretch) in [
            (4usize, 1.0),
            (5, 1.0),
            (33, 1.0),
            (1000, 1.0),
            (12_345, 1.0),
            (3000, 400.0),
        ] {
            let (mut xs, ys) = random_knots(&mut rng, m);
            // Wide spacings (large pivots, many rescalings) and an extreme spacing ratio, as
            // mirrored end knots make.
            for x in &mut xs {
                *x *= stretch;
            }
            xs[m / 2] = xs[m / 2 - 1] + 0.01 * (xs[m / 2 + 1] - xs[m / 2 - 1]);
            let mut sys = System::default();
            sys.prepare(&xs, &ys);
            let want = thomas(&xs, &ys);
            sys.solve(&xs);
            let scale = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for (i, (a, b)) in sys.moments[1..m - 1].iter().zip(&want).enumerate() {
                assert!((a - b).abs() <= 1e-13 * scale, "m={m} row {i}: {a} vs {b}");
            }
        }
    }

    /// Knots on whole samples as EMD makes them: two mirrored ones before 0, then steps from
    /// `step(rng, last knot)` to 40 samples before `n`, with Gaussian values.
    fn whole_knots(
        rng: &mut Rng,
        n: usize,
        first: [f64; 2],
        step: impl Fn(&mut Rng, f64) -> f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let mut xs = first.to_vec();
        while *xs.last().unwrap() < n as f64 - 40.0 {
            let at = *xs.last().unwrap();
            xs.push(at + step(rng, at));
        }
        let ys: Vec<f64> = xs.iter().map(|_| rng.gaussian()).collect();
        (xs, ys)
    }

    #[test]
    fn evaluation_in_stretches_equals_one_pass() {
        // Whole-sample knots with short (table) and long (Horner) pieces, negative mirror
        // knots and extrapolation past the last knot, as EMD makes them.
        let mut rng = Rng::new(21);
        let n = 3000;
        let step = |rng: &mut Rng, _: f64| {
            if rng.uniform() < 0.8 {
                1.0 + (rng.uniform() * 12.0).floor()
            } else {
                17.0 + (rng.uniform() * 90.0).floor()
            }
        };
        let ((xa, ya), (xb, yb)) = (
            whole_knots(&mut rng, n, [-7.0, -2.0], step),
            whole_knots(&mut rng, n, [-7.0, -2.0], step),
        );
        let (mut wa, mut wb, mut s) = (vec![0.0; n], vec![0.0; n], SplineScratch::default());
        eval_spline_pair((&xa, &ya, &mut wa), (&xb, &yb, &mut wb), &mut s);
        for stretch in [1usize, 7, 64, 1024, 2999] {
            let (mut oa, mut ob) = (vec![f64::NAN; n], vec![f64::NAN; n]);
            let mut ev = s.solve_pair((&xa, &ya), (&xb, &yb));
            let mut t = 0;
            while t < n {
                t = (t + stretch).min(n);
                ev.until(t, &mut oa, &mut ob);
                assert!(
                    oa[..t]
                        .iter()
                        .zip(&wa)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "stretch {stretch}: upper below {t}"
                );
                assert!(
                    ob[..t]
                        .iter()
                        .zip(&wb)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "stretch {stretch}: lower below {t}"
                );
            }
        }
    }

    #[test]
    fn long_runs_evaluated_by_the_caller_and_skipped_equal_one_pass() {
        // Mixed pieces, then a stretch of long ones only (as a late EMD mode has), then mixed.
        let mut rng = Rng::new(5);
        let n = 8192;
        let step = |rng: &mut Rng, at: f64| {
            let long_only = (2000.0..6000.0).contains(&at);
            if !long_only && rng.uniform() < 0.5 {
                1.0 + (rng.uniform() * 15.0).floor()
            } else {
                17.0 + (rng.uniform() * 200.0).floor()
            }
        };
        let ((xa, ya), (xb, yb)) = (
            whole_knots(&mut rng, n, [-9.0, -3.0], step),
            whole_knots(&mut rng, n, [-9.0, -3.0], step),
        );
        let (mut wa, mut wb, mut s) = (vec![0.0; n], vec![0.0; n], SplineScratch::default());
        eval_spline_pair((&xa, &ya, &mut wa), (&xb, &yb, &mut wb), &mut s);
        let (mut oa, mut ob) = (vec![f64::NAN; n], vec![f64::NAN; n]);
        let mut ev = s.solve_pair((&xa, &ya), (&xb, &yb));
        let (mut fused, mut written) = (0, 0);
        for t in (0..n).step_by(1024) {
            let end = t + 1024;
            match ev.long_run(t, end) {
                Some(at) => {
                    fused += 1;
                    for (second, i0, want) in [(false, at.0, &wa), (true, at.1, &wb)] {
                        let mut i = i0;
                        for (j, w) in want.iter().enumerate().take(end).skip(t) {
                            while j >= ev.piece(second, i).end {
                                i += 1;
                            }
                            let p = ev.piece(second, i);
                            assert!(
                                p.x0 <= j as f64 && p.end - p.x0 as usize > TABLE_MAX_H,
                                "tile {t}: a short piece in a long run"
                            );
                            let [a, b, c, d] = p.coef;
                            let u = j as f64 - p.x0;
                            let v = d.mul_add(u, c).mul_add(u, b).mul_add(u, a);
                            assert_eq!(v.to_bits(), w.to_bits(), "tile {t}, sample {j}");
                        }
                    }
                    ev.skip(end);
                }
                None => {
                    written += 1;
                    ev.until(end, &mut oa, &mut ob);
                    assert!(
                        oa[t..end]
                            .iter()
                            .zip(&wa[t..end])
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "upper, tile {t}"
                    );
                    assert!(
                        ob[t..end]
                            .iter()
                            .zip(&wb[t..end])
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "lower, tile {t}"
                    );
                }
            }
        }
        // Tiles 2-4 lie in the long stretch; the first (general first piece) and the mixed
        // ones are written.
        assert!(
            fused >= 3 && written >= 3,
            "{fused} fused, {written} written"
        );
    }

    #[test]
    fn pair_equals_two_singles() {
        let mut rng = Rng::new(11);
        let mut s = SplineScratch::default();
        for (ma, mb) in [(4, 4), (4, 9), (57, 55), (300, 301), (3, 20), (2, 2)] {
            let (xa, ya) = random_knots(&mut rng, ma);
            let (xb, yb) = random_knots(&mut rng, mb);
            let n = 60;
            let (mut oa, mut ob, mut ra, mut rb) =
                (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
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
        eval_spline(
            &[0.0, 2.0, 5.0],
            &[p(0.0), p(2.0), p(5.0)],
            &mut out,
            &mut s,
        );
        for (j, v) in out.iter().enumerate() {
            assert!((v - p(j as f64)).abs() < 1e-12);
        }
    }
}
