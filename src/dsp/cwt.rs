//! Continuous wavelet transform with the complex Morlet wavelet, computed through the FFT.
//!
//! # Wavelet
//! PyWavelets' `cmorB-C` is `psi(t) = (pi B)^-1/2 exp(-t^2 / B) exp(j 2 pi C t)`. Written as the
//! Morlet `exp(-t'^2 / 2) exp(j omega0 t')`, its central angular frequency is
//! `omega0 = 2 pi C sqrt(B / 2)`: the default `cmor8.0-1.0` is `omega0 = 4 pi` (fCWT's
//! `Morlet(2.0)`). At the analysis frequency `f` the wavelet's Gaussian envelope has standard
//! deviation `sigma_t = omega0 / (2 pi f)` seconds; its spectrum is
//! `exp(-(omega0 (f'/f - 1))^2 / 2)`.
//!
//! # Normalisation: amplitude-true
//! `W(f, b) = IFFT[ 2 X(f') G_f(f') ]` with `G_f` the wavelet's spectrum on positive frequencies
//! (the analytic Morlet), so a sine of amplitude A at frequency f reads `|W| = A` on its ridge,
//! whatever the frequency or wavelet parameters. PyWavelets is L2-normalised instead
//! (`|W|` grows with the square root of the scale): `|W_ours| = 2 |W_pywt| / sqrt(scale)` with
//! the scale in samples, and PyWavelets does not conjugate the wavelet (its phase is mirrored).
//! The analytic form drops the Morlet's negative-frequency tail, which is `exp(-omega0^2 / 2)`
//! relative (4e-6 at omega0 = 5, 1e-34 at 4 pi).
//!
//! # Edges
//! Reflection padding (numpy's `reflect`) by three envelope deviations at each row's frequency,
//! or none (circular, as fCWT). Rows share one forward FFT per padded length: each row takes the
//! shortest fast length (2^a, 3 2^a, 5 2^a or 15 2^a) that holds its padding, so only the lowest rows
//! pay for long transforms. The cone of influence at frequency f is the e-folding time of a
//! discontinuity's wavelet power, `sqrt(2) sigma_t` (Torrence and Compo 1998): samples within it
//! of either end are edge-affected and never read as data by [`CwtPlan::row_mean_abs`] and the
//! order readers.
//!
//! # Cost
//! Each row's spectrum is built only over the bins where the Gaussian exceeds about 1e-8 of its
//! peak, then one inverse FFT per row; plans, filters and FFTs are built once per (length,
//! frequency grid), scratch is passed in. [`CwtPlan::magnitudes`] computes a row whose band fits
//! a power of two `m` shorter than the row as `n / m` inverse FFTs of `m` points, one per residue
//! of the samples modulo `n / m`, then reorders them: transforms that fit L1, and on a 5 Hz-2 kHz
//! log grid at 8192 Hz about half the butterflies of full-length ones.

use std::f64::consts::TAU;
use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::num_traits::Float;
use rustfft::{Fft, FftNum, FftPlanner};

/// Gaussian filter half-width in units of `1 / omega0` (exp(-18): 1.5e-8 of the peak).
const BAND_SIGMAS: f64 = 6.0;
/// Reflection padding per row, in envelope standard deviations at the row's frequency. The wrap
/// of the circular transform then lies at least (sqrt 2 + 3) sigma from any sample outside the
/// cone of influence, where the envelope is exp(-9.7) = 6e-5 of its peak.
const PAD_SIGMAS: f64 = 3.0;

/// A complex Morlet wavelet in PyWavelets' `cmorB-C` parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Morlet {
    /// Bandwidth B.
    pub bandwidth: f64,
    /// Centre frequency C.
    pub center: f64,
}

impl Default for Morlet {
    fn default() -> Self {
        Morlet {
            bandwidth: 8.0,
            center: 1.0,
        }
    }
}

impl Morlet {
    /// Central angular frequency omega0 = 2 pi C sqrt(B / 2).
    pub fn omega0(&self) -> f64 {
        TAU * self.center * (self.bandwidth / 2.0).sqrt()
    }

    /// The wavelet with the given omega0 and C = 1.
    pub fn from_omega0(omega0: f64) -> Self {
        Morlet {
            bandwidth: 2.0 * (omega0 / TAU).powi(2),
            center: 1.0,
        }
    }

    /// Envelope standard deviation at `freq_hz`, in seconds.
    pub fn sigma_t(&self, freq_hz: f64) -> f64 {
        self.omega0() / (TAU * freq_hz)
    }

    /// PyWavelets scale (in samples) that analyses `freq_hz` at `rate_hz`.
    pub fn pywt_scale(&self, freq_hz: f64, rate_hz: f64) -> f64 {
        self.center * rate_hz / freq_hz
    }
}

impl std::str::FromStr for Morlet {
    type Err = String;
    /// `cmorB-C`, e.g. `cmor8.0-1.0`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("wavelet '{s}': expected cmorB-C with B, C > 0, e.g. cmor8.0-1.0");
        let rest = s.strip_prefix("cmor").ok_or_else(bad)?;
        let (b, c) = rest.split_once('-').ok_or_else(bad)?;
        let (bandwidth, center) = (
            b.parse::<f64>().map_err(|_| bad())?,
            c.parse::<f64>().map_err(|_| bad())?,
        );
        if !(bandwidth > 0.0 && center > 0.0 && bandwidth.is_finite() && center.is_finite()) {
            return Err(bad());
        }
        Ok(Morlet { bandwidth, center })
    }
}

impl std::fmt::Display for Morlet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cmor{:?}-{:?}", self.bandwidth, self.center)
    }
}

/// Edge handling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Circular transform of the signal as it is.
    None,
    /// Mirror the signal about its end samples (numpy `reflect`).
    Reflect,
}

/// `n` frequencies from `fmin` to `fmax` inclusive, geometric (`log`) or linear, ascending.
pub fn frequency_grid(fmin: f64, fmax: f64, n: usize, log: bool) -> Vec<f64> {
    let mut out = Vec::new();
    frequency_grid_into(fmin, fmax, n, log, &mut out);
    out
}

/// [`frequency_grid`] into `out` (its buffer reused).
pub fn frequency_grid_into(fmin: f64, fmax: f64, n: usize, log: bool, out: &mut Vec<f64>) {
    out.clear();
    if n == 1 {
        out.push(fmin);
        return;
    }
    out.extend((0..n).map(|i| {
        let u = i as f64 / (n - 1) as f64;
        if log {
            fmin * (fmax / fmin).powf(u)
        } else {
            fmin + (fmax - fmin) * u
        }
    }));
}

/// Errors building a CWT plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CwtError {
    #[error("signal length must be >= 2 samples, got {0}")]
    Length(usize),
    #[error("rate must be > 0 Hz, got {0}")]
    Rate(f64),
    #[error("frequency {freq} Hz is outside (0, {nyquist}] Hz (Nyquist at the given rate)")]
    Frequency { freq: f64, nyquist: f64 },
    #[error("at least one frequency is needed")]
    NoFrequencies,
    #[error("frequency {freq} Hz is too low for a {n}-sample signal: its wavelet spans {span} samples, more than {max} (raise the lowest frequency or pad none)")]
    TooLow {
        freq: f64,
        n: usize,
        span: usize,
        max: usize,
    },
}

/// Longest padded row a plan accepts, in multiples of the signal: a wavelet far longer than the
/// signal reads nothing but padding, and its FFT would take memory out of all proportion.
pub const MAX_PAD_FACTOR: usize = 16;

/// One row's filter: weights over a contiguous band of FFT bins of its group's length.
#[derive(Debug, Clone)]
struct Band<T> {
    group: usize,
    first_bin: usize,
    weights: Vec<T>,
    /// The row's envelope transform ([`CwtPlan::envelope_means_and_thumbnail`]): an index
    /// into the plan's `short_iffts`, and every how many samples of the padded row it lands
    /// (`usize::MAX`: none shorter than the row, the full row is used).
    envelope: usize,
    envelope_step: usize,
    /// The row's short transform for [`CwtPlan::magnitudes`]: an index into `short_iffts` of
    /// the shortest power of two holding the band's bins that divides the padded length
    /// (`usize::MAX`: none shorter than the row).
    short: usize,
}

