//! Local extrema and zero crossings of a sampled signal, and the mirror extension of the
//! extrema beyond both ends that EMD envelopes are built on.

/// Extrema found in one scan; the buffers are reused between calls.
#[derive(Debug, Default, Clone)]
pub struct Extrema {
    /// Sample indices of local maxima (the middle sample of a flat top).
    pub max_idx: Vec<u32>,
    /// Sample indices of local minima (the middle sample of a flat bottom).
    pub min_idx: Vec<u32>,
    /// Sign changes between strictly positive and strictly negative samples (zeros skipped).
    /// Unspecified after a scan told not to count them ([`find_extrema_with`]).
    pub zero_crossings: usize,
    // Full-length buffers the branchless scan writes into; kept to avoid clearing them per call.
    max_buf: Vec<u32>,
    min_buf: Vec<u32>,
    flags: Vec<u8>,
}

impl Extrema {
    /// Total number of extrema.
    pub fn count(&self) -> usize {
        self.max_idx.len() + self.min_idx.len()
    }
}

/// The CPU runs the AVX-512 scan (F, DQ and BW).
#[cfg(target_arch = "x86_64")]
pub(crate) fn avx512_scan() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512dq")
        && std::arch::is_x86_feature_detected!("avx512bw")
}

/// Find the local extrema and zero crossings of `x` into `ext`.
///
/// A plateau (a run of equal samples) that rises on one side and falls on the other is one
/// extremum at its middle sample; a plateau on a monotonic slope is none; the first and last
/// samples are never extrema (mirroring handles the ends).
#[inline(always)]
pub fn find_extrema(x: &[f64], ext: &mut Extrema) {
    find_extrema_with(x, ext, true)
}

/// [`find_extrema`], counting the zero crossings only if `zero_crossings` (the same extrema
/// either way; only the S-number rule reads the count, and the AVX-512 scan without it skips
/// a third of its vector work).
#[inline(always)]
pub fn find_extrema_with(x: &[f64], ext: &mut Extrema, zero_crossings: bool) {
    // Sifted signals almost never hold two equal neighbours or an exact zero, so a branchless
    // scan (the comparisons of noise are unpredictable) runs first; it reports whether it met
    // either case, and then the exact plateau-aware scan redoes the work.
    #[cfg(target_arch = "x86_64")]
    if avx512_scan() {
        // SAFETY: the CPU supports AVX-512F, DQ and BW, checked just above.
        let plain = unsafe {
            if zero_crossings {
                find_extrema_fast_avx512::<true>(x, ext)
            } else {
                find_extrema_fast_avx512::<false>(x, ext)
            }
        };
        if !plain {
            find_extrema_exact(x, ext);
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        if !unsafe { find_extrema_fast_avx2(x, ext) } {
            find_extrema_exact(x, ext);
        }
        return;
    }
    if !find_extrema_fast(x, ext) {
        find_extrema_exact(x, ext);
    }
}

/// The branchless scan on bit masks: 64 samples give one word of "rises to the next sample"
/// bits `G` and one of "falls" bits `L`; a maximum at i is `G[i-1] & L[i]`, a minimum
/// `L[i-1] & G[i]`, an equal pair is neither bit, and the sign bits give the zero crossings.
/// Set bits are then read off with trailing-zero counts, so the cost per sample is a few
/// vector operations and the cost per extremum a few scalar ones. Same contract and results
/// as [`find_extrema_fast`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,popcnt")]
unsafe fn find_extrema_fast_avx2(x: &[f64], ext: &mut Extrema) -> bool {
    use std::arch::x86_64::*;
    let n = x.len();
    let Some(mut scan) = MaskScan::start(n, ext) else {
        return false;
    };
    let mut zero = _mm256_setzero_pd();
    let zeros = _mm256_setzero_pd();
    let p = x.as_ptr();
    for w in 0..scan.full_words(n) {
        let base = w * 64;
        let (mut g, mut l, mut sa, mut sb) = (0u64, 0u64, 0u64, 0u64);
        // Whole word: x[base + 64] exists, so every pair is valid.
        for q in 0..16 {
            let i = base + 4 * q;
            // SAFETY: i + 4 <= base + 64 < n, so both 4-wide loads are in bounds.
            let a = unsafe { _mm256_loadu_pd(p.add(i)) };
            let b = unsafe { _mm256_loadu_pd(p.add(i + 1)) };
            let sh = 4 * q as u32;
            g |= (_mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(b, a)) as u64) << sh;
            l |= (_mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(b, a)) as u64) << sh;
            sa |= (_mm256_movemask_pd(a) as u64) << sh;
            sb |= (_mm256_movemask_pd(b) as u64) << sh;
            zero = _mm256_or_pd(zero, _mm256_cmp_pd::<_CMP_EQ_OQ>(a, zeros));
        }
        scan.special |= !(g | l);
        scan.word(base, g, l, sa ^ sb);
    }
    scan.zero |= (_mm256_movemask_pd(zero) != 0) as u8;
    scan.end(x, ext)
}

