//! CEEMDAN (Torres et al. 2011) and improved CEEMDAN (Colominas et al. 2014) with a reusable
//! plan.
//!
//! The white-noise realisations and their EMD modes depend only on (length, ensemble size,
//! seed, sifting settings), so [`CeemdanPlan::new`] computes them once and every window reuses
//! them. They are stored as f32 to halve the plan's memory (100 members x 15 modes x 32768
//! samples is 197 MB in f32): the added noise then differs from its f64 original by about
//! 6e-8 relative, far below the noise itself, and completeness is unaffected because modes are
//! differences of successive residues computed in f64. Nothing else is cached between windows.
//!
//! Members run in parallel on scoped threads with per-thread scratch; each member writes its
//! own buffer and the ensemble average is summed in member order, so the result is
//! bit-identical for any thread count and fixed by the seed.
//!
//! Optionally the members come in antithetic pairs (+w, -w), Wu and Huang's complementary
//! EEMD carried to CEEMDAN: EMD is odd (the modes of -w are the negated modes of w: extrema
//! and envelopes swap and negate, and IEEE rounding is symmetric), so a pair shares one stored
//! realisation and its first-order noise term cancels in the ensemble mean. Off by default: the
//! paper draws every member independently.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;

use super::emd::{
    can_sift, check_signal, emd_with, sift, DecomposeError, Decomposition, SiftConfig, SiftScratch,
};
use super::extrema::is_monotonic;
use super::rng::Rng;
use super::stats::std;

/// Which ensemble formulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Formulation {
    /// Torres, Colominas, Schlotthauer and Flandrin (2011), the paper's CEEMDAN: mode k+1 is the
    /// ensemble mean of the first EMD mode of `r_k + beta_k E_k(w)`, with
    /// `beta_k = eps0 std(r_k) / std(E_k(w))` (E_0(w) = w), as in libeemd.
    Ceemdan,
    /// Colominas, Schlotthauer and Torres (2014), improved CEEMDAN: residue k is the ensemble
    /// mean of the local mean `M(y) = y - E_1(y)` of `r_{k-1} + beta_{k-1} E_k(w)`, with
    /// `beta_0 = eps0 std(x) / std(E_1(w))` and then `beta_k = eps0 std(r_k)`, E_k(w) not
    /// renormalised.
    Iceemdan,
}

/// Parameters of a CEEMDAN plan.
#[derive(Debug, Clone, PartialEq)]
pub struct CeemdanConfig {
    pub formulation: Formulation,
    /// Ensemble size I (default 100).
    pub ensemble: usize,
    /// Noise amplitude eps0 relative to the standard deviation of the signal (default 0.2).
    pub noise: f64,
    /// Seed of the noise realisations.
    pub seed: u64,
    pub sift: SiftConfig,
    /// Fixed number of IMFs before the residue; `None`: as many as the signal has.
    pub max_imfs: Option<usize>,
    /// Threads over ensemble members (default 1).
    pub threads: usize,
    /// Members in antithetic pairs (+w, -w): `ensemble / 2` realisations, stored once each.
    /// `ensemble` must then be even.
    pub antithetic: bool,
}

impl Default for CeemdanConfig {
    fn default() -> Self {
        CeemdanConfig {
            formulation: Formulation::Iceemdan,
            ensemble: 100,
            noise: 0.2,
            seed: 0,
            sift: SiftConfig::default(),
            max_imfs: None,
            threads: 1,
            antithetic: false,
        }
    }
}

/// Largest noise plan [`CeemdanPlan::new`] builds, bytes.
pub const MAX_PLAN_BYTES: u64 = 8_000_000_000;

/// Estimated bytes of the noise plan for windows of `len` samples: every member's noise modes
/// as f32, at most `max_imfs` (else about log2(len)) of them plus the noise itself.
pub fn plan_bytes(len: usize, cfg: &CeemdanConfig) -> u64 {
    let modes = cfg
        .max_imfs
        .unwrap_or((len.max(2) as f64).log2().ceil() as usize) as u64
        + 1;
    (cfg.realisations() as u64)
        .saturating_mul(modes)
        .saturating_mul(len as u64)
        .saturating_mul(4)
}