/// The envelope of a row is sampled at least every this many samples (about 2 ms at 8192 Hz):
/// several points in each of a thumbnail's columns, and well above the envelope's bandwidth.
const ENVELOPE_STEP: usize = 16;

/// Rows sharing one padded length: the signal reflected to `n_fft` samples, `pad` before it.
struct Group<T: FftNum> {
    n_fft: usize,
    pad: usize,
    fft: Arc<dyn Fft<T>>,
    ifft: Arc<dyn Fft<T>>,
}

/// A CWT planned for one signal length, rate, frequency grid, wavelet and padding.
pub struct CwtPlan<T: FftNum> {
    n: usize,
    rate_hz: f64,
    freqs: Vec<f64>,
    wavelet: Morlet,
    padding: Padding,
    groups: Vec<Group<T>>,
    bands: Vec<Band<T>>,
    /// Rows a re-plan to fewer frequencies left over (their buffers serve the next one).
    spare_bands: Vec<Band<T>>,
    /// The rows' envelope and short-transform lengths and their inverse FFTs.
    short_iffts: Vec<(usize, Arc<dyn Fft<T>>)>,
    /// The short transforms' twiddle tables, (padded length, m; 0 for the base table), and
    /// their bytes.
    short_tables: Vec<(usize, usize)>,
    short_bytes: usize,
    coi: Vec<usize>,
}

impl<T: FftNum> std::fmt::Debug for CwtPlan<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CwtPlan")
            .field("n", &self.n)
            .field("groups", &self.groups.len())
            .field("freqs", &self.freqs.len())
            .field("wavelet", &self.wavelet)
            .finish()
    }
}

/// Working buffers for [`CwtPlan`]; contents on entry never matter.
#[derive(Debug, Clone)]
pub struct CwtScratch<T> {
    spectrum: Vec<Complex<T>>,
    row: Vec<Complex<T>>,
    fft: Vec<Complex<T>>,
    /// A short-transform row's weighted bins, its magnitudes before and after reordering.
    band: Vec<Complex<T>>,
    mags: Vec<T>,
    ordered: Vec<T>,
    /// Twiddles of the short transforms, by (padded length, short length): built on first
    /// use, so only callers of [`CwtPlan::magnitudes`] hold them.
    twiddles: Vec<Twiddles<T>>,
}

impl<T: FftNum> Default for CwtScratch<T> {
    fn default() -> Self {
        CwtScratch {
            spectrum: Vec::new(),
            row: Vec::new(),
            fft: Vec::new(),
            band: Vec::new(),
            mags: Vec::new(),
            ordered: Vec::new(),
            twiddles: Vec::new(),
        }
    }
}

/// `w[r * m + k] = exp(2 pi i r k / n_fft)` for `r < n_fft / m`, `k < m` (`m == 0`: the base
/// table `exp(2 pi i j / n_fft)`, `j < n_fft`, they are read from).
#[derive(Debug, Clone)]
struct Twiddles<T> {
    n_fft: usize,
    m: usize,
    w: Vec<Complex<T>>,
}

/// A plan's short transforms' twiddle tables take at most this many bytes (a table holds one
/// complex value per sample of its padded length; 2.5 MB for 256 rows over 32768 f32 samples
/// unpadded); rows past it take the full-length transform. A scratch keeps up to twice this
/// before it starts its cache again, so one plan's tables always fit.
const MAX_TWIDDLE_BYTES: usize = 32 << 20;

/// The twiddle table for (`n_fft`, `m`) from `cache`, built if missing.
fn twiddles<T: FftNum>(cache: &mut Vec<Twiddles<T>>, n_fft: usize, m: usize) -> &[Complex<T>] {
    let find =
        |cache: &[Twiddles<T>], m: usize| cache.iter().position(|t| t.n_fft == n_fft && t.m == m);
    if let Some(i) = find(cache, m) {
        return &cache[i].w;
    }
    let bytes = |t: &Twiddles<T>| t.w.len() * std::mem::size_of::<Complex<T>>();
    if cache.iter().map(bytes).sum::<usize>() + 2 * n_fft * std::mem::size_of::<Complex<T>>()
        > 2 * MAX_TWIDDLE_BYTES
    {
        cache.clear();
    }
    let base = match find(cache, 0) {
        Some(i) => i,
        None => {
            let w = (0..n_fft)
                .map(|j| {
                    let (s, c) = (TAU * j as f64 / n_fft as f64).sin_cos();
                    Complex::new(T::from_f64(c).unwrap(), T::from_f64(s).unwrap())
                })
                .collect();
            cache.push(Twiddles { n_fft, m: 0, w });
            cache.len() - 1
        }
    };
    // r k < (n_fft / m) m = n_fft: the product is the index, no reduction needed.
    let w = (0..n_fft / m)
        .flat_map(|r| (0..m).map(move |k| r * k))
        .map(|j| cache[base].w[j])
        .collect();
    cache.push(Twiddles { n_fft, m, w });
    &cache[cache.len() - 1].w
}

/// `dst[c * rows + r] = src[r * cols + c]`: eight rows at a time are read as eight streams
/// and written as runs of eight.
fn transpose<T: Copy>(src: &[T], rows: usize, cols: usize, dst: &mut [T]) {
    const RUN: usize = 8;
    assert!(src.len() == rows * cols && dst.len() == rows * cols);
    let mut r0 = 0;
    while r0 + RUN <= rows {
        let s: [&[T]; RUN] = std::array::from_fn(|j| &src[(r0 + j) * cols..(r0 + j + 1) * cols]);
        for (c, d) in dst.chunks_exact_mut(rows).enumerate() {
            let d = &mut d[r0..r0 + RUN];
            for j in 0..RUN {
                d[j] = s[j][c];
            }
        }
        r0 += RUN;
    }
    for r in r0..rows {
        for (c, &v) in src[r * cols..(r + 1) * cols].iter().enumerate() {
            dst[c * rows + r] = v;
        }
    }
}

/// `out[k] = a[k] b[k]`.
fn mul_into<T: Float + 'static>(a: &[Complex<T>], b: &[Complex<T>], out: &mut [Complex<T>]) {
    assert!(a.len() == out.len() && b.len() == out.len());
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
        && std::arch::is_x86_feature_detected!("avx")
    {
        // SAFETY: T is f32 (checked just above), so the slices are Complex<f32> data of the
        // same lengths; the CPU has AVX (checked).
        unsafe {
            let f = |v: &[Complex<T>]| {
                std::slice::from_raw_parts(v.as_ptr().cast::<Complex<f32>>(), v.len())
            };
            let o =
                std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<Complex<f32>>(), out.len());
            mul_into_avx(f(a), f(b), o);
        }
        return;
    }
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = x * y;
    }
}

/// [`mul_into`] of f32, four products a vector: `num_complex`'s operations (`re = ar br - ai bi`,
/// `im = ar bi + ai br`, no fused multiply-add), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn mul_into_avx(a: &[Complex<f32>], b: &[Complex<f32>], out: &mut [Complex<f32>]) {
    use std::arch::x86_64::*;
    let n = out.len();
    assert!(a.len() == n && b.len() == n);
    let (ap, bp, op) = (
        a.as_ptr().cast::<f32>(),
        b.as_ptr().cast::<f32>(),
        out.as_mut_ptr().cast::<f32>(),
    );
    let mut k = 0;
    while k + 4 <= n {
        // SAFETY: k + 4 <= n complex values, 8 floats from 2k, in all three slices.
        unsafe {
            let (x, y) = (
                _mm256_loadu_ps(ap.add(2 * k)),
                _mm256_loadu_ps(bp.add(2 * k)),
            );
            // (ar br, ai br) -+ (ai bi, ar bi): the even lanes subtract, the odd ones add.
            let p = _mm256_mul_ps(x, _mm256_moveldup_ps(y));
            let q = _mm256_mul_ps(_mm256_permute_ps::<0xB1>(x), _mm256_movehdup_ps(y));
            _mm256_storeu_ps(op.add(2 * k), _mm256_addsub_ps(p, q));
        }
        k += 4;
    }
    for k in k..n {
        out[k] = a[k] * b[k];
    }
}

