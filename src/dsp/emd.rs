//! Empirical mode decomposition: sifting with selectable stop rules, and the plain EMD loop.
//!
//! A sift subtracts the mean of the upper and lower cubic-spline envelopes (extrema mirrored at
//! both ends, `nbsym` = 2 as in Rilling's `emd.m`). The stop rule decides when the proto-IMF is
//! an IMF; it sets the cost of every decomposition far more than anything else, so every result
//! carries how many sifts and envelopes it took. Within a sift the envelopes, the rule's pass
//! and the next proto-IMF's extrema scan run together over L1-sized tiles.

use std::fmt;
use std::str::FromStr;

use super::extrema::{
    envelope_knots, find_extrema, find_extrema_with, is_monotonic, EnvelopeKnots, Extrema,
    IncrementalScan,
};
use super::spline::{PairEval, SplineScratch};

/// When to stop sifting one IMF. Every rule is also capped by a maximum number of sifts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopRule {
    /// Rilling, Flandrin and Goncalves (2003): with `sigma = |mean envelope| / amplitude`,
    /// stop when `sigma < theta1` on all but a fraction `alpha` of samples and `sigma < theta2`
    /// everywhere. Defaults (0.05, 0.5, 0.05) as in the reference CEEMDAN code.
    Rilling {
        theta1: f64,
        theta2: f64,
        alpha: f64,
    },
    /// S-number (Huang 2003, libeemd): stop once the numbers of extrema and zero crossings
    /// differ by at most one and have stayed the same for `s` consecutive sifts.
    SNumber(u32),
    /// Cauchy-type SD as in the `emd` package: stop when
    /// `sum(mean^2) / sum(h_new^2) < threshold` after a sift.
    Sd(f64),
    /// Exactly this many sifts per IMF.
    Fixed(u32),
}

impl StopRule {
    /// The default Rilling thresholds (0.05, 0.5, 0.05).
    pub const RILLING: StopRule = StopRule::Rilling {
        theta1: 0.05,
        theta2: 0.5,
        alpha: 0.05,
    };
}

impl Default for StopRule {
    fn default() -> Self {
        StopRule::RILLING
    }
}

impl fmt::Display for StopRule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            _ if *self == StopRule::RILLING => write!(f, "rilling"),
            StopRule::Rilling {
                theta1,
                theta2,
                alpha,
            } => write!(f, "rilling:{theta1},{theta2},{alpha}"),
            StopRule::SNumber(s) => write!(f, "snumber:{s}"),
            StopRule::Sd(t) => write!(f, "sd:{t}"),
            StopRule::Fixed(n) => write!(f, "fixed:{n}"),
        }
    }
}

impl FromStr for StopRule {
    type Err = String;
    /// `rilling`, `rilling:T1,T2,ALPHA`, `snumber:S`, `sd:T`, `fixed:N`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, arg) = s.split_once(':').map_or((s, None), |(a, b)| (a, Some(b)));
        let bad = |why: &str| {
            format!("stop rule '{s}': {why} (use rilling, rilling:T1,T2,ALPHA, snumber:S, sd:T or fixed:N)")
        };
        let num = |a: Option<&str>| -> Result<f64, String> {
            a.ok_or_else(|| bad("missing value"))?
                .trim()
                .parse::<f64>()
                .map_err(|_| bad("not a number"))
        };
        let rule = match name.trim() {
            "rilling" => match arg {
                None => StopRule::RILLING,
                Some(a) => {
                    let v: Vec<&str> = a.split(',').collect();
                    if v.len() != 3 {
                        return Err(bad("rilling takes three thresholds"));
                    }
                    StopRule::Rilling {
                        theta1: num(Some(v[0]))?,
                        theta2: num(Some(v[1]))?,
                        alpha: num(Some(v[2]))?,
                    }
                }
            },
            "snumber" => StopRule::SNumber(
                arg.unwrap_or("4")
                    .trim()
                    .parse()
                    .map_err(|_| bad("S must be a whole number"))?,
            ),
            "sd" => StopRule::Sd(num(arg.or(Some("0.1")))?),
            "fixed" => StopRule::Fixed(
                arg.ok_or_else(|| bad("missing count"))?
                    .trim()
                    .parse()
                    .map_err(|_| bad("count must be a whole number"))?,
            ),
            _ => return Err(bad("unknown rule")),
        };
        rule.validate().map_err(|e| bad(&e))?;
        Ok(rule)
    }
}

impl StopRule {
    /// Check the rule's parameters; the message names the offending value.
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            StopRule::Rilling {
                theta1,
                theta2,
                alpha,
            } if !(theta1 > 0.0 && theta2 >= theta1 && (0.0..1.0).contains(&alpha)) => {
                return Err(format!(
                    "need 0 < theta1 <= theta2 and 0 <= alpha < 1, got {theta1}, {theta2}, {alpha}"
                ));
            }
            StopRule::SNumber(0) => return Err("S must be >= 1, got 0".into()),
            StopRule::Sd(t) if !(t > 0.0 && t.is_finite()) => {
                return Err(format!("SD threshold must be > 0, got {t}"))
            }
            StopRule::Fixed(0) => return Err("fixed count must be >= 1, got 0".into()),
            _ => {}
        }
        Ok(())
    }
}

/// Sifting parameters shared by EMD and the CEEMDAN family.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiftConfig {
    pub stop: StopRule,
    /// Upper bound on sifts per IMF whatever the rule (default 50).
    pub max_sifts: u32,
    /// Extrema mirrored at each end (default 2).
    pub nbsym: usize,
}

impl Default for SiftConfig {
    fn default() -> Self {
        SiftConfig {
            stop: StopRule::default(),
            max_sifts: 50,
            nbsym: 2,
        }
    }
}

/// What one sifting run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SiftReport {
    /// Mean envelopes subtracted.
    pub sifts: u32,
    /// Spline envelopes evaluated (two per mean envelope computed).
    pub envelopes: u32,
    /// The stop rule was met (false: stopped by `max_sifts` or by running out of extrema).
    pub converged: bool,
}