impl CeemdanConfig {
    /// Distinct noise realisations the plan draws and stores.
    pub fn realisations(&self) -> usize {
        if self.antithetic {
            self.ensemble / 2
        } else {
            self.ensemble
        }
    }

    /// Realisation member `i` uses and the sign it is added with.
    fn member_noise(&self, i: usize) -> (usize, f64) {
        if self.antithetic {
            (i / 2, if i.is_multiple_of(2) { 1.0 } else { -1.0 })
        } else {
            (i, 1.0)
        }
    }

    /// Check every parameter; the message names it and its value.
    pub fn validate(&self) -> Result<(), DecomposeError> {
        let p = |m: String| Err(DecomposeError::Parameter(m));
        if self.ensemble < 2 {
            return p(format!("ensemble must be >= 2, got {}", self.ensemble));
        }
        if self.antithetic && !self.ensemble.is_multiple_of(2) {
            return p(format!(
                "ensemble must be even with antithetic pairs, got {}",
                self.ensemble
            ));
        }
        if !(self.noise > 0.0 && self.noise.is_finite()) {
            return p(format!("noise (eps0) must be > 0, got {}", self.noise));
        }
        if self.threads == 0 {
            return p("threads must be >= 1, got 0".into());
        }
        if self.sift.max_sifts == 0 {
            return p("max_sifts must be >= 1, got 0".into());
        }
        if self.max_imfs == Some(0) {
            return p("max_imfs must be >= 1, got 0".into());
        }
        self.sift.stop.validate().map_err(DecomposeError::Parameter)
    }
}

/// Noise operators of one member: row s is what stage s adds, scaled by `factor[s]` times
/// `eps0 std(r_s)`.
#[derive(Debug, Clone)]
struct MemberNoise {
    rows: Vec<f32>,
    factor: Vec<f64>,
}

impl MemberNoise {
    fn stages(&self, len: usize) -> usize {
        self.rows.len() / len
    }
}

/// Precomputed noise modes for one signal length and configuration.
#[derive(Debug)]
pub struct CeemdanPlan {
    len: usize,
    cfg: CeemdanConfig,
    members: Vec<MemberNoise>,
    plan_envelopes: u64,
}

/// Per-call buffers: one output per member (one in all with one thread) and sifting scratch
/// per thread. Reuse it across windows to avoid reallocating; its contents on entry never
/// matter.
#[derive(Debug, Default)]
pub struct CeemdanWorkspace {
    outputs: Vec<Mutex<Vec<f64>>>,
    scratch: Vec<Mutex<SiftScratch>>,
    /// The stop test's extrema scan of the residue.
    probe: SiftScratch,
    /// The ensemble mean of a stage.
    avg: Vec<f64>,
    /// Mode buffers a previous result gave back (see [`CeemdanPlan::decompose_into`]).
    spare: Vec<Vec<f64>>,
}

impl CeemdanWorkspace {
    fn prepare(&mut self, members: usize, threads: usize, len: usize) {
        self.outputs.resize_with(members, || Mutex::new(Vec::new()));
        for o in &mut self.outputs {
            o.get_mut()
                .unwrap_or_else(|e| e.into_inner())
                .resize(len, 0.0);
        }
        self.scratch
            .resize_with(threads, || Mutex::new(SiftScratch::new(len)));
    }

    /// A zeroed buffer of `n` samples, reusing a spare one when there is one.
    fn buffer(&mut self, n: usize) -> Vec<f64> {
        let mut v = self.spare.pop().unwrap_or_default();
        v.clear();
        v.resize(n, 0.0);
        v
    }
}