/// `dst[c * rows + r] = |src[r * cols + c]|`; `tmp` is scratch.
fn abs_transposed<T: Float + 'static>(
    src: &[Complex<T>],
    rows: usize,
    cols: usize,
    dst: &mut [T],
    tmp: &mut Vec<T>,
) {
    assert!(src.len() == rows * cols && dst.len() == rows * cols);
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
        && rows.is_multiple_of(8)
        && cols.is_multiple_of(8)
        && std::arch::is_x86_feature_detected!("avx")
    {
        // SAFETY: T is f32 (checked just above), so both slices are f32 data of the same
        // lengths; the CPU has AVX (checked).
        unsafe {
            let src = std::slice::from_raw_parts(src.as_ptr().cast::<Complex<f32>>(), src.len());
            let dst = std::slice::from_raw_parts_mut(dst.as_mut_ptr().cast::<f32>(), dst.len());
            abs_transposed_avx(src, rows, cols, dst);
        }
        return;
    }
    tmp.resize(src.len(), T::zero());
    abs_into(src, tmp);
    transpose(tmp, rows, cols, dst);
}

/// [`abs_transposed`] of f32 in 8 x 8 blocks of AVX registers (the same IEEE operations as
/// [`abs_into`], so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn abs_transposed_avx(src: &[Complex<f32>], rows: usize, cols: usize, dst: &mut [f32]) {
    use std::arch::x86_64::*;
    assert!(
        src.len() == rows * cols
            && dst.len() == rows * cols
            && rows.is_multiple_of(8)
            && cols.is_multiple_of(8)
    );
    // The even/odd shuffles leave a block row's magnitudes in this order of columns.
    const ORDER: [usize; 8] = [0, 1, 4, 5, 2, 3, 6, 7];
    let (sp, dp) = (src.as_ptr().cast::<f32>(), dst.as_mut_ptr());
    for c0 in (0..cols).step_by(8) {
        for r0 in (0..rows).step_by(8) {
            // SAFETY: r0 + 7 < rows and c0 + 7 < cols, so the 8 complex values read per row and
            // the 8 floats written per column are inside the slices (lengths asserted).
            unsafe {
                let m: [__m256; 8] = std::array::from_fn(|j| {
                    let p = sp.add(2 * ((r0 + j) * cols + c0));
                    let (a, b) = (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)));
                    let (re, im) = (
                        _mm256_shuffle_ps::<0x88>(a, b),
                        _mm256_shuffle_ps::<0xDD>(a, b),
                    );
                    _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(re, re), _mm256_mul_ps(im, im)))
                });
                let t0 = _mm256_unpacklo_ps(m[0], m[1]);
                let t1 = _mm256_unpackhi_ps(m[0], m[1]);
                let t2 = _mm256_unpacklo_ps(m[2], m[3]);
                let t3 = _mm256_unpackhi_ps(m[2], m[3]);
                let t4 = _mm256_unpacklo_ps(m[4], m[5]);
                let t5 = _mm256_unpackhi_ps(m[4], m[5]);
                let t6 = _mm256_unpacklo_ps(m[6], m[7]);
                let t7 = _mm256_unpackhi_ps(m[6], m[7]);
                let u = [
                    _mm256_shuffle_ps::<0x44>(t0, t2),
                    _mm256_shuffle_ps::<0xEE>(t0, t2),
                    _mm256_shuffle_ps::<0x44>(t1, t3),
                    _mm256_shuffle_ps::<0xEE>(t1, t3),
                    _mm256_shuffle_ps::<0x44>(t4, t6),
                    _mm256_shuffle_ps::<0xEE>(t4, t6),
                    _mm256_shuffle_ps::<0x44>(t5, t7),
                    _mm256_shuffle_ps::<0xEE>(t5, t7),
                ];
                for i in 0..4 {
                    _mm256_storeu_ps(
                        dp.add((c0 + ORDER[i]) * rows + r0),
                        _mm256_permute2f128_ps::<0x20>(u[i], u[i + 4]),
                    );
                    _mm256_storeu_ps(
                        dp.add((c0 + ORDER[i + 4]) * rows + r0),
                        _mm256_permute2f128_ps::<0x31>(u[i], u[i + 4]),
                    );
                }
            }
        }
    }
}

/// |z| of each value. Not Complex::norm: libm's hypot guards an overflow these values cannot
/// reach and costs as much as the inverse FFT.
#[inline]
fn abs_into<T: Float>(row: &[Complex<T>], out: &mut [T]) {
    for (o, c) in out.iter_mut().zip(row) {
        *o = (c.re * c.re + c.im * c.im).sqrt();
    }
}

/// Smallest length of the form 2^a, 3 2^a, 5 2^a or 15 2^a at or above `n`: the sizes rustfft runs
/// fastest (a power of three near 2^16 is slower than a larger power of two).
fn fast_len(n: usize) -> usize {
    [1usize, 3, 5, 15]
        .iter()
        .map(|&m| {
            let mut p = m;
            while p < n {
                p *= 2;
            }
            p
        })
        .min()
        .unwrap()
}

impl<T: FftNum + Float> CwtPlan<T> {
    /// Plan the CWT of `n`-sample signals at `rate_hz` on `freqs_hz` (any order; rows follow it).
    ///
    /// # Errors
    /// [`CwtError`] for an empty grid, a frequency outside (0, Nyquist], a bad length or rate.
    pub fn new(
        n: usize,
        rate_hz: f64,
        freqs_hz: &[f64],
        wavelet: Morlet,
        padding: Padding,
        planner: &mut FftPlanner<T>,
    ) -> Result<Self, CwtError> {
        let mut plan = CwtPlan {
            n: 0,
            rate_hz: 0.0,
            freqs: Vec::new(),
            wavelet,
            padding,
            groups: Vec::new(),
            bands: Vec::new(),
            spare_bands: Vec::new(),
            short_iffts: Vec::new(),
            short_tables: Vec::new(),
            short_bytes: 0,
            coi: Vec::new(),
        };
        plan.replan(n, rate_hz, freqs_hz, wavelet, padding, planner)?;
        Ok(plan)
    }

    /// True when the plan is for exactly these parameters (then [`CwtPlan::replan`] is a no-op).
    pub fn is_for(
        &self,
        n: usize,
        rate_hz: f64,
        freqs_hz: &[f64],
        wavelet: Morlet,
        padding: Padding,
    ) -> bool {
        self.n == n
            && self.rate_hz == rate_hz
            && self.freqs == freqs_hz
            && self.wavelet == wavelet
            && self.padding == padding
    }