/// Branchless scan valid when no two neighbours are equal and no sample is exactly zero;
/// returns false (results unspecified) otherwise. A flag pass over all samples that the
/// compiler vectorises, then a branchless compaction that skips runs of eight plain samples.
#[inline(always)]
fn find_extrema_fast(x: &[f64], ext: &mut Extrema) -> bool {
    let n = x.len();
    ext.zero_crossings = 0;
    ext.max_idx.clear();
    ext.min_idx.clear();
    if n < 3 {
        return false;
    }
    if ext.max_buf.len() < n {
        ext.max_buf.resize(n, 0);
        ext.min_buf.resize(n, 0);
        ext.flags.resize(n, 0);
    }
    let flags = &mut ext.flags[..n];
    let (mut special, mut zc) = (0u32, 0u32);
    // flags[i]: bit 0 maximum, bit 1 minimum, at sample i (1 <= i < n-1).
    for (((f, &a), &b), &c) in flags[1..n - 1]
        .iter_mut()
        .zip(&x[..n - 2])
        .zip(&x[1..n - 1])
        .zip(&x[2..])
    {
        *f = ((b > a) & (b > c)) as u8 | ((((b < a) & (b < c)) as u8) << 1);
        special += ((b == c) | (b == 0.0)) as u32;
        zc += ((a < 0.0) != (b < 0.0)) as u32;
    }
    special += ((x[0] == 0.0) | (x[n - 1] == 0.0) | (x[0] == x[1])) as u32;
    zc += ((x[n - 2] < 0.0) != (x[n - 1] < 0.0)) as u32;
    flags[0] = 0;
    flags[n - 1] = 0;
    let (maxb, minb) = (&mut ext.max_buf[..n], &mut ext.min_buf[..n]);
    let (mut nmax, mut nmin) = (0usize, 0usize);
    let mut i = 0usize;
    while i < n {
        let end = (i + 8).min(n);
        if end - i == 8 && u64::from_le_bytes(flags[i..end].try_into().unwrap()) == 0 {
            i = end;
            continue;
        }
        for (k, &f) in flags[i..end].iter().enumerate() {
            // Store unconditionally, advance the count only on a hit.
            maxb[nmax] = (i + k) as u32;
            nmax += (f & 1) as usize;
            minb[nmin] = (i + k) as u32;
            nmin += (f >> 1) as usize;
        }
        i = end;
    }
    ext.max_idx.extend_from_slice(&maxb[..nmax]);
    ext.min_idx.extend_from_slice(&minb[..nmin]);
    ext.zero_crossings = zc as usize;
    special == 0
}

/// [`find_extrema_fast_avx2`] with AVX-512: comparisons yield the bit masks directly, the
/// sign bits come from a mask move off the comparison port, and the set bits are read off
/// by compressing index vectors (16 at a time) rather than one trailing-zero count per
/// extremum, so a dense word costs a fixed few instructions and no mispredicted loop exit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512bw,bmi1,popcnt")]
unsafe fn find_extrema_fast_avx512<const ZC: bool>(x: &[f64], ext: &mut Extrema) -> bool {
    let n = x.len();
    let Some(mut scan) = MaskScan::start(n, ext) else {
        return false;
    };
    // SAFETY: the features are enabled for this function.
    unsafe { scan.full_words_avx512::<ZC>(x, 0, scan.full_words(n)) };
    scan.end(x, ext)
}

/// An extrema scan that runs beside the pass producing its signal, a stretch at a time, so
/// it reads samples while they are still in cache (the sift's tiles), with exactly
/// [`find_extrema`]'s result. The stretches use the AVX-512 scan; on other CPUs the whole
/// scan runs at [`IncrementalScan::finish`].
pub struct IncrementalScan<'a> {
    ext: &'a mut Extrema,
    /// Count the zero crossings ([`find_extrema_with`]).
    zc: bool,
    /// The scan under way; its raw pointers are into `ext`'s index lists, which nothing else
    /// touches while this borrow lasts.
    scan: Option<MaskScan>,
    done: usize,
}