impl CeemdanPlan {
    /// Compute the noise realisations and their EMD modes for signals of `len` samples.
    ///
    /// # Errors
    /// [`DecomposeError::Parameter`] for an invalid configuration,
    /// [`DecomposeError::TooShort`] for `len` below [`super::emd::MIN_LEN`].
    pub fn new(len: usize, cfg: CeemdanConfig) -> Result<Self, DecomposeError> {
        cfg.validate()?;
        if len < super::emd::MIN_LEN {
            return Err(DecomposeError::TooShort {
                len,
                min: super::emd::MIN_LEN,
            });
        }
        let need = plan_bytes(len, &cfg);
        if need > MAX_PLAN_BYTES {
            return Err(DecomposeError::Parameter(format!(
                "ensemble {} at {len} samples needs a noise plan of about {:.1} GB, more than the {:.0} GB allowed (lower the ensemble, the window or max_imfs)",
                cfg.ensemble,
                need as f64 / 1e9,
                MAX_PLAN_BYTES as f64 / 1e9
            )));
        }
        // Stage s of Torres uses E_s(w) with E_0 = w; stage s of the improved form uses E_{s+1}.
        let modes_needed = cfg.max_imfs.map(|k| match cfg.formulation {
            Formulation::Ceemdan => k.saturating_sub(1),
            Formulation::Iceemdan => k,
        });
        let realisations = cfg.realisations();
        let slots: Vec<Mutex<Option<MemberNoise>>> =
            (0..realisations).map(|_| Mutex::new(None)).collect();
        let next = AtomicUsize::new(0);
        let envelopes = AtomicU64::new(0);
        std::thread::scope(|s| {
            for _ in 0..cfg.threads.min(realisations) {
                s.spawn(|| {
                    let mut scratch = SiftScratch::new(len);
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= realisations {
                            break;
                        }
                        let mut rng = Rng::stream(cfg.seed, i as u64);
                        let w: Vec<f64> = (0..len).map(|_| rng.gaussian()).collect();
                        let d = emd_with(&w, &cfg.sift, modes_needed, &mut scratch);
                        envelopes.fetch_add(d.envelopes, Ordering::Relaxed);
                        let ops: Vec<&[f64]> = match cfg.formulation {
                            Formulation::Ceemdan => std::iter::once(&w[..])
                                .chain(d.imfs.iter().map(|m| &m[..]))
                                .collect(),
                            Formulation::Iceemdan => d.imfs.iter().map(|m| &m[..]).collect(),
                        };
                        let mut rows = Vec::with_capacity(ops.len() * len);
                        let mut factor = Vec::with_capacity(ops.len());
                        for (stage, op) in ops.iter().enumerate() {
                            rows.extend(op.iter().map(|&v| v as f32));
                            let sd = std(op);
                            let f = match cfg.formulation {
                                Formulation::Ceemdan => 1.0 / sd,
                                Formulation::Iceemdan if stage == 0 => 1.0 / sd,
                                Formulation::Iceemdan => 1.0,
                            };
                            factor.push(if f.is_finite() { f } else { 0.0 });
                        }
                        *slots[i].lock().unwrap_or_else(|e| e.into_inner()) =
                            Some(MemberNoise { rows, factor });
                    }
                });
            }
        });
        let members = slots
            .into_iter()
            .map(|m| {
                m.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .expect("every member is computed")
            })
            .collect();
        Ok(CeemdanPlan {
            len,
            cfg,
            members,
            plan_envelopes: envelopes.into_inner(),
        })
    }

    /// Signal length this plan serves.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for a zero-length plan (never: `new` rejects it).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The configuration the plan was built with.
    pub fn config(&self) -> &CeemdanConfig {
        &self.cfg
    }

    /// Change the number of threads used per decomposition; the result does not depend on it.
    ///
    /// # Panics
    /// If `threads` is zero.
    pub fn set_threads(&mut self, threads: usize) {
        assert!(threads >= 1, "threads must be >= 1");
        self.cfg.threads = threads;
    }

    /// Spline envelopes evaluated to build the plan.
    pub fn plan_envelopes(&self) -> u64 {
        self.plan_envelopes
    }

    /// Bytes held by the stored noise operators.
    pub fn noise_bytes(&self) -> usize {
        self.members
            .iter()
            .map(|m| m.rows.len() * 4 + m.factor.len() * 8)
            .sum()
    }

    /// Decompose `x` with this plan and a fresh workspace.
    ///
    /// # Errors
    /// As [`CeemdanPlan::decompose_with`].
    pub fn decompose(&self, x: &[f64]) -> Result<Decomposition, DecomposeError> {
        self.decompose_with(x, &mut CeemdanWorkspace::default())
    }

    /// Decompose `x` (of the plan's length) reusing `ws`.
    ///
    /// # Errors
    /// [`DecomposeError`] for a signal of another length, a non-finite or constant signal.
    ///
    /// # Example
    /// ```
    /// use rotorwatch::dsp::ceemdan::{CeemdanConfig, CeemdanPlan};
    /// let x: Vec<f64> = (0..2048).map(|i| (i as f64 * 0.2).sin() + 0.5 * (i as f64 * 0.01).sin()).collect();
    /// let plan = CeemdanPlan::new(x.len(), CeemdanConfig { ensemble: 8, ..Default::default() }).unwrap();
    /// let d = plan.decompose(&x).unwrap();
    /// let sum: f64 = d.imfs.iter().map(|m| m[7]).sum::<f64>() + d.residue[7];
    /// assert!((sum - x[7]).abs() < 1e-12);
    /// ```
    pub fn decompose_with(
        &self,
        x: &[f64],
        ws: &mut CeemdanWorkspace,
    ) -> Result<Decomposition, DecomposeError> {
        let mut d = Decomposition::default();
        self.decompose_into(x, ws, &mut d)?;
        Ok(d)
    }

    /// [`CeemdanPlan::decompose_with`] into `out`, whose buffers (and the workspace's) are reused:
    /// once a window of each IMF count has been seen, a decomposition allocates nothing (with
    /// one thread; more threads spawn theirs per stage). `out` is left unspecified on error.
    ///
    /// # Errors
    /// As [`CeemdanPlan::decompose_with`].
    pub fn decompose_into(
        &self,
        x: &[f64],
        ws: &mut CeemdanWorkspace,
        out: &mut Decomposition,
    ) -> Result<(), DecomposeError> {
        if x.len() != self.len {
            return Err(DecomposeError::LengthMismatch {
                got: x.len(),
                want: self.len,
            });
        }
        check_signal(x)?;
        let n = self.len;
        let cfg = &self.cfg;
        let members = cfg.ensemble;
        let threads = cfg.threads.min(members);
        // One thread runs the members in order and adds each to the mean as it finishes, so
        // it needs one member buffer; threads keep every member's until the ordered sum.
        let slots = if threads == 1 { 1 } else { members };
        ws.prepare(slots, threads, n);
        ws.spare.append(&mut out.imfs);
        let mut r = std::mem::take(&mut out.residue);
        r.clear();
        r.extend_from_slice(x);
        let mut imfs = std::mem::take(&mut out.imfs);
        let mut sifts_per_imf = std::mem::take(&mut out.sifts_per_imf);
        sifts_per_imf.clear();
        let mut envelopes = 0u64;
        let inv_members = 1.0 / members as f64;
        for stage in 0.. {
            if cfg.max_imfs.is_some_and(|k| stage >= k)
                || is_monotonic(&r)
                || !can_sift(&r, &mut ws.probe)
            {
                break;
            }
            let amp = cfg.noise * std(&r);
            let next = AtomicUsize::new(0);
            let sifts = AtomicU64::new(0);
            let envs = AtomicU64::new(0);
            let mut avg = std::mem::take(&mut ws.avg);
            avg.clear();
            avg.resize(n, 0.0);
            let running = Mutex::new(avg);
            let r_ref = &r;
            let ws_ref = &*ws;
            // Member i's noise mode for this stage and its scale, if it has one left.
            let row_of = |i: usize| {
                let (k, sign) = cfg.member_noise(i);
                let noise = &self.members[k];
                (stage < noise.stages(n)).then(|| {
                    (
                        &noise.rows[stage * n..(stage + 1) * n],
                        sign * amp * noise.factor[stage],
                    )
                })
            };
            let run = |t: usize| {
                let mut scratch = ws_ref.scratch[t].lock().unwrap_or_else(|e| e.into_inner());
                // One thread: the member whose input the last member's pass already wrote.
                let mut filled = None;
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= members {
                        break;
                    }
                    let mut out = ws_ref.outputs[if slots == 1 { 0 } else { i }]
                        .lock()
                        .unwrap_or_else(|e| e.into_inner());
                    let row = row_of(i);
                    if filled != Some(i) {
                        fill_noisy(&mut out, r_ref, row);
                    }
                    let rep = sift(&mut out, &cfg.sift, &mut scratch);
                    sifts.fetch_add(rep.sifts as u64, Ordering::Relaxed);
                    envs.fetch_add(rep.envelopes as u64, Ordering::Relaxed);
                    // The member's share of the stage: its local mean (iCEEMDAN) or first mode
                    // (CEEMDAN), added straight to the running sum with one thread.
                    let iceemdan = cfg.formulation == Formulation::Iceemdan;
                    if slots == 1 {
                        let mut avg = running.lock().unwrap_or_else(|e| e.into_inner());
                        // One thread takes the members in order, so the same pass can write
                        // the next member's input into the buffer it frees.
                        let next_row = if threads == 1 && i + 1 < members {
                            row_of(i + 1)
                        } else {
                            None
                        };
                        match (iceemdan, row, next_row) {
                            (true, Some(cur), Some(nx)) => {
                                member_then_fill(&mut out, r_ref, cur, nx, &mut avg);
                                filled = Some(i + 1);
                            }
                            _ => member_into(&mut out, r_ref, row, iceemdan, Some(&mut avg)),
                        }
                    } else {
                        member_into(&mut out, r_ref, row, iceemdan, None);
                    }
                }
            };
            if threads == 1 {
                run(0);
            } else {
                std::thread::scope(|s| {
                    for t in 0..threads {
                        let run = &run;
                        s.spawn(move || run(t));
                    }
                });
            }
            // Ensemble mean in member order: the same sum whatever thread did which member
            // (one thread summed as it went, in that order).
            let mut avg = running.into_inner().unwrap_or_else(|e| e.into_inner());
            if slots > 1 {
                for o in &mut ws.outputs {
                    let o = o.get_mut().unwrap_or_else(|e| e.into_inner());
                    for (a, v) in avg.iter_mut().zip(o.iter()) {
                        *a += v;
                    }
                }
            }
            for a in &mut avg {
                *a *= inv_members;
            }
            let mode = match cfg.formulation {
                Formulation::Ceemdan => {
                    for (rv, m) in r.iter_mut().zip(&avg) {
                        *rv -= m;
                    }
                    ws.avg = ws.buffer(0);
                    avg
                }
                Formulation::Iceemdan => {
                    let mut mode = ws.buffer(n);
                    for ((m, a), b) in mode.iter_mut().zip(&r).zip(&avg) {
                        *m = a - b;
                    }
                    ws.avg = std::mem::replace(&mut r, avg);
                    mode
                }
            };
            imfs.push(mode);
            sifts_per_imf.push(sifts.into_inner() as f64 * inv_members);
            envelopes += envs.into_inner();
        }
        *out = Decomposition {
            imfs,
            residue: r,
            sifts_per_imf,
            envelopes,
        };
        Ok(())
    }
}