    /// Re-plan in place for new parameters, as [`CwtPlan::new`] would, reusing the plan's
    /// buffers (a worker re-plans whenever the speed moves; with `planner` holding the FFT
    /// lengths already, that allocates nothing once the buffers have grown). On error the plan
    /// is left empty of rows.
    ///
    /// # Errors
    /// As [`CwtPlan::new`].
    pub fn replan(
        &mut self,
        n: usize,
        rate_hz: f64,
        freqs_hz: &[f64],
        wavelet: Morlet,
        padding: Padding,
        planner: &mut FftPlanner<T>,
    ) -> Result<(), CwtError> {
        if self.is_for(n, rate_hz, freqs_hz, wavelet, padding) {
            return Ok(());
        }
        self.n = 0;
        self.freqs.clear();
        self.groups.clear();
        self.short_iffts.clear();
        self.short_tables.clear();
        self.short_bytes = 0;
        self.coi.clear();
        self.spare_bands.append(&mut self.bands);
        if n < 2 {
            return Err(CwtError::Length(n));
        }
        if !(rate_hz > 0.0 && rate_hz.is_finite()) {
            return Err(CwtError::Rate(rate_hz));
        }
        if freqs_hz.is_empty() {
            return Err(CwtError::NoFrequencies);
        }
        let nyquist = rate_hz / 2.0;
        if let Some(&freq) = freqs_hz.iter().find(|&&f| !(f > 0.0 && f <= nyquist)) {
            return Err(CwtError::Frequency { freq, nyquist });
        }
        if padding == Padding::Reflect {
            let fmin = freqs_hz.iter().copied().fold(f64::INFINITY, f64::min);
            let span = (2.0 * PAD_SIGMAS * wavelet.sigma_t(fmin) * rate_hz).ceil();
            let max = MAX_PAD_FACTOR * n;
            if !(span <= max as f64) {
                return Err(CwtError::TooLow {
                    freq: fmin,
                    n,
                    span: span.min(usize::MAX as f64) as usize,
                    max,
                });
            }
        }
        let omega0 = wavelet.omega0();
        // Rows with equal padded lengths share a group. The weights' buffers are the previous
        // plan's (moved to `spare_bands` above).
        let groups = &mut self.groups;
        let mut spare = std::mem::take(&mut self.spare_bands);
        let mut bands = std::mem::take(&mut self.bands);
        for &fc in freqs_hz {
            let (n_fft, pad) = match padding {
                Padding::None => (n, 0),
                Padding::Reflect => {
                    let pad = (PAD_SIGMAS * wavelet.sigma_t(fc) * rate_hz).ceil() as usize;
                    let n_fft = fast_len(n + 2 * pad);
                    // The extra length is split between the ends so the wrap lies far from the data.
                    (n_fft, (n_fft - n) / 2)
                }
            };
            let group = match groups.iter().position(|g| g.n_fft == n_fft) {
                Some(g) => g,
                None => {
                    groups.push(Group {
                        n_fft,
                        pad,
                        fft: planner.plan_fft_forward(n_fft),
                        ifft: planner.plan_fft_inverse(n_fft),
                    });
                    groups.len() - 1
                }
            };
            let df = rate_hz / n_fft as f64;
            let half = n_fft / 2;
            let lo = fc * (1.0 - BAND_SIGMAS / omega0);
            let hi = fc * (1.0 + BAND_SIGMAS / omega0);
            let first = ((lo / df).ceil().max(1.0) as usize).min(half);
            let last = ((hi / df).floor() as usize).min(half);
            // 2 for the analytic signal, 1/n_fft for rustfft's unnormalised inverse.
            let scale = 2.0 / n_fft as f64;
            let mut weights = spare.pop().map(|b| b.weights).unwrap_or_default();
            weights.clear();
            weights.extend((first..=last.max(first)).map(|j| {
                let u = omega0 * (j as f64 * df / fc - 1.0);
                T::from_f64(scale * (-0.5 * u * u).exp()).unwrap()
            }));
            // The envelope: the row's bins moved to baseband in a power-of-two transform that
            // holds them all and divides the padded length, sampled at least every
            // ENVELOPE_STEP samples.
            let len = weights.len();
            let want = len
                .next_power_of_two()
                .max((n_fft / ENVELOPE_STEP).next_power_of_two());
            let mut short_ifft = |m: usize| {
                if m < n_fft && n_fft % m == 0 {
                    Some(match self.short_iffts.iter().position(|e| e.0 == m) {
                        Some(e) => e,
                        None => {
                            self.short_iffts.push((m, planner.plan_fft_inverse(m)));
                            self.short_iffts.len() - 1
                        }
                    })
                } else {
                    None
                }
            };
            let (envelope, envelope_step) =
                short_ifft(want).map_or((usize::MAX, 1), |e| (e, n_fft / want));
            // A short transform if its twiddle tables (the length's base table and this m's) fit
            // the plan's budget: decided here, so which rows take it depends on the plan alone.
            let m = len.next_power_of_two();
            let tables = [(n_fft, 0), (n_fft, m)];
            let need = tables
                .iter()
                .filter(|k| !self.short_tables.contains(k))
                .count()
                * n_fft
                * std::mem::size_of::<Complex<T>>();
            let short = match (self.short_bytes + need <= MAX_TWIDDLE_BYTES)
                .then(|| short_ifft(m))
                .flatten()
            {
                Some(e) => {
                    for k in tables {
                        if !self.short_tables.contains(&k) {
                            self.short_tables.push(k);
                        }
                    }
                    self.short_bytes += need;
                    e
                }
                None => usize::MAX,
            };
            bands.push(Band {
                group,
                first_bin: first,
                weights,
                envelope,
                envelope_step,
                short,
            });
        }
        self.bands = bands;
        self.spare_bands = spare;
        self.coi.extend(
            freqs_hz
                .iter()
                .map(|&f| (2f64.sqrt() * wavelet.sigma_t(f) * rate_hz).ceil() as usize),
        );
        self.freqs.extend_from_slice(freqs_hz);
        (self.n, self.rate_hz, self.wavelet, self.padding) = (n, rate_hz, wavelet, padding);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.n
    }
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    pub fn freqs(&self) -> &[f64] {
        &self.freqs
    }
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
    pub fn wavelet(&self) -> Morlet {
        self.wavelet
    }
    pub fn padding(&self) -> Padding {
        self.padding
    }
    /// Longest transform length, padding included.
    pub fn fft_len(&self) -> usize {
        self.groups.iter().map(|g| g.n_fft).max().unwrap_or(self.n)
    }

    /// Transform lengths in use (one forward FFT each per call).
    pub fn fft_lens(&self) -> Vec<usize> {
        self.groups.iter().map(|g| g.n_fft).collect()
    }
    /// Edge-affected samples at each end, per row.
    pub fn coi_samples(&self) -> &[usize] {
        &self.coi
    }
    /// Samples of row `k` outside the cone of influence (empty when the cone covers the window).
    pub fn valid_range(&self, k: usize) -> std::ops::Range<usize> {
        let c = self.coi[k];
        if 2 * c >= self.n {
            0..0
        } else {
            c..self.n - c
        }
    }

    /// Transform `x`, handing each complex row (of `n` samples, padding removed) to `sink`.
    ///
    /// # Panics
    /// If `x.len()` is not the planned length.
    pub fn transform<F: FnMut(usize, &[Complex<T>])>(
        &self,
        x: &[f64],
        scratch: &mut CwtScratch<T>,
        mut sink: F,
    ) {
        assert_eq!(x.len(), self.n, "signal length differs from the plan");
        for (gi, g) in self.groups.iter().enumerate() {
            self.forward(g, x, scratch);
            for (k, band) in self.bands.iter().enumerate().filter(|(_, b)| b.group == gi) {
                self.row_into(g, band, scratch);
                sink(k, &scratch.row[g.pad..g.pad + self.n]);
            }
        }
    }

    /// Magnitudes into `out`, row-major `[freqs, n]`.
    ///
    /// # Panics
    /// If `x.len()` is not the planned length or `out.len() != freqs * n`.
    ///
    /// A row whose band fits a power of two `m` shorter than its padded length `n_fft` is
    /// computed as `n_fft / m` inverse transforms of `m` points (the output's residues modulo
    /// `n_fft / m`, each from the band's bins times its twiddles, moved to 0 Hz, which leaves
    /// |W| unchanged), then reordered: the same sums as the full inverse FFT, to rounding, in
    /// transforms that fit L1.
    pub fn magnitudes(&self, x: &[f64], out: &mut [T], scratch: &mut CwtScratch<T>) {
        assert_eq!(x.len(), self.n, "signal length differs from the plan");
        assert_eq!(
            out.len(),
            self.freqs.len() * self.n,
            "output must hold freqs x n values"
        );
        let n = self.n;
        for (gi, g) in self.groups.iter().enumerate() {
            self.forward(g, x, scratch);
            for (k, band) in self.bands.iter().enumerate().filter(|(_, b)| b.group == gi) {
                let out = &mut out[k * n..(k + 1) * n];
                if band.short == usize::MAX {
                    self.row_into(g, band, scratch);
                    abs_into(&scratch.row[g.pad..g.pad + n], out);
                } else {
                    self.short_row_magnitudes(g, band, out, scratch);
                }
            }
        }
    }

    /// [`CwtPlan::magnitudes`] of one row through its short transforms: with `p = n_fft / m`,
    /// padded sample `t = q p + r` of the row is `sum_k b_k exp(2 pi i k r / n_fft) exp(2 pi i k q
    /// / m)` over the band's weighted bins `b_k` (`k < m`, zero past the band), an `m`-point
    /// inverse FFT for each residue `r`.
    fn short_row_magnitudes(
        &self,
        g: &Group<T>,
        band: &Band<T>,
        out: &mut [T],
        s: &mut CwtScratch<T>,
    ) {
        let zero = Complex::new(T::zero(), T::zero());
        let (m, ifft) = &self.short_iffts[band.short];
        let (m, nf, len) = (*m, g.n_fft, band.weights.len());
        let p = nf / m;
        let end = band.first_bin + len;
        s.band.clear();
        s.band.extend(
            s.spectrum[band.first_bin..end]
                .iter()
                .zip(&band.weights)
                .map(|(x, &w)| *x * w),
        );
        let tw = twiddles(&mut s.twiddles, nf, m);
        // Every value is written: no clear of the row first.
        s.row.resize(nf, zero);
        for (chunk, tw) in s.row[..nf].chunks_exact_mut(m).zip(tw.chunks_exact(m)) {
            let (head, tail) = chunk.split_at_mut(len);
            mul_into(&s.band, &tw[..len], head);
            tail.fill(zero);
        }
        s.fft
            .resize(ifft.get_inplace_scratch_len().max(s.fft.len()), zero);
        ifft.process_with_scratch(&mut s.row[..nf], &mut s.fft);
        // row[r m + q] is padded sample q p + r.
        if g.pad == 0 && nf == self.n {
            abs_transposed(&s.row[..nf], p, m, out, &mut s.mags);
        } else {
            s.ordered.resize(nf, T::zero());
            abs_transposed(&s.row[..nf], p, m, &mut s.ordered, &mut s.mags);
            out.copy_from_slice(&s.ordered[g.pad..g.pad + self.n]);
        }
    }