impl<'a> IncrementalScan<'a> {
    /// Begin a scan of a signal of `n` samples into `ext`, counting its zero crossings if
    /// `zero_crossings`.
    #[inline(always)]
    pub fn start(n: usize, ext: &'a mut Extrema, zero_crossings: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        if avx512_scan() {
            let scan = MaskScan::start(n, ext);
            return IncrementalScan {
                ext,
                zc: zero_crossings,
                scan,
                done: 0,
            };
        }
        let _ = n;
        IncrementalScan {
            ext,
            zc: zero_crossings,
            scan: None,
            done: 0,
        }
    }

    /// Scan the words whose samples lie in `x[..ready]`, all final.
    #[inline(always)]
    pub fn advance(&mut self, x: &[f64], ready: usize) {
        #[cfg(target_arch = "x86_64")]
        if let Some(scan) = self.scan.as_mut() {
            let upto = scan.full_words(ready.min(x.len()));
            if upto > self.done {
                // SAFETY: a scan exists only on CPUs with the features, checked in start.
                unsafe {
                    if self.zc {
                        scan.full_words_avx512::<true>(x, self.done, upto);
                    } else {
                        scan.full_words_avx512::<false>(x, self.done, upto);
                    }
                }
                self.done = upto;
            }
        }
        let _ = (x, ready);
    }

    /// Scan the rest of `x` (all final now) and complete the extrema as [`find_extrema`] does.
    #[inline(always)]
    pub fn finish(mut self, x: &[f64]) {
        self.advance(x, x.len());
        match self.scan {
            Some(scan) => {
                if !scan.end(x, self.ext) {
                    find_extrema_exact(x, self.ext);
                }
            }
            None => find_extrema_with(x, self.ext, self.zc),
        }
    }
}

/// Eight 8-lane comparison masks as one 64-bit word (mask `q` in bits 8q..8q+8), joined in
/// mask registers by unpacks. Shifting and or-ing them as integers invites the compiler to
/// vectorise the join, which costs more than the comparisons; the unpacks are written as
/// assembly because the compiler rewrites their intrinsics into that same vector code.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn join_masks(m: [u8; 8]) -> u64 {
    let (w0, w1) = (kunpckbw(m[1], m[0]), kunpckbw(m[3], m[2]));
    let (w2, w3) = (kunpckbw(m[5], m[4]), kunpckbw(m[7], m[6]));
    kunpckdq(kunpckwd(w3, w2), kunpckwd(w1, w0))
}

/// `fn $name(hi, lo) -> (hi << bits) | lo` on mask registers, by the instruction of that name.
macro_rules! mask_unpack {
    ($name:ident, $narrow:ty, $wide:ty, $features:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        #[inline]
        fn $name(hi: $narrow, lo: $narrow) -> $wide {
            let out: $wide;
            // SAFETY: a register-only mask instruction of the features enabled here.
            unsafe { std::arch::asm!(concat!(stringify!($name), " {o}, {h}, {l}"), o = lateout(kreg) out, h = in(kreg) hi, l = in(kreg) lo, options(pure, nomem, nostack)) };
            out
        }
    };
}

mask_unpack!(kunpckbw, u8, u16, "avx512f");
mask_unpack!(kunpckwd, u16, u32, "avx512f,avx512bw");
mask_unpack!(kunpckdq, u32, u64, "avx512f,avx512bw");

/// The scalar bookkeeping shared by the bit-mask scans: word carries, the special-case flag,
/// zero crossings and the read-off of set bits, written straight into the index lists of the
/// [`Extrema`] given to `start` (raw pointers, so a scan can pause between stretches; the
/// caller holds that `Extrema` until `end`).
struct MaskScan {
    /// The index lists' buffers, reserved for every sample plus one 16-index store of slack.
    maxp: *mut u32,
    minp: *mut u32,
    nmax: usize,
    nmin: usize,
    words: usize,
    pairs: usize,
    g_prev: u64,
    l_prev: u64,
    special: u64,
    /// Non-zero once an exactly zero sample was seen.
    zero: u8,
    zc: u32,
}

impl MaskScan {
    /// Clear `ext` and reserve its index lists; `None` below three samples.
    #[inline(always)]
    fn start(n: usize, ext: &mut Extrema) -> Option<Self> {
        ext.zero_crossings = 0;
        ext.max_idx.clear();
        ext.min_idx.clear();
        if n < 3 {
            return None;
        }
        ext.max_idx.reserve(n + 16);
        ext.min_idx.reserve(n + 16);
        let (maxp, minp) = (ext.max_idx.as_mut_ptr(), ext.min_idx.as_mut_ptr());
        // Pairs (x[i], x[i+1]) for i < n-1; pair bits at i >= n-1 are zero.
        let pairs = n - 1;
        Some(MaskScan {
            maxp,
            minp,
            nmax: 0,
            nmin: 0,
            words: pairs.div_ceil(64),
            pairs,
            g_prev: 0,
            l_prev: 0,
            special: 0,
            zero: 0,
            zc: 0,
        })
    }

    /// Words whose 65 samples (their 64 pairs) lie in the first `ready` samples.
    #[inline(always)]
    fn full_words(&self, ready: usize) -> usize {
        (ready.saturating_sub(1) / 64).min(self.pairs / 64)
    }