/// Noise samples (f32) fetched ahead of the member passes: 2 KiB, measured against 8 KiB and none.
#[cfg(target_arch = "x86_64")]
const PREFETCH_AHEAD: usize = 512;

/// `out = r + beta * noise` (or `r` when the member has no noise mode left for this stage).
fn fill_noisy(out: &mut [f64], r: &[f64], row: Option<(&[f32], f64)>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { fill_noisy_avx2(out, r, row) };
    }
    fill_noisy_with(out, r, row);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fill_noisy_avx2(out: &mut [f64], r: &[f64], row: Option<(&[f32], f64)>) {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
    let Some((w, beta)) = row else {
        return out.copy_from_slice(r);
    };
    let n = out.len().min(r.len()).min(w.len());
    // The noise row streams from L3 or memory and the loop waits on it: fetch a few lines ahead.
    let mut j = 0;
    while j < n {
        let end = (j + 16).min(n);
        if j + PREFETCH_AHEAD < n {
            // SAFETY: the address is inside `w`; a prefetch never faults anyway.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(w.as_ptr().add(j + PREFETCH_AHEAD) as *const i8) };
        }
        fill_noisy_with(&mut out[j..end], &r[j..end], Some((&w[j..end], beta)));
        j = end;
    }
}

#[inline(always)]
fn fill_noisy_with(out: &mut [f64], r: &[f64], row: Option<(&[f32], f64)>) {
    match row {
        Some((w, beta)) => {
            for ((o, &rv), &wv) in out.iter_mut().zip(r).zip(w) {
                *o = rv + beta * wv as f64;
            }
        }
        None => out.copy_from_slice(r),
    }
}