    /// Mean |W| of each row over its samples outside the cone of influence (NaN where none).
    pub fn row_mean_abs(&self, x: &[f64], scratch: &mut CwtScratch<T>) -> Vec<f64> {
        let mut means = Vec::new();
        self.row_mean_abs_into(x, &mut means, scratch);
        means
    }

    /// [`CwtPlan::row_mean_abs`] into `means` (its buffer reused).
    pub fn row_mean_abs_into(&self, x: &[f64], means: &mut Vec<f64>, scratch: &mut CwtScratch<T>) {
        means.clear();
        means.resize(self.freqs.len(), f64::NAN);
        self.transform(x, scratch, |k, row| {
            let r = self.valid_range(k);
            if !r.is_empty() {
                let len = r.len() as f64;
                means[k] = row[r]
                    .iter()
                    .map(|c| (c.re * c.re + c.im * c.im).sqrt().to_f64().unwrap())
                    .sum::<f64>()
                    / len;
            }
        });
    }

    /// In one pass over the rows: [`CwtPlan::row_mean_abs`] into `means` and the largest |W|
    /// of each of `cols` column blocks into `thumb` (row-major `[freqs, cols]`, what
    /// `plot::downsample_rows` makes of [`CwtPlan::magnitudes`]), without the `[freqs, n]`
    /// matrix. The daemon's rotor-band spectrum and scalogram thumbnail.
    pub fn mean_abs_and_thumbnail(
        &self,
        x: &[f64],
        cols: usize,
        means: &mut Vec<f64>,
        thumb: &mut Vec<T>,
        scratch: &mut CwtScratch<T>,
    ) {
        let (n, cols) = (self.n, cols.min(self.n).max(1));
        means.clear();
        means.resize(self.freqs.len(), f64::NAN);
        thumb.clear();
        thumb.resize(self.freqs.len() * cols, T::zero());
        self.transform(x, scratch, |k, row| {
            let r = self.valid_range(k);
            if !r.is_empty() {
                let len = r.len() as f64;
                means[k] = row[r]
                    .iter()
                    .map(|c| (c.re * c.re + c.im * c.im).sqrt().to_f64().unwrap())
                    .sum::<f64>()
                    / len;
            }
            for c in 0..cols {
                let (a, b) = (c * n / cols, ((c + 1) * n / cols).max(c * n / cols + 1));
                thumb[k * cols + c] = row[a..b]
                    .iter()
                    .fold(T::zero(), |m, z| m.max((z.re * z.re + z.im * z.im).sqrt()));
            }
        });
    }

    /// [`CwtPlan::mean_abs_and_thumbnail`] (with `cols` 0: [`CwtPlan::row_mean_abs`] alone) from
    /// each row's envelope instead of the row: |W| does not change when the row's band is
    /// moved to 0 Hz, and there it fits a transform of a power of two that holds the band's
    /// bins, sampled every `envelope_step` samples (at most 16) instead of every one. The
    /// magnitudes are the row's at those samples, to rounding; the means are over the samples
    /// inside the valid range, a column's maximum over those in its block (the one at or
    /// before its middle when none is). What the daemon reads of the spectra's rows, at a
    /// 16th of the inverse transforms' length or less.
    pub fn envelope_means_and_thumbnail(
        &self,
        x: &[f64],
        cols: usize,
        means: &mut Vec<f64>,
        thumb: &mut Vec<T>,
        scratch: &mut CwtScratch<T>,
    ) {
        assert_eq!(x.len(), self.n, "signal length differs from the plan");
        let n = self.n;
        let cols = if cols == 0 { 0 } else { cols.min(n) };
        means.clear();
        means.resize(self.freqs.len(), f64::NAN);
        thumb.clear();
        thumb.resize(self.freqs.len() * cols, T::zero());
        for (gi, g) in self.groups.iter().enumerate() {
            self.forward(g, x, scratch);
            for (k, band) in self.bands.iter().enumerate().filter(|(_, b)| b.group == gi) {
                let step = band.envelope_step;
                if band.envelope == usize::MAX {
                    self.row_into(g, band, scratch);
                } else {
                    let (m, ifft) = &self.short_iffts[band.envelope];
                    let m = *m;
                    scratch.row.clear();
                    scratch.row.resize(m, Complex::new(T::zero(), T::zero()));
                    let end = band.first_bin + band.weights.len();
                    for ((o, x), &w) in scratch
                        .row
                        .iter_mut()
                        .zip(&scratch.spectrum[band.first_bin..end])
                        .zip(&band.weights)
                    {
                        *o = *x * w;
                    }
                    scratch.fft.resize(
                        ifft.get_inplace_scratch_len().max(scratch.fft.len()),
                        Complex::new(T::zero(), T::zero()),
                    );
                    ifft.process_with_scratch(&mut scratch.row, &mut scratch.fft);
                }
                let row = &scratch.row;
                // |W| at the grid sample at or before unpadded sample t.
                let at = |t: usize| {
                    let z = row[(t + g.pad) / step];
                    (z.re * z.re + z.im * z.im).sqrt()
                };
                // The first grid sample at or after t, as an unpadded sample index.
                let ceil = |t: usize| (t + g.pad).div_ceil(step) * step - g.pad;
                let r = self.valid_range(k);
                if !r.is_empty() {
                    let (mut sum, mut count) = (0.0, 0usize);
                    let mut t = ceil(r.start);
                    while t < r.end {
                        sum += at(t).to_f64().unwrap();
                        count += 1;
                        t += step;
                    }
                    means[k] = if count > 0 {
                        sum / count as f64
                    } else {
                        at((r.start + r.end) / 2).to_f64().unwrap()
                    };
                }
                for c in 0..cols {
                    let (a, b) = (c * n / cols, ((c + 1) * n / cols).max(c * n / cols + 1));
                    let mut t = ceil(a);
                    // No grid sample inside the block: the one at or before its middle.
                    let mut most = if t >= b { at((a + b) / 2) } else { T::zero() };
                    while t < b {
                        most = most.max(at(t));
                        t += step;
                    }
                    thumb[k * cols + c] = most;
                }
            }
        }
    }

    fn forward(&self, g: &Group<T>, x: &[f64], s: &mut CwtScratch<T>) {
        let (n, pad, nf) = (self.n, g.pad, g.n_fft);
        s.spectrum.clear();
        s.spectrum.resize(nf, Complex::new(T::zero(), T::zero()));
        // The whole buffer holds the reflected continuation (no zero tail, whose step a wide
        // low-omega0 filter would feel everywhere).
        for (i, v) in s.spectrum.iter_mut().enumerate() {
            let src = if pad == 0 && nf == n {
                i
            } else {
                reflect_index(i as isize - pad as isize, n)
            };
            *v = Complex::new(T::from_f64(x[src]).unwrap(), T::zero());
        }
        let need = g
            .fft
            .get_inplace_scratch_len()
            .max(g.ifft.get_inplace_scratch_len());
        s.fft.resize(need, Complex::new(T::zero(), T::zero()));
        g.fft.process_with_scratch(&mut s.spectrum, &mut s.fft);
    }

    fn row_into(&self, g: &Group<T>, band: &Band<T>, s: &mut CwtScratch<T>) {
        s.row.clear();
        s.row.resize(g.n_fft, Complex::new(T::zero(), T::zero()));
        let end = band.first_bin + band.weights.len();
        for ((o, x), &w) in s.row[band.first_bin..end]
            .iter_mut()
            .zip(&s.spectrum[band.first_bin..end])
            .zip(&band.weights)
        {
            *o = *x * w;
        }
        g.ifft.process_with_scratch(&mut s.row, &mut s.fft);
    }
}