    /// Whole words `w0..w1` with AVX-512: comparisons yield the masks, sign bits come from a
    /// mask move off the comparison port. Without `ZC` the signs and exact zeros are not
    /// looked at (the zero crossings are not counted; an exact zero changes no extremum).
    ///
    /// # Safety
    /// The CPU must support AVX-512F, DQ and BW; every word must be whole (`w1 <=
    /// full_words(x.len())`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512bw,bmi1,popcnt")]
    #[inline]
    unsafe fn full_words_avx512<const ZC: bool>(&mut self, x: &[f64], w0: usize, w1: usize) {
        use std::arch::x86_64::*;
        let zeros = _mm512_setzero_pd();
        let p = x.as_ptr();
        assert!(w1 * 64 < x.len() || w1 == w0, "whole words only");
        for w in w0..w1 {
            let base = w * 64;
            let (mut gm, mut lm, mut sm) = ([0u8; 8], [0u8; 8], [0u8; 8]);
            for q in 0..8 {
                let i = base + 8 * q;
                // SAFETY: i + 8 <= base + 64 < x.len() (asserted), so both loads are in bounds.
                let a = unsafe { _mm512_loadu_pd(p.add(i)) };
                let b = unsafe { _mm512_loadu_pd(p.add(i + 1)) };
                gm[q] = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(b, a);
                lm[q] = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(b, a);
                if ZC {
                    sm[q] = _mm512_movepi64_mask(_mm512_castpd_si512(a));
                    self.zero |= _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(a, zeros);
                }
            }
            let (g, l) = (join_masks(gm), join_masks(lm));
            let flips = if ZC {
                let sa = join_masks(sm);
                // The signs of the right-hand samples are those of the left-hand ones one along.
                let sb = (sa >> 1) | (x[base + 64].to_bits() >> 63) << 63;
                sa ^ sb
            } else {
                0
            };
            self.special |= !(g | l);
            // SAFETY: AVX-512F is enabled for this function.
            unsafe { self.word_avx512(base, g, l, flips) };
        }
    }

    /// The last, partial word, scalar: rise, fall and sign bits of pairs up to n-2.
    #[inline(always)]
    fn last_word(&mut self, x: &[f64], base: usize) -> (u64, u64, u64, u64) {
        let (mut g, mut l, mut sa, mut sb) = (0u64, 0u64, 0u64, 0u64);
        for k in 0..(self.pairs - base) {
            let (a, b) = (x[base + k], x[base + k + 1]);
            g |= ((b > a) as u64) << k;
            l |= ((b < a) as u64) << k;
            sa |= (a.to_bits() >> 63) << k;
            sb |= (b.to_bits() >> 63) << k;
            self.special |= ((a == b) | (a == 0.0)) as u64;
        }
        (g, l, sa, sb)
    }

    /// Maxima at `G[i-1] & L[i]`, minima at `L[i-1] & G[i]` of one word; `flips` has a bit per
    /// sign change. A maximum or minimum needs both of its pairs, and bits past the last pair
    /// are zero, so no index reaches n-1.
    #[inline(always)]
    fn masks(&mut self, g: u64, l: u64, flips: u64) -> (u64, u64) {
        self.zc += flips.count_ones();
        let mx = ((g << 1) | (self.g_prev >> 63)) & l;
        let mn = ((l << 1) | (self.l_prev >> 63)) & g;
        (self.g_prev, self.l_prev) = (g, l);
        (mx, mn)
    }

    /// Record one word, reading set bits off with trailing-zero counts.
    #[inline(always)]
    fn word(&mut self, base: usize, g: u64, l: u64, flips: u64) {
        let (mut mx, mut mn) = self.masks(g, l, flips);
        while mx != 0 {
            // SAFETY: at most (n-1)/2 maxima, within the n + 16 reserved.
            unsafe { *self.maxp.add(self.nmax) = (base as u32) + mx.trailing_zeros() };
            self.nmax += 1;
            mx &= mx - 1;
        }
        while mn != 0 {
            // SAFETY: as for the maxima.
            unsafe { *self.minp.add(self.nmin) = (base as u32) + mn.trailing_zeros() };
            self.nmin += 1;
            mn &= mn - 1;
        }
    }

    /// Record one word, reading set bits off by compressing index vectors: each 16-bit
    /// quarter stores 16 indices whole and advances by its count of set bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,popcnt")]
    #[inline]
    unsafe fn word_avx512(&mut self, base: usize, g: u64, l: u64, flips: u64) {
        use std::arch::x86_64::*;
        let (mx, mn) = self.masks(g, l, flips);
        if mx | mn == 0 {
            return;
        }
        let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        for q in 0..4 {
            let idx = _mm512_add_epi32(iota, _mm512_set1_epi32((base + 16 * q) as i32));
            let (km, kn) = ((mx >> (16 * q)) as u16, (mn >> (16 * q)) as u16);
            // SAFETY: nmax, nmin <= (n-1)/2 and 16 indices fit in the n + 16 reserved.
            unsafe {
                _mm512_storeu_si512(
                    self.maxp.add(self.nmax).cast(),
                    _mm512_maskz_compress_epi32(km, idx),
                );
                _mm512_storeu_si512(
                    self.minp.add(self.nmin).cast(),
                    _mm512_maskz_compress_epi32(kn, idx),
                );
            }
            self.nmax += km.count_ones() as usize;
            self.nmin += kn.count_ones() as usize;
        }
    }