/// iCEEMDAN's [`member_into`] with a sum, then [`fill_noisy`] of the next member, in one pass:
/// `sum += (r + beta w) - out`, then `out = r + beta' w'`. The same operations on every sample,
/// so the same bits as the two passes, with one read of `r` and `out` fewer.
fn member_then_fill(
    out: &mut [f64],
    r: &[f64],
    (w, beta): (&[f32], f64),
    (w2, beta2): (&[f32], f64),
    sum: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { member_then_fill_avx2(out, r, (w, beta), (w2, beta2), sum) };
    }
    member_then_fill_with(out, r, (w, beta), (w2, beta2), sum);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn member_then_fill_avx2(
    out: &mut [f64],
    r: &[f64],
    (w, beta): (&[f32], f64),
    (w2, beta2): (&[f32], f64),
    sum: &mut [f64],
) {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
    let n = out
        .len()
        .min(r.len())
        .min(w.len())
        .min(w2.len())
        .min(sum.len());
    // The next member's noise row comes from L3 or memory: fetch it a few lines ahead.
    let mut j = 0;
    while j < n {
        let end = (j + 16).min(n);
        if j + PREFETCH_AHEAD < n {
            // SAFETY: the address is inside `w2`; a prefetch never faults anyway.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(w2.as_ptr().add(j + PREFETCH_AHEAD) as *const i8)
            };
        }
        member_then_fill_with(
            &mut out[j..end],
            &r[j..end],
            (&w[j..end], beta),
            (&w2[j..end], beta2),
            &mut sum[j..end],
        );
        j = end;
    }
}