/// numpy `reflect` index into `0..n` for any integer position (repeated reflection).
fn reflect_index(i: isize, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let period = 2 * (n as isize - 1);
    let mut j = i.rem_euclid(period);
    if j >= n as isize {
        j = period - j;
    }
    j as usize
}

/// Slow reference: direct convolution with the full complex Morlet (negative-frequency tail
/// included), amplitude-true, at samples `bs` of row frequency `freq_hz`. Outside the signal it
/// is extended circularly (`Padding::None`) or by repeated reflection (`Padding::Reflect`).
pub fn direct_cwt(
    x: &[f64],
    rate_hz: f64,
    freq_hz: f64,
    wavelet: Morlet,
    padding: Padding,
    bs: &[usize],
) -> Vec<Complex<f64>> {
    let sigma = wavelet.sigma_t(freq_hz) * rate_hz; // samples
    let norm = 2.0 / (sigma * (TAU).sqrt());
    let w = TAU * freq_hz / rate_hz;
    let reach = (10.0 * sigma).ceil() as isize;
    bs.iter()
        .map(|&b| {
            let mut acc = Complex::new(0.0, 0.0);
            for n in b as isize - reach..b as isize + reach + 1 {
                let d = (n - b as isize) as f64;
                let g = (-0.5 * d * d / (sigma * sigma)).exp();
                let i = match padding {
                    Padding::None => n.rem_euclid(x.len() as isize) as usize,
                    Padding::Reflect => reflect_index(n, x.len()),
                };
                acc += Complex::from_polar(x[i] * g, -w * d);
            }
            acc * norm
        })
        .collect()
}

/// Interpolated ridge amplitude at `freq_hz` from magnitudes `mags` over the grid `freqs`
/// (ascending). For a tone the Morlet profile across rows is a Gaussian in 1/f, so a parabola
/// through ln|W| at the three nearest rows, in 1/f, recovers the peak exactly; reading the
/// nearest row instead is low by `1 - exp(-(omega0 d)^2 / 2)` at a relative offset d.
///
/// Returns `None` outside the grid or when a neighbour is zero.
pub fn ridge_amplitude(freqs: &[f64], mags: &[f64], freq_hz: f64) -> Option<f64> {
    if freqs.len() < 3 || freq_hz < freqs[0] || freq_hz > freqs[freqs.len() - 1] {
        return None;
    }
    let nearest = (0..freqs.len()).min_by(|&a, &b| {
        (freqs[a] - freq_hz)
            .abs()
            .total_cmp(&(freqs[b] - freq_hz).abs())
    })?;
    let c = nearest.clamp(1, freqs.len() - 2);
    let (v0, v1, v2) = (1.0 / freqs[c - 1], 1.0 / freqs[c], 1.0 / freqs[c + 1]);
    let (y0, y1, y2) = (mags[c - 1].ln(), mags[c].ln(), mags[c + 1].ln());
    if !(y0.is_finite() && y1.is_finite() && y2.is_finite()) {
        return None;
    }
    // Lagrange parabola through (v, y) evaluated at v = 1/f.
    let v = 1.0 / freq_hz;
    let l0 = (v - v1) * (v - v2) / ((v0 - v1) * (v0 - v2));
    let l1 = (v - v0) * (v - v2) / ((v1 - v0) * (v1 - v2));
    let l2 = (v - v0) * (v - v1) / ((v2 - v0) * (v2 - v1));
    Some((l0 * y0 + l1 * y1 + l2 * y2).exp())
}