    /// The partial last word (if any), then the index lists' lengths in `ext` (the one given
    /// to `start`); true when no equal neighbours and no zeros were met.
    #[inline(always)]
    fn end(mut self, x: &[f64], ext: &mut Extrema) -> bool {
        let full = self.pairs / 64;
        if self.words > full {
            let base = full * 64;
            let (g, l, sa, sb) = self.last_word(x, base);
            self.word(base, g, l, sa ^ sb);
        }
        assert!(
            ext.max_idx.as_mut_ptr() == self.maxp && ext.min_idx.as_mut_ptr() == self.minp,
            "a mask scan ends on the Extrema it started on"
        );
        // SAFETY: `ext` is the Extrema whose buffers the scan wrote (its first nmax / nmin
        // entries, within the capacity reserved in start).
        unsafe {
            ext.max_idx.set_len(self.nmax);
            ext.min_idx.set_len(self.nmin);
        }
        ext.zero_crossings = self.zc as usize;
        self.special |= ((self.zero != 0) | (x[x.len() - 1] == 0.0)) as u64;
        self.special == 0
    }
}

/// The exact scan: plateaus, exact zeros, any length.
pub fn find_extrema_exact(x: &[f64], ext: &mut Extrema) {
    ext.max_idx.clear();
    ext.min_idx.clear();
    ext.zero_crossings = 0;
    if x.is_empty() {
        return;
    }
    // dir: sign of the last non-zero difference; run_start: first sample of the current level.
    let mut dir = 0i8;
    let mut run_start = 0usize;
    let mut last_sign = 0i8;
    let mut prev = x[0];
    for (i, &v) in x.iter().enumerate() {
        let sign = (v > 0.0) as i8 - (v < 0.0) as i8;
        if sign != 0 {
            if sign == -last_sign {
                ext.zero_crossings += 1;
            }
            last_sign = sign;
        }
        if i == 0 {
            continue;
        }
        if v > prev {
            if dir < 0 {
                ext.min_idx.push(((run_start + i - 1) / 2) as u32);
            }
            dir = 1;
            run_start = i;
        } else if v < prev {
            if dir > 0 {
                ext.max_idx.push(((run_start + i - 1) / 2) as u32);
            }
            dir = -1;
            run_start = i;
        }
        prev = v;
    }
}

/// True when `x` has no interior extremum (monotonic, possibly with flat stretches).
pub fn is_monotonic(x: &[f64]) -> bool {
    let (mut up, mut down) = (false, false);
    for w in x.windows(2) {
        up |= w[1] > w[0];
        down |= w[1] < w[0];
        if up && down {
            return false;
        }
    }
    true
}

/// Knots of the upper and lower envelopes: the extrema plus `nbsym` mirrored extrema at each
/// end, as in Rilling, Flandrin and Goncalves' `emd.m` (and PyEMD's `prepare_points_simple`).
#[derive(Debug, Default, Clone)]
pub struct EnvelopeKnots {
    pub max_t: Vec<f64>,
    pub max_v: Vec<f64>,
    pub min_t: Vec<f64>,
    pub min_v: Vec<f64>,
    // Indices mirrored at each end; kept here so a sift allocates nothing.
    lmax: Vec<u32>,
    lmin: Vec<u32>,
    rmax: Vec<u32>,
    rmin: Vec<u32>,
}