#[inline(always)]
fn member_then_fill_with(
    out: &mut [f64],
    r: &[f64],
    (w, beta): (&[f32], f64),
    (w2, beta2): (&[f32], f64),
    sum: &mut [f64],
) {
    for ((((a, o), &rv), &wv), &wv2) in sum.iter_mut().zip(out.iter_mut()).zip(r).zip(w).zip(w2) {
        *a += (rv + beta * wv as f64) - *o;
        *o = rv + beta2 * wv2 as f64;
    }
}

/// A sifted member `out` (the first mode of `r + beta w`) becomes its share of the stage:
/// for iCEEMDAN the local mean `(r + beta w) - out`, for CEEMDAN the mode itself. With `sum`
/// the share is added to it and `out` is left as it was (one pass, no store); without, it is
/// written to `out`. Plain multiplies and adds (no FMA), so the AVX2 copy gives the same bits.
fn member_into(
    out: &mut [f64],
    r: &[f64],
    row: Option<(&[f32], f64)>,
    iceemdan: bool,
    sum: Option<&mut [f64]>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { member_into_avx2(out, r, row, iceemdan, sum) };
    }
    member_into_with(out, r, row, iceemdan, sum);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn member_into_avx2(
    out: &mut [f64],
    r: &[f64],
    row: Option<(&[f32], f64)>,
    iceemdan: bool,
    sum: Option<&mut [f64]>,
) {
    member_into_with(out, r, row, iceemdan, sum);
}