/// The relative amount a tone is read low at the nearest row of a grid with relative step
/// `step` when it falls half-way between rows, for a wavelet `omega0`.
pub fn half_step_loss(omega0: f64, step: f64) -> f64 {
    let d = step / 2.0;
    1.0 - (-0.5 * (omega0 * d).powi(2)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn sine(n: usize, fs: f64, f: f64, amp: f64, phase: f64) -> Vec<f64> {
        (0..n)
            .map(|i| amp * (TAU * f * i as f64 / fs + phase).sin())
            .collect()
    }

    #[test]
    fn one_pass_means_and_thumbnail_equal_the_two_full_passes() {
        let (n, fs) = (8192, 8192.0);
        let x: Vec<f64> = sine(n, fs, 33.3, 1.0, 0.2)
            .iter()
            .zip(sine(n, fs, 66.6, 0.3, 1.0))
            .map(|(a, b)| a + b)
            .collect();
        let freqs = frequency_grid(8.0, 200.0, 48, true);
        let plan = CwtPlan::<f32>::new(
            n,
            fs,
            &freqs,
            Morlet::default(),
            Padding::Reflect,
            &mut FftPlanner::new(),
        )
        .unwrap();
        let mut s = CwtScratch::default();
        let want_means = plan.row_mean_abs(&x, &mut s);
        // The full rows' magnitudes (`magnitudes` takes short transforms, equal to rounding).
        let mut m = vec![0.0f32; freqs.len() * n];
        plan.transform(&x, &mut s, |k, row| {
            abs_into(row, &mut m[k * n..(k + 1) * n])
        });
        for cols in [256, 1000, n + 5] {
            // The slow reference: each column's largest magnitude over its block of samples.
            let c = cols.min(n);
            let want_thumb: Vec<f32> = (0..freqs.len() * c)
                .map(|i| {
                    let (k, j) = (i / c, i % c);
                    let (a, b) = (j * n / c, ((j + 1) * n / c).max(j * n / c + 1));
                    m[k * n + a..k * n + b]
                        .iter()
                        .fold(0.0f32, |acc, v| acc.max(*v))
                })
                .collect();
            let (mut means, mut thumb) = (Vec::new(), Vec::new());
            plan.mean_abs_and_thumbnail(&x, cols, &mut means, &mut thumb, &mut s);
            assert_eq!(thumb, want_thumb, "{cols} columns");
            assert_eq!(means.len(), want_means.len());
            assert!(means
                .iter()
                .zip(&want_means)
                .all(|(a, b)| a == b || (a.is_nan() && b.is_nan())));
        }
    }

    #[test]
    fn envelope_means_and_thumbnail_are_the_full_rows_read_every_few_samples() {
        let spec = crate::dsp::synth::RotorWindowSpec::default();
        let x = crate::dsp::synth::rotor_window(&spec, 3).signal;
        let (n, fs, f) = (spec.len, spec.rate_hz, spec.speed_hz);
        // The daemon's grid: 48 rows from 0.25X to 6X.
        let freqs = frequency_grid(0.25 * f, 6.0 * f, 48, true);
        let mut planner = FftPlanner::new();
        let plan = CwtPlan::<f32>::new(
            n,
            fs,
            &freqs,
            Morlet::default(),
            Padding::Reflect,
            &mut planner,
        )
        .unwrap();
        assert!(
            plan.bands.iter().all(|b| b.envelope != usize::MAX
                && b.envelope_step > 1
                && b.envelope_step <= ENVELOPE_STEP),
            "every row has a shorter envelope"
        );
        let mut s = CwtScratch::default();
        let (mut want_means, mut want_thumb, mut means, mut thumb) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        plan.mean_abs_and_thumbnail(&x, 256, &mut want_means, &mut want_thumb, &mut s);
        plan.envelope_means_and_thumbnail(&x, 256, &mut means, &mut thumb, &mut s);
        let worst_mean = means
            .iter()
            .zip(&want_means)
            .map(|(a, b)| (a / b - 1.0).abs())
            .fold(0.0, f64::max);
        let errs: Vec<String> = means
            .iter()
            .zip(&want_means)
            .map(|(a, b)| format!("{:.1e}", a / b - 1.0))
            .collect();
        // Where |W| beats (the rows under 1X, between the noise and 1X's skirt), a mean over
        // every 16th sample differs by up to a few 1e-3 (the sum's ends); elsewhere by 1e-4.
        assert!(worst_mean < 5e-3, "means off by {worst_mean}: {errs:?}");
        // A column's maximum over a subset of its samples: never above the full one (to
        // rounding), and what the image shows the same: within 1 % of its full scale (the
        // image's 8-bit steps are 0.4 %), the median pixel within 1 % of its own value.
        let peak = want_thumb.iter().copied().fold(0.0f32, f32::max);
        let mut rel: Vec<f64> = Vec::new();
        for (k, (a, b)) in thumb.iter().zip(&want_thumb).enumerate() {
            assert!(
                *a <= b * 1.0001 && b - a <= 0.01 * peak,
                "row {} column {}: {a} against {b} (full scale {peak})",
                k / 256,
                k % 256
            );
            rel.push((1.0 - a / b) as f64);
        }
        let median_rel = crate::dsp::stats::median(&mut rel);
        assert!(
            median_rel < 0.01,
            "median pixel {median_rel} below its full value"
        );
        // Means alone (the raw spectrum): the same means.
        plan.envelope_means_and_thumbnail(&x, 0, &mut want_means, &mut want_thumb, &mut s);
        assert!(want_thumb.is_empty() && want_means == means);
        // A plan whose length no power of two divides keeps the full rows, and reads them exactly.
        let wide = CwtPlan::<f32>::new(
            63,
            fs,
            &[2000.0, 3000.0],
            Morlet::from_omega0(3.0),
            Padding::None,
            &mut planner,
        )
        .unwrap();
        assert!(wide.bands.iter().all(|b| b.envelope == usize::MAX));
        let y: Vec<f64> = (0..63).map(|i| (0.3 * i as f64).sin()).collect();
        wide.mean_abs_and_thumbnail(&y, 8, &mut want_means, &mut want_thumb, &mut s);
        wide.envelope_means_and_thumbnail(&y, 8, &mut means, &mut thumb, &mut s);
        assert_eq!((means, thumb), (want_means, want_thumb));
    }

    #[test]
    fn wavelet_parameters_map_to_omega0() {
        let m: Morlet = "cmor8.0-1.0".parse().unwrap();
        assert!((m.omega0() - 4.0 * std::f64::consts::PI).abs() < 1e-12);
        assert!((Morlet::from_omega0(6.0).omega0() - 6.0).abs() < 1e-12);
        assert!("morlet".parse::<Morlet>().is_err() && "cmor-1-1".parse::<Morlet>().is_err());
        assert_eq!(m.to_string(), "cmor8.0-1.0");
    }

    #[test]
    fn unit_sine_reads_one_on_its_ridge() {
        let (n, fs) = (8192, 2048.0);
        let mut planner = FftPlanner::<f64>::new();
        for omega0 in [5.0, 4.0 * PI, 20.0] {
            let wav = Morlet::from_omega0(omega0);
            for f in [12.5, 40.0, 133.3, 500.0] {
                for pad in [Padding::Reflect, Padding::None] {
                    let x = sine(n, fs, f, 1.0, 0.4);
                    let plan = CwtPlan::new(n, fs, &[f], wav, pad, &mut planner).unwrap();
                    let m = plan.row_mean_abs(&x, &mut CwtScratch::default())[0];
                    assert!((m - 1.0).abs() < 0.01, "omega0 {omega0} f {f} {pad:?}: {m}");
                }
            }
        }
    }

    #[test]
    fn fft_equals_direct_convolution_outside_the_cone() {
        let (n, fs) = (4096, 1000.0);
        let mut rng = crate::dsp::rng::Rng::new(9);
        let x: Vec<f64> = (0..n)
            .map(|i| rng.gaussian() + (TAU * 37.0 * i as f64 / fs).sin())
            .collect();
        let mut planner = FftPlanner::<f64>::new();
        // omega0 >= 5: the dropped negative-frequency tail is below 4e-6.
        for omega0 in [5.0, 4.0 * PI] {
            let wav = Morlet::from_omega0(omega0);
            // Rows whose Gaussian band fits below Nyquist (f (1 + 6 / omega0) <= fs / 2).
            let freqs = [20.0, 61.0, 150.0, 220.0];
            for pad in [Padding::Reflect, Padding::None] {
                let plan = CwtPlan::new(n, fs, &freqs, wav, pad, &mut planner).unwrap();
                let mut rows = vec![Vec::new(); freqs.len()];
                plan.transform(&x, &mut CwtScratch::default(), |k, r| rows[k] = r.to_vec());
                for (k, &f) in freqs.iter().enumerate() {
                    let r = plan.valid_range(k);
                    let bs: Vec<usize> =
                        r.clone().step_by(97).chain([r.start, r.end - 1]).collect();
                    let direct = direct_cwt(&x, fs, f, wav, pad, &bs);
                    let scale = rows[k][r].iter().map(|c| c.norm()).fold(0.0, f64::max);
                    for (b, d) in bs.iter().zip(&direct) {
                        let err = (rows[k][*b] - d).norm() / scale;
                        assert!(
                            err < 1e-5,
                            "omega0 {omega0} f {f} {pad:?} b {b}: relative error {err:e}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn low_omega0_differs_by_the_negative_frequency_tail() {
        // Below omega0 = 5 the full Morlet is not admissible: it answers a constant offset by
        // 2 exp(-omega0^2 / 2) (amplitude-true units), which the analytic FFT form does not.
        let (n, fs) = (4096, 1000.0);
        let x: Vec<f64> = sine(n, fs, 50.0, 1.0, 0.0)
            .iter()
            .map(|v| v + 1.0)
            .collect();
        let mut planner = FftPlanner::<f64>::new();
        for omega0 in [2.0, 3.0, 4.0] {
            let wav = Morlet::from_omega0(omega0);
            let plan = CwtPlan::new(n, fs, &[50.0], wav, Padding::Reflect, &mut planner).unwrap();
            let mut row = Vec::new();
            plan.transform(&x, &mut CwtScratch::default(), |_, r| row = r.to_vec());
            let b: Vec<usize> = plan.valid_range(0).step_by(211).collect();
            let direct = direct_cwt(&x, fs, 50.0, wav, Padding::Reflect, &b);
            let tail = 2.0 * (-0.5 * omega0 * omega0).exp();
            for (&i, d) in b.iter().zip(&direct) {
                let gap = (row[i] - d).norm();
                assert!(
                    (gap / tail - 1.0).abs() < 0.1,
                    "omega0 {omega0}: gap {gap:e}, tail {tail:e}"
                );
                // Far from both edges (the cone only bounds edge effects to e^-1), the analytic
                // form reads the sine exactly despite the offset.
                if (n / 4..3 * n / 4).contains(&i) {
                    assert!(
                        (row[i].norm() - 1.0).abs() < 1e-3,
                        "omega0 {omega0}: the analytic form reads the sine as {}",
                        row[i].norm()
                    );
                }
            }
        }
    }

    #[test]
    fn cone_of_influence_is_the_e_folding_time_of_an_impulse() {
        // Torrence and Compo: wavelet power of a discontinuity falls by e^-2 at the cone's edge.
        let (n, fs) = (4096, 1000.0);
        let mut x = vec![0.0; n];
        x[n / 2] = 1.0;
        let mut planner = FftPlanner::<f64>::new();
        let f = 40.0;
        let plan =
            CwtPlan::new(n, fs, &[f], Morlet::default(), Padding::None, &mut planner).unwrap();
        let mut row = Vec::new();
        plan.transform(&x, &mut CwtScratch::default(), |_, r| {
            row = r.iter().map(|c| c.norm_sqr()).collect()
        });
        let c = plan.coi_samples()[0];
        let expect = (2f64.sqrt() * Morlet::default().sigma_t(f) * fs).ceil() as usize;
        assert_eq!(c, expect);
        let ratio = row[n / 2 + c] / row[n / 2];
        // c is rounded up to a whole sample: the ratio is at or just under e^-2.
        assert!(
            ratio <= (-2f64).exp() && ratio > (-2f64).exp() * 0.97,
            "ratio {ratio}"
        );
        assert_eq!(plan.valid_range(0), c..n - c);
    }

    #[test]
    fn ridge_interpolation_recovers_off_grid_tones() {
        let (n, fs) = (16384, 4096.0);
        let freqs = frequency_grid(20.0, 400.0, 128, true); // 2.4 % steps
        let step = freqs[1] / freqs[0] - 1.0;
        let mut planner = FftPlanner::<f64>::new();
        let wav = Morlet::default();
        let plan = CwtPlan::new(n, fs, &freqs, wav, Padding::Reflect, &mut planner).unwrap();
        let mut s = CwtScratch::default();
        for k in [40usize, 77, 100] {
            let f = (freqs[k] * freqs[k + 1]).sqrt(); // half-way between rows
            let x = sine(n, fs, f, 0.5, 1.0);
            let means = plan.row_mean_abs(&x, &mut s);
            let nearest = means[k].max(means[k + 1]);
            let loss = 1.0 - nearest / 0.5;
            assert!(
                (loss - half_step_loss(wav.omega0(), step)).abs() < 0.003,
                "loss {loss}"
            );
            assert!(
                loss > 0.008,
                "half a 2.4 % step reads low by about 1 %: {loss}"
            );
            let r = ridge_amplitude(&freqs, &means, f).unwrap();
            assert!((r / 0.5 - 1.0).abs() < 1e-3, "interpolated {r}");
        }
    }

    /// The short transforms' magnitudes against |W| of the full-length rows, for rows whose
    /// bands need every short length down to 8 and up to the full row, padded and not, in both
    /// precisions; and the f32 8 x 8 register transpose against the scalar one, bit for bit.
    #[test]
    fn short_transform_magnitudes_are_the_full_rows() {
        // Returns how many rows went through short transforms.
        fn check<T: FftNum + Float>(n: usize, padding: Padding, tol: f64) -> usize {
            let fs = 8192.0;
            let (a, b) = (sine(n, fs, 97.0, 1.0, 0.3), sine(n, fs, 1500.0, 1.0, 0.0));
            let x: Vec<f64> = (0..n)
                .map(|i| a[i] + 0.5 * b[i] + ((i * 7919) % 1009) as f64 / 1009.0 - 0.5)
                .collect();
            let freqs = frequency_grid(3.0, 4000.0, 41, true);
            let plan = CwtPlan::<T>::new(
                n,
                fs,
                &freqs,
                Morlet::default(),
                padding,
                &mut FftPlanner::new(),
            )
            .unwrap();
            let mut full = vec![T::zero(); freqs.len() * n];
            plan.transform(&x, &mut CwtScratch::default(), |k, row| {
                abs_into(row, &mut full[k * n..(k + 1) * n])
            });
            let mut got = vec![T::zero(); freqs.len() * n];
            let mut s = CwtScratch::default();
            plan.magnitudes(&x, &mut got, &mut s);
            plan.magnitudes(&x, &mut got, &mut s);
            for k in 0..freqs.len() {
                let row = |v: &[T]| {
                    v[k * n..(k + 1) * n]
                        .iter()
                        .map(|a| a.to_f64().unwrap())
                        .collect::<Vec<_>>()
                };
                let (a, b) = (row(&full), row(&got));
                let peak = a.iter().fold(0.0f64, |m, v| m.max(*v));
                let worst = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= tol * peak,
                    "{n} {padding:?} row {k} ({} Hz): {worst} against peak {peak}",
                    freqs[k]
                );
            }
            plan.bands.iter().filter(|b| b.short != usize::MAX).count()
        }
        for padding in [Padding::None, Padding::Reflect] {
            assert!(check::<f64>(8192, padding, 1e-12) > 30);
            assert!(check::<f32>(8192, padding, 2e-5) > 30);
        }
        // 4104 = 8 x 513: only the narrowest bands fit a short transform, the rest are whole rows.
        assert!((1..20).contains(&check::<f32>(4096 + 8, Padding::None, 2e-5)));
        // A long signal: the tables stay inside the budget and the rest are whole rows.
        let n = 1 << 21;
        let plan = CwtPlan::<f32>::new(
            n,
            8192.0,
            &frequency_grid(5.0, 2000.0, 12, true),
            Morlet::default(),
            Padding::None,
            &mut FftPlanner::new(),
        )
        .unwrap();
        let short = plan.bands.iter().filter(|b| b.short != usize::MAX).count();
        assert!(
            plan.short_bytes <= MAX_TWIDDLE_BYTES
                && plan.short_bytes == plan.short_tables.len() * n * 8,
            "{} bytes",
            plan.short_bytes
        );
        assert!((1..12).contains(&short), "{short} short rows");
        for (rows, cols) in [(8, 8), (16, 64), (256, 32), (64, 8)] {
            let src: Vec<Complex<f32>> = (0..rows * cols)
                .map(|i| Complex::new((i as f32 * 0.37).sin(), (i as f32 * 1.3).cos()))
                .collect();
            let (mut a, mut b, mut tmp) = (
                vec![0.0f32; rows * cols],
                vec![0.0f32; rows * cols],
                Vec::new(),
            );
            abs_transposed(&src, rows, cols, &mut a, &mut tmp);
            tmp.resize(rows * cols, 0.0);
            abs_into(&src, &mut tmp);
            transpose(&tmp, rows, cols, &mut b);
            assert!(
                a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()),
                "{rows} x {cols}"
            );
            assert_eq!(a[3 * rows + 5], src[5 * cols + 3].norm());
        }
        for len in [0, 3, 4, 37] {
            let z = |s: f32| {
                (0..len)
                    .map(|i| Complex::new((i as f32 * s).sin(), (i as f32 * 0.7 + s).cos()))
                    .collect::<Vec<_>>()
            };
            let (a, b) = (z(0.37), z(1.9));
            let mut got = vec![Complex::new(0.0f32, 0.0); len];
            mul_into(&a, &b, &mut got);
            assert!(
                got.iter()
                    .zip(a.iter().zip(&b))
                    .all(|(g, (x, y))| g.re.to_bits() == (x * y).re.to_bits()
                        && g.im.to_bits() == (x * y).im.to_bits()),
                "{len}"
            );
        }
    }

    #[test]
    fn f32_plan_matches_f64_and_dirty_scratch_is_harmless() {
        let (n, fs) = (4096, 1000.0);
        let x = sine(n, fs, 77.0, 2.0, 0.1);
        let freqs = frequency_grid(10.0, 400.0, 16, true);
        let p64 = CwtPlan::<f64>::new(
            n,
            fs,
            &freqs,
            Morlet::default(),
            Padding::Reflect,
            &mut FftPlanner::new(),
        )
        .unwrap();
        let p32 = CwtPlan::<f32>::new(
            n,
            fs,
            &freqs,
            Morlet::default(),
            Padding::Reflect,
            &mut FftPlanner::new(),
        )
        .unwrap();
        let (mut a, mut b) = (vec![0.0f64; 16 * n], vec![0.0f32; 16 * n]);
        p64.magnitudes(&x, &mut a, &mut CwtScratch::default());
        let mut dirty = CwtScratch {
            spectrum: vec![Complex::new(f32::NAN, 1.0); 7],
            row: vec![Complex::new(9.0, 9.0); n * 3],
            fft: vec![Complex::new(f32::NAN, f32::NAN); 5],
            band: vec![Complex::new(f32::NAN, 0.0); 3],
            mags: vec![f32::NAN; 11],
            ordered: vec![f32::NAN; 2],
            twiddles: Vec::new(),
        };
        p32.magnitudes(&x, &mut b, &mut dirty);
        let max = a.iter().fold(0.0f64, |m, v| m.max(*v));
        let worst = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - *q as f64).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5 * max, "f32 vs f64: {worst}");
    }

    #[test]
    fn grids_and_bad_plans() {
        let g = frequency_grid(5.0, 2000.0, 256, true);
        assert_eq!(g.len(), 256);
        assert!((g[0] - 5.0).abs() < 1e-12 && (g[255] - 2000.0).abs() < 1e-9);
        assert!(g.windows(2).all(|w| w[1] > w[0]));
        let l = frequency_grid(10.0, 20.0, 3, false);
        assert_eq!(l, vec![10.0, 15.0, 20.0]);
        let mut p = FftPlanner::<f32>::new();
        assert!(matches!(
            CwtPlan::<f32>::new(
                100,
                100.0,
                &[60.0],
                Morlet::default(),
                Padding::None,
                &mut p
            ),
            Err(CwtError::Frequency { .. })
        ));
        assert!(
            CwtPlan::<f32>::new(100, 100.0, &[], Morlet::default(), Padding::None, &mut p).is_err()
        );
        assert!(
            CwtPlan::<f32>::new(1, 100.0, &[10.0], Morlet::default(), Padding::None, &mut p)
                .is_err()
        );
        assert_eq!(reflect_index(-1, 5), 1);
        assert_eq!(reflect_index(5, 5), 3);
        assert_eq!(reflect_index(-9, 5), 1);
        assert_eq!(fast_len(40000), 40960);
        assert_eq!(fast_len(32768), 32768);
        assert_eq!(fast_len(52428), 61440);
    }
}