/// Per-thread buffers for sifting; contents on entry never matter.
#[derive(Debug, Default, Clone)]
pub struct SiftScratch {
    ext: Extrema,
    knots: EnvelopeKnots,
    spline: SplineScratch,
    upper: Vec<f64>,
    lower: Vec<f64>,
}

impl SiftScratch {
    /// Scratch sized for signals of `n` samples.
    pub fn new(n: usize) -> Self {
        SiftScratch {
            upper: vec![0.0; n],
            lower: vec![0.0; n],
            ..Default::default()
        }
    }
}

/// True when `x` can yield an IMF: at least one maximum and one minimum and three extrema.
pub fn can_sift(x: &[f64], scratch: &mut SiftScratch) -> bool {
    find_extrema(x, &mut scratch.ext);
    let e = &scratch.ext;
    !e.max_idx.is_empty() && !e.min_idx.is_empty() && e.count() >= 3
}

/// Sift `h` into its first IMF. The sift trades buffers with the scratch, so `h` may come back
/// holding another allocation of the same length.
///
/// If `h` has too few extrema for envelopes it is left unchanged with `sifts == 0`.
///
/// On x86-64 with AVX2 and FMA this runs a copy of the same code compiled for them (chosen at
/// run time, as RustFFT does; see [`SiftBuild`]). The kernels' multiply-adds are written as
/// `mul_add`, which is exactly rounded everywhere (hardware FMA here, libm's `fma` in the
/// portable build), so every value sees the same operations and roundings and the result is
/// bit-identical to the portable build.
pub fn sift(h: &mut Vec<f64>, cfg: &SiftConfig, scratch: &mut SiftScratch) -> SiftReport {
    sift_built(SiftBuild::best(), h, cfg, scratch)
}

/// The builds of the sift: one source compiled for three instruction sets. Every value sees
/// the same IEEE operations in each (no reassociation, `mul_add` exactly rounded), so all
/// three give the same bits; they differ in vector width only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SiftBuild {
    Portable,
    Avx2,
    Avx512,
}

impl SiftBuild {
    /// The build [`sift`] runs: AVX2 where the CPU has it. The AVX-512 build is kept for
    /// `bench sift`, which measured it at 0.87-1.03 of the AVX2 build's time on this project's
    /// Zen 5 host, the SD rule within 3 % either way (docs/benchmarks.md): not worth a third
    /// code path in the daemon.
    pub fn best() -> Self {
        if SiftBuild::Avx2.runs() {
            SiftBuild::Avx2
        } else {
            SiftBuild::Portable
        }
    }

    /// The builds this CPU runs, narrowest first.
    pub fn available() -> Vec<Self> {
        [SiftBuild::Portable, SiftBuild::Avx2, SiftBuild::Avx512]
            .into_iter()
            .filter(|b| b.runs())
            .collect()
    }