/// Build envelope knots for `x` from its extrema, mirroring `nbsym` extrema about the end
/// sample or the outermost extremum so that both envelopes span the whole signal.
///
/// Returns `false` when there are too few extrema for envelopes (fewer than three, or no
/// maximum or no minimum); the knots are then unspecified.
#[inline]
pub fn envelope_knots(x: &[f64], ext: &Extrema, nbsym: usize, k: &mut EnvelopeKnots) -> bool {
    let (imax, imin) = (&ext.max_idx[..], &ext.min_idx[..]);
    if imax.is_empty() || imin.is_empty() || imax.len() + imin.len() < 3 || nbsym == 0 {
        return false;
    }
    let n = x.len();
    let last = n - 1;
    let last32 = last as u32;
    let (emax, emin) = (imax.len(), imin.len());
    // Index lists to mirror, each in the order they will appear left to right after mirroring.
    let mut lmax = std::mem::take(&mut k.lmax);
    let mut lmin = std::mem::take(&mut k.lmin);
    let mut rmax = std::mem::take(&mut k.rmax);
    let mut rmin = std::mem::take(&mut k.rmin);
    for v in [&mut lmax, &mut lmin, &mut rmax, &mut rmin] {
        v.clear();
    }
    let lsym: u32;
    if imax[0] < imin[0] {
        if x[0] > x[imin[0] as usize] {
            lmax.extend(imax[1..emax.min(nbsym + 1)].iter().rev());
            lmin.extend(imin[..emin.min(nbsym)].iter().rev());
            lsym = imax[0];
        } else {
            lmax.extend(imax[..emax.min(nbsym)].iter().rev());
            lmin.extend(imin[..emin.min(nbsym - 1)].iter().rev());
            lmin.push(0);
            lsym = 0;
        }
    } else if x[0] < x[imax[0] as usize] {
        lmax.extend(imax[..emax.min(nbsym)].iter().rev());
        lmin.extend(imin[1..emin.min(nbsym + 1)].iter().rev());
        lsym = imin[0];
    } else {
        lmax.extend(imax[..emax.min(nbsym - 1)].iter().rev());
        lmax.push(0);
        lmin.extend(imin[..emin.min(nbsym)].iter().rev());
        lsym = 0;
    }
    let rsym: u32;
    if imax[emax - 1] < imin[emin - 1] {
        if x[last] < x[imax[emax - 1] as usize] {
            rmax.extend(imax[emax.saturating_sub(nbsym)..].iter().rev());
            rmin.extend(imin[emin.saturating_sub(nbsym + 1)..emin - 1].iter().rev());
            rsym = imin[emin - 1];
        } else {
            rmax.push(last32);
            rmax.extend(imax[(emax + 1).saturating_sub(nbsym)..].iter().rev());
            rmin.extend(imin[emin.saturating_sub(nbsym)..].iter().rev());
            rsym = last32;
        }
    } else if x[last] > x[imin[emin - 1] as usize] {
        rmax.extend(imax[emax.saturating_sub(nbsym + 1)..emax - 1].iter().rev());
        rmin.extend(imin[emin.saturating_sub(nbsym)..].iter().rev());
        rsym = imax[emax - 1];
    } else {
        rmax.extend(imax[emax.saturating_sub(nbsym)..].iter().rev());
        rmin.push(last32);
        rmin.extend(imin[(emin + 1).saturating_sub(nbsym)..].iter().rev());
        rsym = last32;
    }
    if lmax.is_empty() {
        lmax.extend(imax.iter().rev());
    }
    if lmin.is_empty() {
        lmin.extend(imin.iter().rev());
    }
    if rmax.is_empty() {
        rmax.extend(imax.iter().rev());
    }
    if rmin.is_empty() {
        rmin.extend(imin.iter().rev());
    }
    let mirror = |sym: u32, i: u32| 2.0 * sym as f64 - i as f64;
    // The mirrored points must reach past the ends; otherwise mirror about the end sample.
    let mut lsym = lsym;
    if mirror(lsym, lmin[0]) > 0.0 || mirror(lsym, lmax[0]) > 0.0 {
        if lsym == imax[0] {
            lmax.clear();
            lmax.extend(imax[..emax.min(nbsym)].iter().rev());
        } else {
            lmin.clear();
            lmin.extend(imin[..emin.min(nbsym)].iter().rev());
        }
        lsym = 0;
    }
    let mut rsym = rsym;
    if mirror(rsym, *rmin.last().unwrap()) < last as f64
        || mirror(rsym, *rmax.last().unwrap()) < last as f64
    {
        if rsym == imax[emax - 1] {
            rmax.clear();
            rmax.extend(imax[emax.saturating_sub(nbsym)..].iter().rev());
        } else {
            rmin.clear();
            rmin.extend(imin[emin.saturating_sub(nbsym)..].iter().rev());
        }
        rsym = last32;
    }
    // Assemble left mirror, interior, right mirror. lmax is ordered innermost-last after the
    // reversal above, so mirroring it about lsym yields increasing positions.
    fill(
        &mut k.max_t,
        &mut k.max_v,
        x,
        &lmax,
        lsym,
        imax,
        &rmax,
        rsym,
    );
    fill(
        &mut k.min_t,
        &mut k.min_v,
        x,
        &lmin,
        lsym,
        imin,
        &rmin,
        rsym,
    );
    (k.lmax, k.lmin, k.rmax, k.rmin) = (lmax, lmin, rmax, rmin);
    k.max_t.len() >= 2 && k.min_t.len() >= 2
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fill(
    t: &mut Vec<f64>,
    v: &mut Vec<f64>,
    x: &[f64],
    left: &[u32],
    lsym: u32,
    mid: &[u32],
    right: &[u32],
    rsym: u32,
) {
    t.clear();
    v.clear();
    // Mirrored positions can coincide with real ones in degenerate cases (very few extrema):
    // keep the knots strictly increasing, which the spline requires. The interior is already.
    let push = |t: &mut Vec<f64>, v: &mut Vec<f64>, tt: f64, vv: f64| {
        if t.last().is_none_or(|&p| tt > p) {
            t.push(tt);
            v.push(vv);
        }
    };
    for &i in left {
        push(t, v, 2.0 * lsym as f64 - i as f64, x[i as usize]);
    }
    let skip = mid
        .iter()
        .take_while(|&&i| t.last().is_some_and(|&p| (i as f64) <= p))
        .count();
    t.extend(mid[skip..].iter().map(|&i| i as f64));
    v.extend(mid[skip..].iter().map(|&i| x[i as usize]));
    for &i in right {
        push(t, v, 2.0 * rsym as f64 - i as f64, x[i as usize]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ext(x: &[f64]) -> Extrema {
        let mut e = Extrema::default();
        find_extrema(x, &mut e);
        e
    }

    #[test]
    fn plateaus_give_one_extremum_at_their_middle() {
        let e = ext(&[0.0, 1.0, 2.0, 2.0, 2.0, 1.0, 0.0, 0.0, 1.0]);
        assert_eq!(e.max_idx, vec![3u32]);
        assert_eq!(e.min_idx, vec![6]);
        // A plateau on a slope is not an extremum.
        let e = ext(&[0.0, 1.0, 1.0, 1.0, 2.0, 3.0]);
        assert_eq!(e.count(), 0);
        // Flat everywhere: nothing.
        assert_eq!(ext(&[5.0; 10]).count(), 0);
        // Ends are never extrema.
        let e = ext(&[3.0, 1.0, 2.0, 0.0]);
        assert_eq!((e.max_idx.clone(), e.min_idx.clone()), (vec![2], vec![1]));
    }

    /// Every fast scan this CPU can run, by name.
    #[allow(clippy::type_complexity)]
    fn fast_scans() -> Vec<(&'static str, fn(&[f64], &mut Extrema) -> bool)> {
        let mut v: Vec<(&'static str, fn(&[f64], &mut Extrema) -> bool)> =
            vec![("portable", find_extrema_fast)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: only called on CPUs with AVX2.
                v.push(("avx2", |x, e| unsafe { find_extrema_fast_avx2(x, e) }));
            }
            if avx512_scan() {
                // SAFETY: only called on CPUs with AVX-512F, DQ and BW.
                v.push(("avx512", |x, e| unsafe {
                    find_extrema_fast_avx512::<true>(x, e)
                }));
            }
        }
        v
    }

    #[test]
    fn incremental_scan_equals_one_scan() {
        let mut rng = crate::dsp::rng::Rng::new(9);
        for n in [3usize, 64, 65, 129, 1000, 3001] {
            for quantise in [false, true] {
                let x: Vec<f64> = (0..n)
                    .map(|_| {
                        let g = rng.gaussian();
                        if quantise {
                            g.round()
                        } else {
                            g
                        }
                    })
                    .collect();
                let want = ext(&x);
                for stretch in [1usize, 63, 64, 1024, n] {
                    // Samples not yet final hold other values, so a scan that read past them
                    // would differ.
                    let mut y: Vec<f64> = x.iter().map(|v| 0.5 - v).collect();
                    let mut got = Extrema::default();
                    let mut scan = IncrementalScan::start(n, &mut got, true);
                    let mut t = 0;
                    while t < n {
                        let end = (t + stretch).min(n);
                        y[t..end].copy_from_slice(&x[t..end]);
                        t = end;
                        scan.advance(&y, t);
                    }
                    scan.finish(&y);
                    assert_eq!(
                        (&got.max_idx, &got.min_idx, got.zero_crossings),
                        (&want.max_idx, &want.min_idx, want.zero_crossings),
                        "n={n} q={quantise} stretch={stretch}"
                    );
                }
            }
        }
    }

    /// Scans told not to count zero crossings find the same extrema, exact zeros or not,
    /// and still hand plateaus to the exact scan.
    #[test]
    fn scans_without_zero_crossings_find_the_same_extrema() {
        let mut rng = crate::dsp::rng::Rng::new(4);
        for n in [3usize, 64, 65, 130, 1000, 4099] {
            for kind in 0..3 {
                // 0: plain noise; 1: exact zeros at every seventh sample (no equal pair);
                // 2: quantised (plateaus and zeros).
                let x: Vec<f64> = (0..n)
                    .map(|i| match kind {
                        1 if i % 7 == 3 => 0.0,
                        2 => rng.gaussian().round(),
                        _ => rng.gaussian(),
                    })
                    .collect();
                let mut want = Extrema::default();
                find_extrema_exact(&x, &mut want);
                let mut got = Extrema::default();
                find_extrema_with(&x, &mut got, false);
                assert_eq!(
                    (&got.max_idx, &got.min_idx),
                    (&want.max_idx, &want.min_idx),
                    "n={n} kind={kind}"
                );
                let mut scan = IncrementalScan::start(n, &mut got, false);
                scan.advance(&x, n / 2);
                scan.finish(&x);
                assert_eq!(
                    (&got.max_idx, &got.min_idx),
                    (&want.max_idx, &want.min_idx),
                    "incremental n={n} kind={kind}"
                );
                #[cfg(target_arch = "x86_64")]
                if avx512_scan() && n >= 64 {
                    // SAFETY: only on CPUs with AVX-512F, DQ and BW.
                    let ok = unsafe { find_extrema_fast_avx512::<false>(&x, &mut got) };
                    let plateau = x.windows(2).any(|w| w[0] == w[1]);
                    // Zeros in the last partial word are still reported; whole words skip them.
                    if kind == 1 && n % 64 == 1 {
                        assert!(ok, "n={n}: an exact zero sent a scan that does not count to the exact scan");
                    }
                    if plateau {
                        assert!(!ok, "n={n} kind={kind}: a plateau not reported");
                    }
                }
            }
        }
    }

    #[test]
    fn fast_scans_agree_with_exact_scan() {
        let mut rng = crate::dsp::rng::Rng::new(2);
        for n in [3usize, 4, 10, 63, 64, 65, 66, 127, 128, 129, 1000, 4099] {
            for quantise in [false, true] {
                // Quantised values make plateaus and zeros, which the fast scans must report.
                let x: Vec<f64> = (0..n)
                    .map(|_| {
                        let g = rng.gaussian();
                        if quantise {
                            g.round()
                        } else {
                            g
                        }
                    })
                    .collect();
                let mut want = Extrema::default();
                find_extrema_exact(&x, &mut want);
                let plain = x.windows(2).all(|w| w[0] != w[1]) && x.iter().all(|&v| v != 0.0);
                for (name, scan) in fast_scans() {
                    let mut got = Extrema::default();
                    let ok = scan(&x, &mut got);
                    assert_eq!(
                        ok, plain,
                        "{name} n={n} q={quantise}: special case not reported"
                    );
                    if ok {
                        assert_eq!(
                            (&got.max_idx, &got.min_idx, got.zero_crossings),
                            (&want.max_idx, &want.min_idx, want.zero_crossings),
                            "{name} n={n}"
                        );
                    }
                }
                let mut got = Extrema::default();
                find_extrema(&x, &mut got);
                assert_eq!(
                    (got.max_idx, got.min_idx, got.zero_crossings),
                    (want.max_idx, want.min_idx, want.zero_crossings),
                    "dispatched n={n} q={quantise}"
                );
            }
        }
        // A zero or an equal pair in the last sample alone is still caught.
        for (name, scan) in fast_scans() {
            for tail in [0.0, 0.5] {
                let mut x: Vec<f64> = (0..65)
                    .map(|i| {
                        if i % 2 == 0 {
                            1.0 + i as f64
                        } else {
                            -1.0 - i as f64
                        }
                    })
                    .collect();
                let last = x.len() - 1;
                x[last] = if tail == 0.0 { 0.0 } else { x[last - 1] };
                assert!(!scan(&x, &mut Extrema::default()), "{name} tail {tail}");
            }
        }
    }

    #[test]
    fn zero_crossings_skip_exact_zeros() {
        assert_eq!(ext(&[1.0, 0.0, -1.0, 0.0, 0.0, 2.0, 3.0]).zero_crossings, 2);
        assert_eq!(ext(&[1.0, 0.0, 1.0]).zero_crossings, 0);
    }

    #[test]
    fn knots_span_the_signal_and_increase() {
        let n = 500;
        for phase in [0.0, 0.7, 1.9, 3.1, 4.4] {
            let x: Vec<f64> = (0..n)
                .map(|i| (i as f64 * 0.13 + phase).sin() + 0.3 * (i as f64 * 0.41).cos())
                .collect();
            let e = ext(&x);
            let mut k = EnvelopeKnots::default();
            assert!(envelope_knots(&x, &e, 2, &mut k));
            for (t, _) in [(&k.max_t, 0), (&k.min_t, 1)] {
                assert!(
                    t[0] <= 0.0 && *t.last().unwrap() >= (n - 1) as f64,
                    "phase {phase}: {t:?}"
                );
                assert!(t.windows(2).all(|w| w[1] > w[0]));
            }
        }
    }

    #[test]
    fn too_few_extrema_are_reported() {
        let mut k = EnvelopeKnots::default();
        let x = [0.0, 1.0, 0.0, 0.5];
        assert!(!envelope_knots(&x, &ext(&x), 2, &mut k)); // one max, no min
        assert!(is_monotonic(&[0.0, 1.0, 1.0, 2.0]));
        assert!(!is_monotonic(&x));
    }
}