#[inline(always)]
fn member_into_with(
    out: &mut [f64],
    r: &[f64],
    row: Option<(&[f32], f64)>,
    iceemdan: bool,
    sum: Option<&mut [f64]>,
) {
    match (iceemdan, row, sum) {
        (true, Some((w, beta)), Some(a)) => {
            for (((a, &o), &rv), &wv) in a.iter_mut().zip(out.iter()).zip(r).zip(w) {
                *a += (rv + beta * wv as f64) - o;
            }
        }
        (true, None, Some(a)) => {
            for ((a, &o), &rv) in a.iter_mut().zip(out.iter()).zip(r) {
                *a += rv - o;
            }
        }
        (false, _, Some(a)) => {
            for (a, &o) in a.iter_mut().zip(out.iter()) {
                *a += o;
            }
        }
        (true, Some((w, beta)), None) => {
            for ((o, &rv), &wv) in out.iter_mut().zip(r).zip(w) {
                *o = (rv + beta * wv as f64) - *o;
            }
        }
        (true, None, None) => {
            for (o, &rv) in out.iter_mut().zip(r) {
                *o = rv - *o;
            }
        }
        (false, _, None) => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::emd::{emd, StopRule};
    use crate::dsp::stats::{correlation, mean_frequency_hz};
    use crate::dsp::synth::white_noise;

    fn cfg(formulation: Formulation, stop: StopRule, threads: usize) -> CeemdanConfig {
        CeemdanConfig {
            formulation,
            ensemble: 16,
            seed: 3,
            sift: SiftConfig {
                stop,
                ..Default::default()
            },
            threads,
            ..Default::default()
        }
    }

    fn max_rebuild_error(x: &[f64], d: &Decomposition) -> f64 {
        (0..x.len())
            .map(|j| (d.imfs.iter().map(|m| m[j]).sum::<f64>() + d.residue[j] - x[j]).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn bit_identical_for_any_thread_count_and_plan_reuse() {
        let x: Vec<f64> = white_noise(3000, 5)
            .iter()
            .enumerate()
            .map(|(i, w)| w + (i as f64 * 0.05).sin())
            .collect();
        for f in [Formulation::Ceemdan, Formulation::Iceemdan] {
            let one = CeemdanPlan::new(x.len(), cfg(f, StopRule::Sd(0.1), 1)).unwrap();
            let two = CeemdanPlan::new(x.len(), cfg(f, StopRule::Sd(0.1), 2)).unwrap();
            let a = one.decompose(&x).unwrap();
            let b = two.decompose(&x).unwrap();
            assert_eq!(a, b, "{f:?}: 1 vs 2 threads");
            // A reused plan and a dirty workspace give exactly a fresh plan's result.
            let mut ws = CeemdanWorkspace::default();
            let other: Vec<f64> = white_noise(3000, 99);
            let _ = two.decompose_with(&other, &mut ws).unwrap();
            assert_eq!(two.decompose_with(&x, &mut ws).unwrap(), a, "{f:?}: reuse");
        }
    }

    #[test]
    fn complete_to_rounding() {
        let x: Vec<f64> = white_noise(2048, 8);
        for f in [Formulation::Ceemdan, Formulation::Iceemdan] {
            for max_imfs in [None, Some(3)] {
                let c = CeemdanConfig {
                    max_imfs,
                    ..cfg(f, StopRule::RILLING, 2)
                };
                let d = CeemdanPlan::new(x.len(), c).unwrap().decompose(&x).unwrap();
                if let Some(k) = max_imfs {
                    assert_eq!(d.count(), k);
                }
                assert!(max_rebuild_error(&x, &d) < 1e-12, "{f:?}");
            }
        }
    }

    #[test]
    fn seed_changes_result_and_errors_are_reported() {
        let x: Vec<f64> = white_noise(1024, 1);
        let a = CeemdanPlan::new(1024, cfg(Formulation::Iceemdan, StopRule::Sd(0.1), 1))
            .unwrap()
            .decompose(&x)
            .unwrap();
        let b = CeemdanPlan::new(
            1024,
            CeemdanConfig {
                seed: 4,
                ..cfg(Formulation::Iceemdan, StopRule::Sd(0.1), 1)
            },
        )
        .unwrap()
        .decompose(&x)
        .unwrap();
        assert_ne!(a.imfs[0], b.imfs[0]);
        let plan =
            CeemdanPlan::new(1024, cfg(Formulation::Iceemdan, StopRule::Sd(0.1), 1)).unwrap();
        assert!(matches!(
            plan.decompose(&x[..1000]),
            Err(DecomposeError::LengthMismatch {
                got: 1000,
                want: 1024
            })
        ));
        assert!(matches!(
            plan.decompose(&vec![0.0; 1024]),
            Err(DecomposeError::Constant { .. })
        ));
        let mut bad = x.clone();
        bad[5] = f64::INFINITY;
        assert!(matches!(
            plan.decompose(&bad),
            Err(DecomposeError::NonFinite { index: 5, .. })
        ));
        assert!(CeemdanPlan::new(
            1024,
            CeemdanConfig {
                ensemble: 1,
                ..Default::default()
            }
        )
        .is_err());
        assert!(CeemdanPlan::new(8, CeemdanConfig::default()).is_err());
    }

    #[test]
    fn emd_is_odd_so_a_pair_may_share_its_noise() {
        let w = white_noise(4096, 11);
        let neg: Vec<f64> = w.iter().map(|v| -v).collect();
        for stop in [StopRule::Sd(0.1), StopRule::RILLING] {
            let sc = SiftConfig {
                stop,
                ..Default::default()
            };
            let (a, b) = (emd(&w, &sc, None).unwrap(), emd(&neg, &sc, None).unwrap());
            assert_eq!(a.imfs.len(), b.imfs.len());
            for (m, n) in a.imfs.iter().zip(&b.imfs) {
                assert!(
                    m.iter().zip(n).all(|(p, q)| *p == -*q),
                    "{stop:?}: modes of -w are the negated modes of w"
                );
            }
        }
    }

    #[test]
    fn antithetic_pairs_store_half_the_noise_and_sit_nearer_a_large_ensemble_than_as_many_independent_members(
    ) {
        let n = 2048;
        let x: Vec<f64> = white_noise(n, 21)
            .iter()
            .enumerate()
            .map(|(i, w)| 0.3 * w + (i as f64 * 0.31).sin() + 0.5 * (i as f64 * 0.043).sin())
            .collect();
        let base = |ensemble: usize, seed: u64, antithetic: bool| CeemdanConfig {
            ensemble,
            seed,
            antithetic,
            max_imfs: Some(6),
            ..cfg(Formulation::Iceemdan, StopRule::Sd(0.1), 2)
        };
        let reference = CeemdanPlan::new(n, base(400, 99, false))
            .unwrap()
            .decompose(&x)
            .unwrap();
        let err = |d: &Decomposition| -> f64 {
            d.imfs
                .iter()
                .zip(&reference.imfs)
                .map(|(m, r)| m.iter().zip(r).map(|(a, b)| (a - b) * (a - b)).sum::<f64>())
                .sum()
        };
        let (mut indep, mut anti) = (0.0, 0.0);
        for seed in 1..=4 {
            let i = CeemdanPlan::new(n, base(16, seed, false)).unwrap();
            let a = CeemdanPlan::new(n, base(16, seed, true)).unwrap();
            assert_eq!(2 * a.noise_bytes(), i.noise_bytes());
            indep += err(&i.decompose(&x).unwrap());
            let d = a.decompose(&x).unwrap();
            assert!(max_rebuild_error(&x, &d) < 1e-12);
            // Bit-identical for any thread count, as without pairs.
            let mut one = a;
            one.set_threads(1);
            assert_eq!(one.decompose(&x).unwrap(), d);
            anti += err(&d);
        }
        // Measured 524 against 811: the pairs cancel the noise's first-order term; what is left
        // is the members' different mode splitting, which pairs do not remove.
        assert!(
            anti < 0.8 * indep,
            "squared distance to I = 400: antithetic {anti:.3}, independent {indep:.3}"
        );
        assert!(
            CeemdanPlan::new(n, base(15, 1, true)).is_err(),
            "odd ensemble with pairs"
        );
    }

    #[test]
    fn separates_tones_like_emd() {
        let n = 4096;
        let fast: Vec<f64> = (0..n).map(|i| (i as f64 * 0.6).sin()).collect();
        let slow: Vec<f64> = (0..n).map(|i| (i as f64 * 0.04).sin()).collect();
        let x: Vec<f64> = fast.iter().zip(&slow).map(|(a, b)| a + b).collect();
        let d = CeemdanPlan::new(n, cfg(Formulation::Iceemdan, StopRule::RILLING, 2))
            .unwrap()
            .decompose(&x)
            .unwrap();
        let best = |t: &[f64]| d.imfs.iter().map(|m| correlation(m, t)).fold(0.0, f64::max);
        assert!(
            best(&fast) > 0.99 && best(&slow) > 0.99,
            "{} {}",
            best(&fast),
            best(&slow)
        );
        let _ = mean_frequency_hz(&d.imfs[0], 1.0);
    }
}