    /// This CPU has the build's features (the detection is cached by std).
    pub fn runs(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            let avx2 = has!("avx2") && has!("fma");
            match self {
                SiftBuild::Portable => true,
                SiftBuild::Avx2 => avx2,
                SiftBuild::Avx512 => {
                    avx2 && has!("avx512f")
                        && has!("avx512dq")
                        && has!("avx512bw")
                        && has!("avx512vl")
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == SiftBuild::Portable
        }
    }
}

/// [`sift`] with a given build (benchmarks and tests compare them); a build the CPU does not
/// run falls back to the portable one.
pub fn sift_built(
    build: SiftBuild,
    h: &mut Vec<f64>,
    cfg: &SiftConfig,
    scratch: &mut SiftScratch,
) -> SiftReport {
    #[cfg(target_arch = "x86_64")]
    if build != SiftBuild::Portable && build.runs() {
        // SAFETY: the CPU supports the build's features, checked just above.
        return unsafe {
            match build {
                SiftBuild::Avx512 => sift_avx512(h, cfg, scratch),
                _ => sift_avx2(h, cfg, scratch),
            }
        };
    }
    let _ = build;
    sift_portable(h, cfg, scratch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sift_avx2(h: &mut Vec<f64>, cfg: &SiftConfig, scratch: &mut SiftScratch) -> SiftReport {
    sift_loop::<true>(h, cfg, scratch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512dq,avx512bw,avx512vl")]
unsafe fn sift_avx512(h: &mut Vec<f64>, cfg: &SiftConfig, scratch: &mut SiftScratch) -> SiftReport {
    sift_loop::<true>(h, cfg, scratch)
}

/// The sift compiled for the baseline target only.
pub fn sift_portable(h: &mut Vec<f64>, cfg: &SiftConfig, scratch: &mut SiftScratch) -> SiftReport {
    sift_loop::<false>(h, cfg, scratch)
}

/// The sift itself. A pass writes the next proto-IMF beside the current one and the buffers
/// trade places, so the caller's buffer may come back as one of the scratch's (all are its
/// length).
#[inline(always)]
fn sift_loop<const AVX: bool>(
    cur: &mut Vec<f64>,
    cfg: &SiftConfig,
    scratch: &mut SiftScratch,
) -> SiftReport {
    let n = cur.len();
    scratch.upper.resize(n, 0.0);
    scratch.lower.resize(n, 0.0);
    let mut rep = SiftReport::default();
    // S-number state: previous (extrema, zero crossings) and the run of sifts meeting the rule.
    let mut prev_counts = (usize::MAX, usize::MAX);
    let mut s_run = 0u32;
    // The extrema of each next proto-IMF come from its tiled pass; the first are found here.
    // Only the S-number rule reads the zero crossings.
    let zc = matches!(cfg.stop, StopRule::SNumber(_));
    find_extrema_with(cur, &mut scratch.ext, zc);
    loop {
        if let StopRule::SNumber(s) = cfg.stop {
            if rep.sifts > 0 {
                let counts = (scratch.ext.count(), scratch.ext.zero_crossings);
                let imf_like = counts.0.abs_diff(counts.1) <= 1;
                // libeemd's rule: S consecutive sifts with unchanged, IMF-like counts.
                s_run = if imf_like && counts == prev_counts {
                    s_run + 1
                } else {
                    0
                };
                prev_counts = counts;
                if s_run >= s {
                    rep.converged = true;
                    return rep;
                }
            } else {
                prev_counts = (scratch.ext.count(), scratch.ext.zero_crossings);
            }
        }
        if rep.sifts >= cfg.max_sifts {
            return rep;
        }
        if !envelope_knots(cur, &scratch.ext, cfg.nbsym, &mut scratch.knots) {
            return rep;
        }
        rep.envelopes += 2;
        // One pass in cache-sized tiles: each tile's envelopes are written, then the rule's
        // statistics of the current proto-IMF and the next one (over the lower envelope) are
        // taken while the tile is still in L1.
        match cfg.stop {
            StopRule::Rilling {
                theta1,
                theta2,
                alpha,
            } => {
                // The rule is judged on the current proto-IMF; it is the IMF if the rule holds.
                let r = tiled::<_, true, AVX>(
                    cur,
                    scratch,
                    Rilling {
                        theta1,
                        theta2,
                        over1: 0,
                        over2: 0,
                    },
                    false,
                );
                if (r.over1 as f64) <= alpha * n as f64 && r.over2 == 0 {
                    rep.converged = true;
                    return rep;
                }
                rep.sifts += 1;
            }
            StopRule::Sd(threshold) => {
                // About half of these sifts end their mode's sifting, and nobody reads the
                // extrema of their result: the next proto-IMF is scanned (from L2) only when
                // the sifting goes on.
                let (num, den) =
                    tiled::<_, false, AVX>(cur, scratch, Sd::<AVX>::new(), false).sums();
                rep.sifts += 1;
                if num < threshold * den {
                    std::mem::swap(cur, &mut scratch.lower);
                    rep.converged = true;
                    return rep;
                }
                find_extrema_with(&scratch.lower, &mut scratch.ext, false);
            }
            StopRule::Fixed(count) => {
                tiled::<_, true, AVX>(cur, scratch, Mean, false);
                rep.sifts += 1;
                if rep.sifts >= count {
                    std::mem::swap(cur, &mut scratch.lower);
                    rep.converged = true;
                    return rep;
                }
            }
            StopRule::SNumber(_) => {
                tiled::<_, true, AVX>(cur, scratch, Mean, true);
                rep.sifts += 1;
            }
        }
        std::mem::swap(cur, &mut scratch.lower);
    }
}

/// Samples per tile of the envelope and rule pass: the tile's proto-IMF and two envelopes
/// (12 KiB) stay in L1 beside the knots and moments they are written from. This project's hosts
/// have had 32 and 48 KiB L1 data caches; on a 32 KiB one, 1024 (24 KiB) took 1.03-1.06x the
/// time and 256 1.02x.
const TILE: usize = 512;

/// Write both envelopes of the knots in `scratch` and run `pass` over `cur` a tile at a time;
/// the next proto-IMF goes over the lower envelope, and with `SCAN` its extrema (and its zero
/// crossings if `zero_crossings`) are found into `scratch.ext` tile by tile, while it is in
/// cache (without, `scratch.ext` is stale). Returns the pass with its statistics.
#[inline(always)]
fn tiled<P: TilePass, const SCAN: bool, const AVX: bool>(
    cur: &[f64],
    scratch: &mut SiftScratch,
    mut pass: P,
    zero_crossings: bool,
) -> P {
    let n = cur.len();
    let SiftScratch {
        ext,
        knots: k,
        spline,
        upper,
        lower,
    } = scratch;
    let (up, lo) = (&mut upper[..n], &mut lower[..n]);
    let mut ev = spline.solve_pair((&k.max_t, &k.max_v), (&k.min_t, &k.min_v));
    let mut scan = if SCAN {
        Some(IncrementalScan::start(n, ext, zero_crossings))
    } else {
        None
    };
    // Only the AVX builds fuse (the portable build stays the reference), and only with
    // AVX-512: see `fused_avx512`.
    #[cfg(target_arch = "x86_64")]
    let fuse = AVX && super::extrema::avx512_scan();
    #[cfg(not(target_arch = "x86_64"))]
    let fuse = false;
    ev.dispatched(AVX);
    let mut t = 0;
    while t < n {
        let end = (t + TILE).min(n);
        // Where both envelopes have only long pieces over the tile, the pass takes their
        // values in registers: no envelope stores, no reloads.
        match if fuse && end - t == TILE {
            ev.long_run(t, end)
        } else {
            None
        } {
            Some(at) => {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `fuse` holds only in the AVX builds (which `sift_built` runs after
                // checking for AVX2 and FMA) on a CPU with AVX-512F.
                unsafe {
                    pass.fused(cur, lo, t, end, &ev, at)
                };
                ev.skip(end);
            }
            None => {
                ev.until(end, up, lo);
                pass.tile(&cur[t..end], &up[t..end], &mut lo[t..end]);
            }
        }
        if let Some(scan) = scan.as_mut() {
            scan.advance(lo, end);
        }
        t = end;
    }
    if let Some(scan) = scan {
        scan.finish(lo);
    }
    pass
}

/// One stop rule's pass over a tile: `next = h - (up + lo) / 2`, with `lo` read from and
/// overwritten by `next`, and the rule's running statistics. A trait, not a closure:
/// closures do not inherit the dispatched sift's target features.
trait TilePass {
    fn tile(&mut self, h: &[f64], up: &[f64], next: &mut [f64]);

    /// The same pass over the whole tile `t..end` (multiples of 8) of the full-length `h`
    /// and `next`, with both envelopes evaluated in registers from the pieces of a
    /// [`PairEval::long_run`] starting at `at` ([`fused_avx512`]).
    ///
    /// # Safety
    /// The CPU must support AVX2, FMA and AVX-512F.
    #[cfg(target_arch = "x86_64")]
    unsafe fn fused(
        &mut self,
        h: &[f64],
        next: &mut [f64],
        t: usize,
        end: usize,
        ev: &PairEval,
        at: (usize, usize),
    );
}

/// One pass's operations on a chunk of 8 samples in AVX-512 (`h`, the two envelopes), giving
/// the next proto-IMF: [`TilePass::tile`]'s per-sample operations, lane for lane.
#[cfg(target_arch = "x86_64")]
trait Chunk512 {
    /// # Safety
    /// The CPU must support AVX-512F.
    unsafe fn step(
        &mut self,
        h: std::arch::x86_64::__m512d,
        u: std::arch::x86_64::__m512d,
        l: std::arch::x86_64::__m512d,
    ) -> std::arch::x86_64::__m512d;
}

/// The plain mean in AVX-512.
#[cfg(target_arch = "x86_64")]
struct Mean512;

#[cfg(target_arch = "x86_64")]
impl Chunk512 for Mean512 {
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn step(
        &mut self,
        h: std::arch::x86_64::__m512d,
        u: std::arch::x86_64::__m512d,
        l: std::arch::x86_64::__m512d,
    ) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        _mm512_sub_pd(h, _mm512_mul_pd(_mm512_set1_pd(0.5), _mm512_add_pd(u, l)))
    }
}

/// The subtraction alone (fixed count and S-number rules).
struct Mean;

impl TilePass for Mean {
    #[inline(always)]
    fn tile(&mut self, h: &[f64], up: &[f64], next: &mut [f64]) {
        for ((v, &x), &u) in next.iter_mut().zip(h).zip(up) {
            *v = x - 0.5 * (u + *v);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn fused(
        &mut self,
        h: &[f64],
        next: &mut [f64],
        t: usize,
        end: usize,
        ev: &PairEval,
        at: (usize, usize),
    ) {
        // SAFETY: the caller's contract (AVX2, FMA, AVX-512F).
        unsafe { fused_avx512(&mut Mean512, h, next, t, end, ev, at) }
    }
}

/// The Rilling rule's statistics of `h`: the number of samples with |mean| > theta1 *
/// amplitude and whether any has |mean| > theta2 * amplitude (amplitude `|up - lo| / 2`).
/// Compared without dividing: a zero amplitude with a non-zero mean counts as exceeding, 0/0
/// (NaN) as not, as in the peers. Integer reductions, so the pass vectorises.
struct Rilling {
    theta1: f64,
    theta2: f64,
    over1: u64,
    over2: u64,
}

impl TilePass for Rilling {
    #[inline(always)]
    fn tile(&mut self, h: &[f64], up: &[f64], next: &mut [f64]) {
        let (mut c1, mut c2) = (0u64, 0u64);
        for ((v, &x), &u) in next.iter_mut().zip(h).zip(up) {
            let mean = 0.5 * (u + *v);
            let am = mean.abs();
            let amp = 0.5 * (u - *v).abs();
            c1 += (am > self.theta1 * amp) as u64;
            c2 |= (am > self.theta2 * amp) as u64;
            *v = x - mean;
        }
        self.over1 += c1;
        self.over2 |= c2;
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn fused(
        &mut self,
        h: &[f64],
        next: &mut [f64],
        t: usize,
        end: usize,
        ev: &PairEval,
        at: (usize, usize),
    ) {
        let mut r = Rilling512 {
            theta1: self.theta1,
            theta2: self.theta2,
            over1: 0,
            over2: 0,
        };
        // SAFETY: the caller's contract (AVX2, FMA, AVX-512F).
        unsafe { fused_avx512(&mut r, h, next, t, end, ev, at) };
        self.over1 += r.over1;
        self.over2 |= r.over2;
    }
}

/// The Rilling statistics in AVX-512: the counts from the comparison masks.
#[cfg(target_arch = "x86_64")]
struct Rilling512 {
    theta1: f64,
    theta2: f64,
    over1: u64,
    over2: u64,
}

#[cfg(target_arch = "x86_64")]
impl Chunk512 for Rilling512 {
    #[target_feature(enable = "avx512f,popcnt")]
    #[inline]
    unsafe fn step(
        &mut self,
        h: std::arch::x86_64::__m512d,
        u: std::arch::x86_64::__m512d,
        l: std::arch::x86_64::__m512d,
    ) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        let half = _mm512_set1_pd(0.5);
        let mean = _mm512_mul_pd(half, _mm512_add_pd(u, l));
        let am = _mm512_abs_pd(mean);
        let amp = _mm512_mul_pd(half, _mm512_abs_pd(_mm512_sub_pd(u, l)));
        // Ordered comparisons: false for NaN, as `>` is.
        self.over1 +=
            _mm512_cmp_pd_mask::<_CMP_GT_OQ>(am, _mm512_mul_pd(_mm512_set1_pd(self.theta1), amp))
                .count_ones() as u64;
        self.over2 |=
            _mm512_cmp_pd_mask::<_CMP_GT_OQ>(am, _mm512_mul_pd(_mm512_set1_pd(self.theta2), amp))
                as u64;
        _mm512_sub_pd(h, mean)
    }
}

/// Independent partial sums of the SD rule: one add chain per lane, so the pass is bound by
/// throughput, not by the add's latency (one chain cost about 3 cycles a sample, a third of
/// a dense sift). Two AVX2 vectors a sum: sixteen lanes spilled to the stack. Lane `j` takes the samples `i` with `i % SD_LANES == j` (tiles start at
/// multiples of `TILE`), and the lanes are combined in a fixed order, so the sums depend on
/// the signal alone: the same with any thread count and in the portable build.
const SD_LANES: usize = 8;
const _: () = assert!(TILE.is_multiple_of(SD_LANES));

/// The SD rule's sums: squared mean envelope and squared next proto-IMF, per lane.
struct Sd<const AVX: bool> {
    num: [f64; SD_LANES],
    den: [f64; SD_LANES],
}

impl<const AVX: bool> Sd<AVX> {
    fn new() -> Self {
        Sd {
            num: [0.0; SD_LANES],
            den: [0.0; SD_LANES],
        }
    }

    /// The lanes' sums, combined pairwise in a fixed order.
    fn sums(&self) -> (f64, f64) {
        (pairwise(self.num), pairwise(self.den))
    }
}

/// `v[0] + ... + v[SD_LANES - 1]` as a balanced tree.
#[inline(always)]
fn pairwise(mut v: [f64; SD_LANES]) -> f64 {
    let mut w = SD_LANES;
    while w > 1 {
        w /= 2;
        for j in 0..w {
            v[j] += v[j + w];
        }
    }
    v[0]
}

impl<const AVX: bool> TilePass for Sd<AVX> {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn fused(
        &mut self,
        h: &[f64],
        next: &mut [f64],
        t: usize,
        end: usize,
        ev: &PairEval,
        at: (usize, usize),
    ) {
        // SAFETY: the caller's contract (AVX2, FMA, AVX-512F).
        unsafe { sd_fused_avx512(&mut self.num, &mut self.den, h, next, t, end, ev, at) }
    }

    #[inline(always)]
    fn tile(&mut self, h: &[f64], up: &[f64], next: &mut [f64]) {
        let (mut num, mut den) = (self.num, self.den);
        // Whole chunks of SD_LANES; written per sample in Rust, the compiler pairs each lane's
        // two sums in one register and goes scalar, so the AVX builds say it in vectors.
        #[allow(unused_mut)]
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if AVX {
            // SAFETY: `AVX` is true only where the CPU has AVX2: in the AVX builds, which
            // `sift_built` runs only after checking, and in the unit test, which checks too.
            done = unsafe { sd_chunks_avx(&mut num, &mut den, h, up, next) };
        }
        let mut nc = next[done..].chunks_exact_mut(SD_LANES);
        let mut hc = h[done..].chunks_exact(SD_LANES);
        let mut uc = up[done..].chunks_exact(SD_LANES);
        for ((v, x), u) in (&mut nc).zip(&mut hc).zip(&mut uc) {
            for j in 0..SD_LANES {
                let mean = 0.5 * (u[j] + v[j]);
                v[j] = x[j] - mean;
                num[j] += mean * mean;
                den[j] += v[j] * v[j];
            }
        }
        // The tail of the signal's last tile, lane by lane from lane 0.
        for (j, ((v, &x), &u)) in nc
            .into_remainder()
            .iter_mut()
            .zip(hc.remainder())
            .zip(uc.remainder())
            .enumerate()
        {
            let mean = 0.5 * (u + *v);
            *v = x - mean;
            num[j] += mean * mean;
            den[j] += *v * *v;
        }
        (self.num, self.den) = (num, den);
    }
}

/// [`fused_avx512`] for the SD rule, its sums loaded and stored in AVX-512 code (lane j of
/// each sum in element j, as in `sd_chunks_avx`): the sift's AVX2 code cannot inline the
/// AVX-512 loads and stores, and called them out of line.
///
/// # Safety
/// The CPU must support AVX2, FMA and AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,popcnt")]
#[allow(clippy::too_many_arguments)]
unsafe fn sd_fused_avx512(
    num: &mut [f64; SD_LANES],
    den: &mut [f64; SD_LANES],
    h: &[f64],
    next: &mut [f64],
    t: usize,
    end: usize,
    ev: &PairEval,
    at: (usize, usize),
) {
    use std::arch::x86_64::*;
    // SAFETY: `num` and `den` hold 8 f64; the caller's contract for the rest.
    unsafe {
        let mut sd = Sd512 {
            num: _mm512_loadu_pd(num.as_ptr()),
            den: _mm512_loadu_pd(den.as_ptr()),
        };
        fused_avx512(&mut sd, h, next, t, end, ev, at);
        _mm512_storeu_pd(num.as_mut_ptr(), sd.num);
        _mm512_storeu_pd(den.as_mut_ptr(), sd.den);
    }
}

/// The SD sums in AVX-512: lane j of each in element j.
#[cfg(target_arch = "x86_64")]
struct Sd512 {
    num: std::arch::x86_64::__m512d,
    den: std::arch::x86_64::__m512d,
}

#[cfg(target_arch = "x86_64")]
impl Chunk512 for Sd512 {
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn step(
        &mut self,
        h: std::arch::x86_64::__m512d,
        u: std::arch::x86_64::__m512d,
        l: std::arch::x86_64::__m512d,
    ) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        // Multiply and add apart, as in the portable lanes.
        let m = _mm512_mul_pd(_mm512_set1_pd(0.5), _mm512_add_pd(u, l));
        let v = _mm512_sub_pd(h, m);
        self.num = _mm512_add_pd(self.num, _mm512_mul_pd(m, m));
        self.den = _mm512_add_pd(self.den, _mm512_mul_pd(v, v));
        v
    }
}

/// A pass over the tile `t..end` of the full-length `h` and `next`, the envelopes' values
/// computed in registers by the spline's own operations (its Horner steps on the same
/// whole-number offsets) instead of written to their buffers and read back: the same bits as
/// the envelope writes and [`TilePass::tile`]. In AVX-512 a chunk of 8 samples is one vector,
/// so both envelopes' coefficients and offsets and the pass's state stay in the 32 registers,
/// and a piece's end is crossed without leaving them (the next piece's coefficients computed
/// in place, the chunk's lanes blended by a mask). In AVX2 (16 registers) the same loop
/// spilled and ran slower than the envelope writes it replaces, so it is AVX-512 only.
///
/// # Safety
/// The CPU must support AVX-512F (and AVX2 and FMA).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,popcnt")]
#[inline]
unsafe fn fused_avx512<S: Chunk512>(
    pass: &mut S,
    h: &[f64],
    next: &mut [f64],
    t: usize,
    end: usize,
    ev: &PairEval,
    at: (usize, usize),
) {
    use std::arch::x86_64::*;
    assert!(
        t.is_multiple_of(8) && (end - t).is_multiple_of(8) && end <= h.len() && end <= next.len()
    );
    let len = end - t;
    let (h, next) = (&h[t..end], &mut next[t..end]);
    let (vp, hp) = (next.as_mut_ptr(), h.as_ptr());
    let iota = _mm512_setr_pd(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
    let eight = _mm512_set1_pd(8.0);
    // One envelope's walk: piece index, its end, coefficients and the chunk's offsets.
    macro_rules! load {
        ($second:expr, $i:expr, $j:expr) => {{
            let p = ev.piece($second, $i);
            let [a, b, c, d] = p.coef;
            // Whole numbers: j - x0 and the lane offsets are exact, as in the spline's loops.
            (
                $i,
                p.end,
                [
                    _mm512_set1_pd(a),
                    _mm512_set1_pd(b),
                    _mm512_set1_pd(c),
                    _mm512_set1_pd(d),
                ],
                _mm512_add_pd(_mm512_set1_pd($j as f64 - p.x0), iota),
            )
        }};
    }
    macro_rules! horner {
        ($c:expr, $t:expr) => {{
            let ([a, b, c, d], t) = ($c, $t);
            _mm512_fmadd_pd(_mm512_fmadd_pd(_mm512_fmadd_pd(d, t, c), t, b), t, a)
        }};
    }
    // The envelope at the chunk j..j+8; a chunk reaching past the piece takes those lanes
    // from the next piece (long pieces: at most one end a chunk).
    macro_rules! chunk {
        ($w:ident, $second:expr, $j:expr) => {{
            let j = $j;
            let mut v = horner!($w.2, $w.3);
            if j + 8 > $w.1 {
                let cut = _mm512_set1_pd(($w.1 - j.min($w.1)) as f64);
                $w = load!($second, $w.0 + 1, j);
                let x = horner!($w.2, $w.3);
                v = _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_GE_OQ>(iota, cut), v, x);
            }
            $w.3 = _mm512_add_pd($w.3, eight);
            v
        }};
    }
    let mut up = load!(false, at.0, t);
    let mut lo = load!(true, at.1, t);
    let mut i = 0;
    while i < len {
        let u = chunk!(up, false, t + i);
        let l = chunk!(lo, true, t + i);
        // SAFETY: 8 f64 at offset i with i + 8 <= len, inside the two slices cut above; the
        // caller's contract for the pass's step.
        unsafe {
            let v = pass.step(_mm512_loadu_pd(hp.add(i)), u, l);
            _mm512_storeu_pd(vp.add(i), v);
        }
        i += 8;
    }
}

/// The SD pass of [`Sd::tile`] over the tile's whole chunks of [`SD_LANES`], with lane `j` of
/// the sums in element `j` of two vectors each and every lane seeing the portable loop's
/// operations (multiply and add apart, no FMA), so the sums are the same to the bit. Returns
/// the samples done.
///
/// # Safety
/// The CPU must support AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn sd_chunks_avx(
    num: &mut [f64; SD_LANES],
    den: &mut [f64; SD_LANES],
    h: &[f64],
    up: &[f64],
    next: &mut [f64],
) -> usize {
    use std::arch::x86_64::*;
    const _: () = assert!(SD_LANES == 8);
    let len = next.len().min(h.len()).min(up.len()) / SD_LANES * SD_LANES;
    let (next, h, up) = (&mut next[..len], &h[..len], &up[..len]);
    // SAFETY: every load and store below is of 4 f64 at offsets i and i + 4 with
    // i + 8 <= len, inside the three slices cut to `len` above; unaligned access is allowed.
    unsafe {
        let half = _mm256_set1_pd(0.5);
        let (mut n0, mut n1) = (
            _mm256_loadu_pd(num.as_ptr()),
            _mm256_loadu_pd(num.as_ptr().add(4)),
        );
        let (mut d0, mut d1) = (
            _mm256_loadu_pd(den.as_ptr()),
            _mm256_loadu_pd(den.as_ptr().add(4)),
        );
        let (vp, hp, up) = (next.as_mut_ptr(), h.as_ptr(), up.as_ptr());
        let mut i = 0;
        while i < len {
            let m0 = _mm256_mul_pd(
                half,
                _mm256_add_pd(_mm256_loadu_pd(up.add(i)), _mm256_loadu_pd(vp.add(i))),
            );
            let m1 = _mm256_mul_pd(
                half,
                _mm256_add_pd(
                    _mm256_loadu_pd(up.add(i + 4)),
                    _mm256_loadu_pd(vp.add(i + 4)),
                ),
            );
            let v0 = _mm256_sub_pd(_mm256_loadu_pd(hp.add(i)), m0);
            let v1 = _mm256_sub_pd(_mm256_loadu_pd(hp.add(i + 4)), m1);
            _mm256_storeu_pd(vp.add(i), v0);
            _mm256_storeu_pd(vp.add(i + 4), v1);
            n0 = _mm256_add_pd(n0, _mm256_mul_pd(m0, m0));
            n1 = _mm256_add_pd(n1, _mm256_mul_pd(m1, m1));
            d0 = _mm256_add_pd(d0, _mm256_mul_pd(v0, v0));
            d1 = _mm256_add_pd(d1, _mm256_mul_pd(v1, v1));
            i += SD_LANES;
        }
        _mm256_storeu_pd(num.as_mut_ptr(), n0);
        _mm256_storeu_pd(num.as_mut_ptr().add(4), n1);
        _mm256_storeu_pd(den.as_mut_ptr(), d0);
        _mm256_storeu_pd(den.as_mut_ptr().add(4), d1);
    }
    len
}

/// An EMD-family decomposition: IMFs from high to low frequency plus the residue; their sum is
/// the input to rounding.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decomposition {
    pub imfs: Vec<Vec<f64>>,
    pub residue: Vec<f64>,
    /// Mean sifts per IMF (averaged over ensemble members for CEEMDAN).
    pub sifts_per_imf: Vec<f64>,
    /// Spline envelopes evaluated in total (all members, all stages).
    pub envelopes: u64,
}

impl Decomposition {
    /// Number of IMFs (the residue not counted).
    pub fn count(&self) -> usize {
        self.imfs.len()
    }
}

/// Errors of EMD-family decompositions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecomposeError {
    /// The signal is shorter than the minimum of 16 samples.
    #[error("signal has {len} samples; at least {min} are needed")]
    TooShort { len: usize, min: usize },
    /// A sample is NaN or infinite.
    #[error("sample {index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
    /// The signal does not vary (standard deviation zero): there is nothing to decompose.
    #[error("signal is constant (every sample is {value}): nothing to decompose")]
    Constant { value: f64 },
    /// The signal length differs from the length the plan was built for.
    #[error("signal has {got} samples but the plan was built for {want}")]
    LengthMismatch { got: usize, want: usize },
    /// A parameter is out of range.
    #[error("{0}")]
    Parameter(String),
}

/// Minimum signal length accepted by the decompositions.
pub const MIN_LEN: usize = 16;

/// Reject signals that no decomposition can work on: too short, non-finite or constant.
pub fn check_signal(x: &[f64]) -> Result<(), DecomposeError> {
    if x.len() < MIN_LEN {
        return Err(DecomposeError::TooShort {
            len: x.len(),
            min: MIN_LEN,
        });
    }
    if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(DecomposeError::NonFinite { index, value });
    }
    if x.iter().all(|&v| v == x[0]) {
        return Err(DecomposeError::Constant { value: x[0] });
    }
    Ok(())
}

/// Plain EMD of `x`: at most `max_imfs` IMFs (`None`: as many as the signal has), stopping
/// when the residue is monotonic or has too few extrema.
///
/// # Errors
/// [`DecomposeError`] for a too short, non-finite or constant signal.
///
/// # Example
/// ```
/// use rotorwatch::dsp::emd::{emd, SiftConfig};
/// let x: Vec<f64> = (0..1024).map(|i| (i as f64 * 0.3).sin() + (i as f64 * 0.02).sin()).collect();
/// let d = emd(&x, &SiftConfig::default(), None).unwrap();
/// let rebuilt: f64 = d.imfs.iter().map(|m| m[100]).sum::<f64>() + d.residue[100];
/// assert!((rebuilt - x[100]).abs() < 1e-12);
/// ```
pub fn emd(
    x: &[f64],
    cfg: &SiftConfig,
    max_imfs: Option<usize>,
) -> Result<Decomposition, DecomposeError> {
    check_signal(x)?;
    cfg.stop.validate().map_err(DecomposeError::Parameter)?;
    let mut scratch = SiftScratch::new(x.len());
    Ok(emd_with(x, cfg, max_imfs, &mut scratch))
}

/// [`emd`] with caller-provided scratch and no input checks (the CEEMDAN plan uses it on noise).
pub fn emd_with(
    x: &[f64],
    cfg: &SiftConfig,
    max_imfs: Option<usize>,
    scratch: &mut SiftScratch,
) -> Decomposition {
    let mut residue = x.to_vec();
    let mut imfs = Vec::new();
    let mut sifts_per_imf = Vec::new();
    let mut envelopes = 0u64;
    let limit = max_imfs.unwrap_or(usize::MAX);
    while imfs.len() < limit && !is_monotonic(&residue) && can_sift(&residue, scratch) {
        let mut h = residue.clone();
        let rep = sift(&mut h, cfg, scratch);
        envelopes += rep.envelopes as u64;
        for (r, v) in residue.iter_mut().zip(&h) {
            *r -= v;
        }
        sifts_per_imf.push(rep.sifts as f64);
        imfs.push(h);
    }
    Decomposition {
        imfs,
        residue,
        sifts_per_imf,
        envelopes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::stats::correlation;

    #[test]
    fn stop_rules_parse_and_print() {
        for s in [
            "rilling",
            "snumber:4",
            "sd:0.1",
            "fixed:10",
            "rilling:0.1,0.5,0.1",
        ] {
            assert_eq!(s.parse::<StopRule>().unwrap().to_string(), s);
        }
        assert!("sd:-1".parse::<StopRule>().unwrap_err().contains("sd:-1"));
        assert!("bogus".parse::<StopRule>().is_err());
        assert!("fixed:0".parse::<StopRule>().is_err());
    }

    #[test]
    fn sd_lanes_give_the_plain_sums_and_the_plain_subtraction() {
        // Lengths off the lanes and tiles, so the tail and a partial tile are covered.
        for n in [17, 1023, 1024 + 5, 3 * TILE + 13] {
            let mut rng = crate::dsp::rng::Rng::new(n as u64);
            let h: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
            let up: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
            let lo: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
            let (mut num_ref, mut den_ref) = (0.0, 0.0);
            let mut next_ref = vec![0.0; n];
            for i in 0..n {
                let mean = 0.5 * (up[i] + lo[i]);
                next_ref[i] = h[i] - mean;
                num_ref += mean * mean;
                den_ref += next_ref[i] * next_ref[i];
            }
            fn run<const AVX: bool>(h: &[f64], up: &[f64], lo: &[f64]) -> (Vec<f64>, (f64, f64)) {
                let n = h.len();
                let mut next = lo.to_vec();
                let mut sd = Sd::<AVX>::new();
                for t in (0..n).step_by(TILE) {
                    let end = (t + TILE).min(n);
                    sd.tile(&h[t..end], &up[t..end], &mut next[t..end]);
                }
                (next, sd.sums())
            }
            let (next, (num, den)) = run::<false>(&h, &up, &lo);
            assert_eq!(next, next_ref, "n = {n}");
            assert!(
                (num - num_ref).abs() <= 1e-12 * num_ref
                    && (den - den_ref).abs() <= 1e-12 * den_ref,
                "n = {n}: {num} {num_ref}, {den} {den_ref}"
            );
            // The vector pass of the AVX builds gives the same bits as the portable lanes.
            if SiftBuild::Avx2.runs() {
                let (next_v, (num_v, den_v)) = run::<true>(&h, &up, &lo);
                assert_eq!(next_v, next, "n = {n}");
                assert_eq!(
                    (num_v.to_bits(), den_v.to_bits()),
                    (num.to_bits(), den.to_bits()),
                    "n = {n}"
                );
            }
        }
    }

    #[test]
    fn two_tones_and_trend_separate() {
        let n = 4096;
        let fast: Vec<f64> = (0..n).map(|i| (i as f64 * 0.5).sin()).collect();
        let slow: Vec<f64> = (0..n).map(|i| 0.8 * (i as f64 * 0.05).sin()).collect();
        let trend: Vec<f64> = (0..n).map(|i| 1e-3 * i as f64).collect();
        let x: Vec<f64> = (0..n).map(|i| fast[i] + slow[i] + trend[i]).collect();
        for stop in [
            StopRule::RILLING,
            StopRule::SNumber(4),
            StopRule::Sd(0.1),
            StopRule::Fixed(10),
        ] {
            let d = emd(
                &x,
                &SiftConfig {
                    stop,
                    ..Default::default()
                },
                None,
            )
            .unwrap();
            assert!(correlation(&d.imfs[0], &fast) > 0.99, "{stop}: fast");
            assert!(correlation(&d.imfs[1], &slow) > 0.99, "{stop}: slow");
            // The trend is whatever is left below the slow tone.
            let mut rest = d.residue.clone();
            for m in &d.imfs[2..] {
                for (r, v) in rest.iter_mut().zip(m) {
                    *r += v;
                }
            }
            assert!(correlation(&rest, &trend) > 0.99, "{stop}: trend");
        }
    }

    #[test]
    fn dispatched_sift_is_bit_identical_to_portable() {
        let x = crate::dsp::synth::white_noise(5000, 12);
        for stop in [
            StopRule::RILLING,
            StopRule::SNumber(4),
            StopRule::Sd(0.1),
            StopRule::Fixed(7),
        ] {
            let cfg = SiftConfig {
                stop,
                ..Default::default()
            };
            let (mut a, mut b) = (x.clone(), x.clone());
            let mut s = SiftScratch::new(x.len());
            let ra = sift(&mut a, &cfg, &mut s);
            let rb = sift_portable(&mut b, &cfg, &mut s);
            assert_eq!((ra, &a), (rb, &b), "{stop}");
            for build in SiftBuild::available() {
                let mut c = x.clone();
                assert_eq!(
                    (sift_built(build, &mut c, &cfg, &mut s), &c),
                    (rb, &b),
                    "{stop}, {build:?}"
                );
            }
        }
    }

    #[test]
    fn envelopes_in_registers_give_the_portable_bits() {
        // Narrowband signals, whose pieces are all long (the passes fused where the CPU has
        // AVX-512), and one with bursts of short pieces among them.
        let n = 9000;
        let tone = |p: f64| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    (i as f64 * std::f64::consts::TAU / p).sin() + 0.3 * (i as f64 * 0.0123).sin()
                })
                .collect()
        };
        let noise = crate::dsp::synth::white_noise(n, 4);
        let bursty: Vec<f64> = tone(63.7)
            .iter()
            .zip(&noise)
            .enumerate()
            .map(|(i, (x, w))| x + if (i / 1500) % 2 == 1 { 0.2 * w } else { 0.0 })
            .collect();
        for x in [tone(100.3), tone(40.3), tone(20.9), bursty] {
            for stop in [
                StopRule::Sd(0.1),
                StopRule::Sd(0.001),
                StopRule::RILLING,
                StopRule::SNumber(4),
                StopRule::Fixed(5),
            ] {
                let cfg = SiftConfig {
                    stop,
                    ..Default::default()
                };
                let mut s = SiftScratch::new(x.len());
                let mut want = x.clone();
                let rep = sift_portable(&mut want, &cfg, &mut s);
                for build in SiftBuild::available() {
                    let mut got = x.clone();
                    assert_eq!(
                        (sift_built(build, &mut got, &cfg, &mut s), &got),
                        (rep, &want),
                        "{stop}, {build:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn bad_signals_are_errors() {
        let cfg = SiftConfig::default();
        assert!(matches!(
            emd(&[0.0; 100], &cfg, None),
            Err(DecomposeError::Constant { .. })
        ));
        assert!(matches!(
            emd(&[3.5; 100], &cfg, None),
            Err(DecomposeError::Constant { .. })
        ));
        assert!(matches!(
            emd(&[1.0, 2.0], &cfg, None),
            Err(DecomposeError::TooShort { len: 2, .. })
        ));
        let mut x: Vec<f64> = (0..64).map(|i| (i as f64).sin()).collect();
        x[9] = f64::NAN;
        assert!(matches!(
            emd(&x, &cfg, None),
            Err(DecomposeError::NonFinite { index: 9, .. })
        ));
    }

    #[test]
    fn monotonic_and_flat_stretches_are_fine() {
        let ramp: Vec<f64> = (0..100).map(|i| i as f64).collect();
        let d = emd(&ramp, &SiftConfig::default(), None).unwrap();
        assert_eq!(d.count(), 0);
        assert_eq!(d.residue, ramp);
        // Long flat stretches between bursts.
        let x: Vec<f64> = (0..2000)
            .map(|i| {
                if (i / 200) % 2 == 0 {
                    0.0
                } else {
                    (i as f64 * 0.7).sin()
                }
            })
            .collect();
        let d = emd(&x, &SiftConfig::default(), None).unwrap();
        let err = (0..x.len())
            .map(|j| (d.imfs.iter().map(|m| m[j]).sum::<f64>() + d.residue[j] - x[j]).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "{err}");
    }
}
