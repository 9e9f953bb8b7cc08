//! Rolling-bearing defect analysis of one window: the kurtogram-chosen band, its squared
//! envelope spectrum (SES) read at the defect orders of the bearing's geometry, and the
//! impulsiveness of the raw signal (kurtosis, crest factor).
//!
//! Method (Randall & Antoni, MSSP 25 (2011) 485-520, the benchmark procedure of Smith & Randall,
//! MSSP 64-65 (2015) 100-131, for the CWRU data):
//! - Defect orders from the geometry (balls z, ball diameter d, pitch diameter D, contact angle
//!   a; orders of the shaft speed): BPFO = z/2 (1 - d/D cos a), BPFI = z/2 (1 + d/D cos a),
//!   BSF = D/(2d) (1 - (d/D cos a)^2), FTF = 1/2 (1 - d/D cos a).
//! - Band: the kurtogram (Antoni, MSSP 21 (2007) 108-124) over centre and bandwidth, each band's
//!   complex envelope c taken by masking the window's spectrum (raised-cosine edges) and an
//!   inverse FFT at a rate 2.5 times the bandwidth; the band of largest spectral kurtosis
//!   K = <|c|^4> / <|c|^2>^2 - 2 (0 for Gaussian noise) wins. Bands are at least 1.2 times the
//!   highest line read wide and start above it, so the envelope holds every line and no shaft
//!   harmonic leaks in.
//! - Lines of two families that fall within each other's slip tolerance (the 6205's 3xBPFO at
//!   10.75X and 2xBPFI at 10.83X) are shared: read and listed, but no family's score counts
//!   them, since either part would raise them.
//! - SES: |FFT(|c|^2 - mean)| / (n mean |c|^2), a modulation index per line, independent of the
//!   sensor's gain. A line's level is its peak within +-1.5 % of the order (bearings slip) over
//!   the median of the SES within +-0.3X around it (the floor), in dB.
//! - Families: outer race BPFO x1..3; inner race BPFI x1..3 and BPFI +-1X (the defect turns with
//!   the shaft through the load zone, so its impulses are modulated at 1X); rolling element BSF,
//!   2BSF, 4BSF (a ball strikes both races: even harmonics dominate), listed with the cage
//!   comb k FTF, k = 1..z-1, which is read but not scored (cage-rate modulation comes with a
//!   rolling element's defect and with a race defect struck by balls that differ); cage
//!   FTF x1..3. The comb's median explains part of the outer race's and cage's scores, since
//!   BPFO = z FTF lies on it. Bins
//!   within two of a shaft harmonic are read for neither peak nor floor: the speed is measured,
//!   so shaft harmonics sit at known frequencies, and defect lines slip off theirs. A family's
//!   score is the level of its second-strongest line: two lines must stand out.
//!
//! Planned once per window length and rate ([`EnvelopePlan`]); the hot path reuses its buffers.

use std::f64::consts::PI;
use std::sync::Arc;

use crate::ranges::KeyError;
use rustfft::{num_complex::Complex, Fft, FftPlanner};
use serde::{Deserialize, Serialize};

/// Geometry of a rolling bearing (what its defect orders follow from).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BearingGeometry {
    /// Rolling elements.
    pub balls: u32,
    /// Rolling-element diameter, m.
    pub ball_diameter_m: f64,
    /// Pitch diameter, m.
    pub pitch_diameter_m: f64,
    /// Contact angle, degrees (0 for a deep-groove bearing under radial load).
    pub contact_angle_deg: f64,
}

impl Default for BearingGeometry {
    /// The twin's angular-contact 7200C (8 balls of 4.76 mm on a 20 mm pitch, 15 deg).
    fn default() -> Self {
        Self {
            balls: 8,
            ball_diameter_m: 4.76e-3,
            pitch_diameter_m: 20.0e-3,
            contact_angle_deg: 15.0,
        }
    }
}

impl BearingGeometry {
    /// SKF 6205-2RS, the CWRU test stand's drive-end bearing (9 balls, 0.3126 in on 1.537 in).
    pub fn skf_6205() -> Self {
        Self {
            balls: 9,
            ball_diameter_m: 7.940e-3,
            pitch_diameter_m: 39.04e-3,
            contact_angle_deg: 0.0,
        }
    }

    /// Defect orders (multiples of the shaft speed).
    pub fn orders(&self) -> DefectOrders {
        let r = self.ball_diameter_m / self.pitch_diameter_m
            * self.contact_angle_deg.to_radians().cos();
        let z = self.balls as f64;
        DefectOrders {
            bpfo: z / 2.0 * (1.0 - r),
            bpfi: z / 2.0 * (1.0 + r),
            bsf: self.pitch_diameter_m / (2.0 * self.ball_diameter_m) * (1.0 - r * r),
            ftf: 0.5 * (1.0 - r),
        }
    }

    /// the first problem as a [`KeyError`] for a geometry no bearing has.
    pub fn validate(&self) -> Result<(), KeyError> {
        if self.ball_diameter_m >= self.pitch_diameter_m {
            return Err(KeyError::new(
                "ball_diameter_m".into(),
                self.ball_diameter_m.to_string(),
                format!(
                    "must be less than pitch_diameter_m ({})",
                    self.pitch_diameter_m
                ),
            ));
        }
        Ok(())
    }
}

/// Defect frequencies as orders of the shaft speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DefectOrders {
    pub bpfo: f64,
    pub bpfi: f64,
    pub bsf: f64,
    pub ftf: f64,
}

/// Where a bearing is damaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Defect {
    OuterRace,
    InnerRace,
    RollingElement,
    Cage,
}

impl Defect {
    pub const ALL: [Defect; 4] = [
        Defect::OuterRace,
        Defect::InnerRace,
        Defect::RollingElement,
        Defect::Cage,
    ];

    /// The words users read: "outer race", "inner race", "rolling element", "cage".
    pub fn name(self) -> &'static str {
        match self {
            Defect::OuterRace => "outer race",
            Defect::InnerRace => "inner race",
            Defect::RollingElement => "rolling element",
            Defect::Cage => "cage",
        }
    }

    /// The family's lines: (label, order).
    pub fn lines(self, o: &DefectOrders) -> Vec<(String, f64)> {
        let mut v = Vec::new();
        self.line_specs(o, &mut v);
        v.into_iter()
            .map(|(l, order)| (l.to_string(), order))
            .collect()
    }

    /// The family's lines as (label, order) into `out` (cleared first; no text made).
    fn line_specs(self, o: &DefectOrders, out: &mut Vec<(LineLabel, f64)>) {
        out.clear();
        let mut h = |name: &'static str, base: f64, ks: &[u32]| {
            out.extend(ks.iter().map(|&k| {
                (
                    LineLabel {
                        name,
                        k,
                        always_k: false,
                    },
                    k as f64 * base,
                )
            }))
        };
        match self {
            Defect::OuterRace => h("BPFO", o.bpfo, &[1, 2, 3]),
            Defect::InnerRace => {
                h("BPFI", o.bpfi, &[1, 2, 3]);
                h("BPFI-1X", o.bpfi - 1.0, &[1]);
                h("BPFI+1X", o.bpfi + 1.0, &[1]);
            }
            Defect::RollingElement => h("BSF", o.bsf, &[1, 2, 4]),
            Defect::Cage => h("FTF", o.ftf, &[1, 2, 3]),
        }
    }
}

/// A line's label before it is written out: `name`, or `{k}x{name}` for a harmonic (always
/// with `always_k`, as the cage comb's `1xFTF`).
#[derive(Debug, Clone, Copy)]
struct LineLabel {
    name: &'static str,
    k: u32,
    always_k: bool,
}

impl std::fmt::Display for LineLabel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.k == 1 && !self.always_k {
            f.write_str(self.name)
        } else {
            write!(f, "{}x{}", self.k, self.name)
        }
    }
}

/// One line of the envelope spectrum at a defect order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Line {
    pub label: String,
    pub order: f64,
    /// Where the peak was found, Hz.
    pub freq_hz: f64,
    /// Peak over the local floor, dB.
    pub level_db: f64,
    /// Within the slip tolerance of another family's line (as 3xBPFO and 2xBPFI of a 6205):
    /// read and shown, but evidence for neither family.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub shared: bool,
}

/// One defect family's reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FamilyReading {
    pub defect: Defect,
    /// Level of the second-strongest line that is not shared with another family, dB (0 when
    /// fewer than two such lines could be read).
    pub score_db: f64,
    pub lines: Vec<Line>,
}

/// A window's bearing reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BearingReading {
    /// The demodulated band, Hz.
    pub band_lo_hz: f64,
    pub band_hi_hz: f64,
    /// Spectral kurtosis of the band's complex envelope.
    pub band_kurtosis: f64,
    /// Kurtosis of the raw window (3 for Gaussian noise).
    pub kurtosis: f64,
    /// Peak over RMS of the raw window.
    pub crest: f64,
    /// Median level of the cage comb (k FTF, k = 1..z-1, less the lines a race's shaft
    /// sidebands share), dB.
    pub comb_db: f64,
    pub families: Vec<FamilyReading>,
    /// The SES from 0 Hz in steps of `ses_df_hz` (up to the highest line read plus 30 %).
    #[serde(skip)]
    pub ses: Vec<f32>,
    pub ses_df_hz: f64,
}

impl BearingReading {
    pub fn family(&self, d: Defect) -> Option<&FamilyReading> {
        self.families.iter().find(|f| f.defect == d)
    }
}

/// Relative tolerance of a defect line's frequency (slip of the rolling elements).
pub const SLIP: f64 = 0.015;

/// What a line of pure noise reads, dB: the largest of the ~7 bins of its tolerance over the
/// floor's median (Rayleigh magnitudes).
pub const NOISE_DB: f64 = 5.0;

/// Reusable bearing analysis for windows of one length and rate.
pub struct EnvelopePlan {
    n: usize,
    rate_hz: f64,
    forward: Arc<dyn Fft<f64>>,
    planner: FftPlanner<f64>,
    spectrum: Vec<Complex<f64>>,
    env: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    /// Reused per window: the squared envelope's spectrum, the SES, a family's line specs,
    /// a floor's bins, line levels, the cage comb's reading and lines a reading gave back.
    sq: Vec<Complex<f64>>,
    ses: Vec<f64>,
    specs: Vec<(LineLabel, f64)>,
    floor: Vec<f64>,
    levels: Vec<f64>,
    comb: Vec<Line>,
    spare: Vec<Line>,
    /// Every family's line orders, (family index, order), to tell shared lines.
    all: Vec<(usize, f64)>,
    /// The races' lines with shaft sidebands, against which comb lines are shared.
    races: Vec<(usize, f64)>,
}

impl EnvelopePlan {
    /// # Panics
    /// If `n` < 64 or the rate is not positive.
    pub fn new(n: usize, rate_hz: f64) -> Self {
        assert!(
            n >= 64 && rate_hz > 0.0,
            "bearing analysis needs at least 64 samples and a positive rate"
        );
        let mut planner = FftPlanner::new();
        let forward = planner.plan_fft_forward(n);
        Self {
            n,
            rate_hz,
            forward,
            planner,
            spectrum: vec![Complex::default(); n],
            env: Vec::new(),
            scratch: Vec::new(),
            sq: Vec::new(),
            ses: Vec::new(),
            specs: Vec::new(),
            floor: Vec::new(),
            levels: Vec::new(),
            comb: Vec::new(),
            spare: Vec::new(),
            all: Vec::new(),
            races: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Complex envelope of the band `lo..hi` Hz into `self.env` at `m` samples (the band shifted
    /// to 0 Hz); needs `self.spectrum` to hold the window's FFT.
    fn envelope(&mut self, lo: f64, hi: f64, m: usize) {
        let df = self.rate_hz / self.n as f64;
        let centre = 0.5 * (lo + hi);
        let taper = 0.1 * (hi - lo);
        self.env.clear();
        self.env.resize(m, Complex::default());
        let (k0, k1) = (
            (lo / df).floor().max(1.0) as usize,
            ((hi / df).ceil() as usize).min(self.n / 2),
        );
        let kc = (centre / df).round() as isize;
        for k in k0..=k1 {
            let f = k as f64 * df;
            let edge = (f - lo).min(hi - f);
            if edge < 0.0 {
                continue;
            }
            let w = if edge < taper {
                0.5 - 0.5 * (PI * edge / taper).cos()
            } else {
                1.0
            };
            let j = (k as isize - kc).rem_euclid(m as isize) as usize;
            self.env[j] = self.spectrum[k] * w;
        }
        let inv = self.planner.plan_fft_inverse(m);
        self.scratch
            .resize(inv.get_inplace_scratch_len(), Complex::default());
        inv.process_with_scratch(&mut self.env, &mut self.scratch);
    }

    /// The window's spectrum into `self.spectrum`.
    fn load(&mut self, x: &[f64], mean: f64) {
        for (s, &v) in self.spectrum.iter_mut().zip(x) {
            *s = Complex::new(v - mean, 0.0);
        }
        self.scratch
            .resize(self.forward.get_inplace_scratch_len(), Complex::default());
        self.forward
            .process_with_scratch(&mut self.spectrum, &mut self.scratch);
    }

    /// Rate of the band's envelope: a power of two at least 2.5 times the bandwidth.
    fn env_len(&self, lo: f64, hi: f64) -> usize {
        ((self.n as f64 * 2.5 * (hi - lo) / self.rate_hz).ceil() as usize)
            .next_power_of_two()
            .min(self.n)
    }

    /// SES of the band `lo..hi` Hz (bins 0..=kmax, bin width rate / n), the window's spectrum
    /// loaded.
    fn ses(&mut self, lo: f64, hi: f64, kmax: usize) -> Vec<f64> {
        self.ses_into_self(lo, hi, kmax);
        self.ses.clone()
    }

    /// [`EnvelopePlan::ses`] into `self.ses`.
    fn ses_into_self(&mut self, lo: f64, hi: f64, kmax: usize) {
        let m = self.env_len(lo, hi);
        self.envelope(lo, hi, m);
        // Squared envelope, its mean removed, and its spectrum (same resolution as the window's).
        let e = &mut self.sq;
        e.clear();
        e.extend(self.env.iter().map(|c| Complex::new(c.norm_sqr(), 0.0)));
        let me = e.iter().map(|c| c.re).sum::<f64>() / m as f64;
        for c in e.iter_mut() {
            c.re -= me;
        }
        let fwd = self.planner.plan_fft_forward(m);
        self.scratch
            .resize(fwd.get_inplace_scratch_len(), Complex::default());
        fwd.process_with_scratch(e, &mut self.scratch);
        self.ses.clear();
        self.ses.extend(e[..=kmax.min(m / 2)].iter().map(|c| {
            if me > 0.0 {
                c.norm() / (m as f64 * me)
            } else {
                0.0
            }
        }));
    }

    /// The squared envelope spectrum of `x` in the band `lo..hi` Hz, bins of rate / n up to
    /// the band's width.
    ///
    /// # Panics
    /// If `x.len()` is not the planned length.
    pub fn ses_of_band(&mut self, x: &[f64], lo: f64, hi: f64) -> Vec<f64> {
        assert_eq!(x.len(), self.n, "window length differs from the plan");
        let mean = x.iter().sum::<f64>() / self.n as f64;
        self.load(x, mean);
        let kmax = ((hi - lo) / (self.rate_hz / self.n as f64)) as usize;
        self.ses(lo, hi, kmax)
    }

    /// Spectral kurtosis of `self.env`.
    fn env_kurtosis(&self) -> f64 {
        let (mut s2, mut s4) = (0.0, 0.0);
        for c in &self.env {
            let p = c.norm_sqr();
            s2 += p;
            s4 += p * p;
        }
        let m = self.env.len() as f64;
        if s2 <= 0.0 {
            return 0.0;
        }
        (s4 / m) / (s2 / m).powi(2) - 2.0
    }

    /// Analyses one window at shaft speed `speed_hz` for the defect `orders`.
    ///
    /// # Panics
    /// If `x.len()` is not the planned length.
    pub fn analyze(&mut self, x: &[f64], speed_hz: f64, orders: &DefectOrders) -> BearingReading {
        let mut out = BearingReading {
            band_lo_hz: 0.0,
            band_hi_hz: 0.0,
            band_kurtosis: 0.0,
            kurtosis: 0.0,
            crest: 0.0,
            comb_db: 0.0,
            families: Vec::new(),
            ses: Vec::new(),
            ses_df_hz: 0.0,
        };
        self.analyze_into(x, speed_hz, orders, &mut out);
        out
    }

    /// [`EnvelopePlan::analyze`] into `out`, whose families, lines and labels are reused: a
    /// window allocates nothing once the buffers have grown.
    ///
    /// # Panics
    /// If `x.len()` is not the planned length.
    pub fn analyze_into(
        &mut self,
        x: &[f64],
        speed_hz: f64,
        orders: &DefectOrders,
        out: &mut BearingReading,
    ) {
        assert_eq!(x.len(), self.n, "window length differs from the plan");
        let n = self.n as f64;
        let mean = x.iter().sum::<f64>() / n;
        let (mut m2, mut m4, mut peak) = (0.0, 0.0, 0.0f64);
        for &v in x {
            let d = v - mean;
            m2 += d * d;
            m4 += d * d * d * d;
            peak = peak.max(d.abs());
        }
        let (m2, m4) = (m2 / n, m4 / n);
        let kurtosis = if m2 > 0.0 { m4 / (m2 * m2) } else { 0.0 };
        let crest = if m2 > 0.0 { peak / m2.sqrt() } else { 0.0 };
        // Every line the last reading held goes back to the pool its labels' buffers come from.
        for f in &mut out.families {
            self.spare.append(&mut f.lines);
        }
        out.families
            .resize_with(Defect::ALL.len(), || FamilyReading {
                defect: Defect::OuterRace,
                score_db: 0.0,
                lines: Vec::new(),
            });
        for (f, &d) in out.families.iter_mut().zip(&Defect::ALL) {
            (f.defect, f.score_db) = (d, 0.0);
        }
        let mut top_order = 0.0f64;
        self.all.clear();
        for (i, &d) in Defect::ALL.iter().enumerate() {
            d.line_specs(orders, &mut self.specs);
            top_order = self.specs.iter().map(|l| l.1).fold(top_order, f64::max);
            self.all.extend(self.specs.iter().map(|l| (i, l.1)));
        }
        let top_hz = top_order * speed_hz;
        let nyq = 0.5 * self.rate_hz;
        self.load(x, mean);
        // Kurtogram over bandwidths 1.2, 1.8, 2.4, 3.6 x the top line (at least 4 bins), centres
        // every quarter bandwidth.
        let df = self.rate_hz / n;
        let b_min = (1.2 * top_hz).max(4.0 * df);
        let mut best: Option<(f64, f64, f64)> = None;
        for mult in [1.0, 1.5, 2.0, 3.0] {
            let b = b_min * mult;
            let lo_min = top_hz.max(df);
            if lo_min + b > 0.95 * nyq {
                continue;
            }
            let m = self.env_len(0.0, b);
            let mut lo = lo_min;
            while lo + b <= 0.95 * nyq {
                self.envelope(lo, lo + b, m);
                let k = self.env_kurtosis();
                if best.is_none_or(|(_, _, bk)| k > bk) {
                    best = Some((lo, lo + b, k));
                }
                lo += 0.25 * b;
            }
        }
        (out.kurtosis, out.crest, out.ses_df_hz) = (kurtosis, crest, df);
        out.ses.clear();
        let Some((lo, hi, band_kurtosis)) = best else {
            // The lines read reach past what the rate can hold: no band.
            (
                out.band_lo_hz,
                out.band_hi_hz,
                out.band_kurtosis,
                out.comb_db,
            ) = (0.0, 0.0, 0.0, 0.0);
            return;
        };
        self.ses_into_self(lo, hi, (1.3 * top_hz / df).ceil() as usize);
        let mut rd = LineReader {
            ses: &self.ses,
            df,
            f1: speed_hz,
            floor: &mut self.floor,
            levels: &mut self.levels,
            spare: &mut self.spare,
        };
        for (i, f) in out.families.iter_mut().enumerate() {
            f.defect.line_specs(orders, &mut self.specs);
            let others = Others {
                family: i,
                all: &self.all,
            };
            f.score_db = rd.read(&self.specs, Some(others), &mut f.lines);
        }
        // The cage comb: FTF harmonics below BPFO (= z FTF, so BPFO and its harmonics lie on it).
        let z = (orders.bpfo / orders.ftf).round().max(2.0) as u32;
        self.specs.clear();
        self.specs.extend((1..z).map(|k| {
            (
                LineLabel {
                    name: "FTF",
                    k,
                    always_k: true,
                },
                k as f64 * orders.ftf,
            )
        }));
        // A race defect's lines modulated by the shaft (n BPFO + m X, n BPFI + m X) land on comb
        // lines of some geometries (the 6205's 4 FTF on BPFO - 2X): those say nothing of a cage.
        self.races.clear();
        for n in 1..=3 {
            for m in -4..=4 {
                for base in [orders.bpfo, orders.bpfi] {
                    let o = (n as f64 * base + m as f64).abs();
                    if o > 0.0 {
                        self.races.push((usize::MAX - 1, o));
                    }
                }
            }
        }
        rd.spare.append(&mut self.comb);
        let races = Others {
            family: usize::MAX,
            all: &self.races,
        };
        rd.read(&self.specs, Some(races), &mut self.comb);
        rd.levels.clear();
        rd.levels
            .extend(self.comb.iter().filter(|l| !l.shared).map(|l| l.level_db));
        let comb_db = if rd.levels.len() >= 3 {
            super::stats::median(rd.levels).max(0.0)
        } else {
            0.0
        };
        let explained = (comb_db - NOISE_DB).max(0.0);
        for f in &mut out.families {
            match f.defect {
                Defect::OuterRace | Defect::Cage => f.score_db = (f.score_db - explained).max(0.0),
                Defect::RollingElement => {
                    // The comb is listed with the rolling element's lines, not scored: a race
                    // defect's impacts carry cage-rate modulation too (the balls differ).
                    for l in &self.comb {
                        let mut c = rd.spare.pop().unwrap_or_else(|| Line {
                            label: String::with_capacity(LABEL_BYTES),
                            order: 0.0,
                            freq_hz: 0.0,
                            level_db: 0.0,
                            shared: false,
                        });
                        c.label.clear();
                        c.label.push_str(&l.label);
                        (c.order, c.freq_hz, c.level_db, c.shared) =
                            (l.order, l.freq_hz, l.level_db, l.shared);
                        f.lines.push(c);
                    }
                }
                Defect::InnerRace => {}
            }
        }
        (
            out.band_lo_hz,
            out.band_hi_hz,
            out.band_kurtosis,
            out.comb_db,
        ) = (lo, hi, band_kurtosis, comb_db);
        out.ses.extend(self.ses.iter().map(|&v| v as f32));
    }
}

/// Room a new line's label gets: every label fits ("BPFI+1X", "12xFTF"), so a label reused for
/// another line never grows.
const LABEL_BYTES: usize = 16;

/// The other families' line orders, against which a family's lines are shared.
#[derive(Clone, Copy)]
struct Others<'a> {
    family: usize,
    all: &'a [(usize, f64)],
}

impl Others<'_> {
    /// Whether a line at `order` lies within the slip tolerance (plus the bin reach) of another
    /// family's line: their tolerance windows overlap.
    fn share(&self, order: f64, bins: f64) -> bool {
        self.all
            .iter()
            .any(|&(i, o)| i != self.family && (o - order).abs() <= SLIP * (o + order) + 2.0 * bins)
    }
}

/// Reads a family's lines in an SES: its buffers, and the pool of lines whose labels it reuses.
struct LineReader<'a> {
    ses: &'a [f64],
    /// Bin width, Hz.
    df: f64,
    /// Shaft speed, Hz.
    f1: f64,
    floor: &'a mut Vec<f64>,
    levels: &'a mut Vec<f64>,
    spare: &'a mut Vec<Line>,
}

impl LineReader<'_> {
    /// Reads `lines` into `out` (empty on entry) and returns the family's score: the level
    /// of its second-strongest line not shared with `others`, dB.
    fn read(
        &mut self,
        lines: &[(LineLabel, f64)],
        others: Option<Others<'_>>,
        out: &mut Vec<Line>,
    ) -> f64 {
        use std::fmt::Write;
        let (ses, df, f1) = (self.ses, self.df, self.f1);
        for &(label, order) in lines {
            let f = order * f1;
            let tol = SLIP * f + 1.5 * df;
            let (a, b) = (
                ((f - tol) / df).floor().max(1.0) as usize,
                ((f + tol) / df).ceil() as usize,
            );
            let half = (0.3 * f1).max(10.0 * df);
            let (fa, fb) = (
                ((f - half) / df).floor().max(1.0) as usize,
                ((f + half) / df).ceil() as usize,
            );
            // A line past the SES's end, or whose slip tolerance reaches past its floor's span (a
            // high order), is not read.
            if fb >= ses.len() || b >= fb || a > b {
                continue;
            }
            // Shaft harmonics sit at known frequencies (the speed is measured) and defect lines slip
            // off theirs: bins within 2 of a shaft harmonic are read for neither peak nor floor.
            let shaft = |j: usize| {
                let fj = j as f64 * df;
                let k = (fj / f1).round();
                k >= 1.0 && (fj - k * f1).abs() <= 2.0 * df
            };
            let Some((kp, peak)) = (a..=b)
                .filter(|&j| !shaft(j))
                .map(|j| (j, ses[j]))
                .max_by(|x, y| x.1.total_cmp(&y.1))
            else {
                continue;
            };
            self.floor.clear();
            self.floor.extend(
                (fa..=fb)
                    .filter(|&j| (j + 2 < a || j > b + 2) && !shaft(j))
                    .map(|j| ses[j]),
            );
            let fl = super::stats::median(self.floor);
            if !(fl > 0.0) {
                continue;
            }
            let mut line = self.spare.pop().unwrap_or_else(|| Line {
                label: String::with_capacity(LABEL_BYTES),
                order: 0.0,
                freq_hz: 0.0,
                level_db: 0.0,
                shared: false,
            });
            line.label.clear();
            let _ = write!(line.label, "{label}");
            (line.order, line.freq_hz, line.level_db) =
                (order, kp as f64 * df, 20.0 * (peak / fl).log10());
            line.shared = others.is_some_and(|o| o.share(order, 1.5 * df / f1));
            out.push(line);
        }
        self.levels.clear();
        self.levels
            .extend(out.iter().filter(|l| !l.shared).map(|l| l.level_db));
        self.levels.sort_by(|a, b| b.total_cmp(a));
        self.levels.get(1).copied().unwrap_or(0.0).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::rng::Rng;

    const RATE: f64 = 8192.0;

    /// Impulses at `rate_hz` ringing a 2.5 kHz resonance, with white noise.
    fn impulsive(n: usize, fault_hz: f64, am_hz: Option<f64>, seed: u64) -> Vec<f64> {
        let mut rng = Rng::new(seed);
        let mut x: Vec<f64> = (0..n).map(|_| 0.5 * rng.gaussian()).collect();
        let mut t = 0.01;
        while t < n as f64 / RATE {
            let a = am_hz.map_or(1.0, |f| 1.0 + 0.8 * (2.0 * PI * f * t).cos());
            let i0 = (t * RATE) as usize;
            for i in i0..(i0 + 200).min(n) {
                let tau = (i - i0) as f64 / RATE;
                x[i] += 3.0 * a * (-tau * 800.0).exp() * (2.0 * PI * 2500.0 * tau).sin();
            }
            t += 1.0 / fault_hz * (1.0 + 0.01 * rng.gaussian());
        }
        x
    }

    #[test]
    fn cwru_orders_match_the_data_centre() {
        let o = BearingGeometry::skf_6205().orders();
        // SOURCE.md: BPFI 5.4152X, BPFO 3.5848X, BSF 2.357X, FTF 0.398X.
        assert!(
            (o.bpfi - 5.4152).abs() < 0.002
                && (o.bpfo - 3.5848).abs() < 0.002
                && (o.bsf - 2.357).abs() < 0.002
                && (o.ftf - 0.3983).abs() < 0.001,
            "{o:?}"
        );
    }

    #[test]
    fn outer_race_impulses_are_named_and_noise_is_not() {
        let g = BearingGeometry::default().orders();
        let f1 = 2000.0 / 60.0;
        let n = 32768;
        let mut plan = EnvelopePlan::new(n, RATE);
        let r = plan.analyze(&impulsive(n, g.bpfo * f1, None, 3), f1, &g);
        let or = r.family(Defect::OuterRace).unwrap();
        assert!(or.score_db > 15.0, "{r:#?}");
        for d in [Defect::InnerRace, Defect::RollingElement, Defect::Cage] {
            assert!(
                r.family(d).unwrap().score_db < 12.0
                    && r.family(d).unwrap().score_db < or.score_db - 6.0,
                "{d:?}: {r:#?}"
            );
        }
        // The kurtogram finds the resonance.
        assert!(r.band_lo_hz < 2500.0 && r.band_hi_hz > 2500.0, "{r:#?}");
        assert!(r.kurtosis > 3.5 && r.crest > 4.0);
        let mut rng = Rng::new(9);
        let noise: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
        let q = plan.analyze(&noise, f1, &g);
        // Noise lines read up to about 11 dB: each is the largest of up to ~30 bins of its
        // tolerance over the floor's median; the baseline and min_score_db sit above that.
        assert!(q.families.iter().all(|f| f.score_db < 12.0), "{q:#?}");
        assert!(
            q.band_kurtosis.abs() < 0.3 && (q.kurtosis - 3.0).abs() < 0.2,
            "{q:#?}"
        );
    }

    #[test]
    fn inner_race_impulses_modulated_at_1x_are_named() {
        let g = BearingGeometry::default().orders();
        let f1 = 3000.0 / 60.0;
        let n = 16384;
        let mut plan = EnvelopePlan::new(n, RATE);
        let r = plan.analyze(&impulsive(n, g.bpfi * f1, Some(f1), 5), f1, &g);
        let best = r
            .families
            .iter()
            .max_by(|a, b| a.score_db.total_cmp(&b.score_db))
            .unwrap();
        assert_eq!(best.defect, Defect::InnerRace, "{r:#?}");
        assert!(
            best.lines
                .iter()
                .any(|l| l.label == "BPFI+1X" && l.level_db > 6.0),
            "{r:#?}"
        );
    }

    /// A ball defect: impulses at 2 BSF, modulated at FTF as the ball orbits with the cage.
    /// The comb of FTF harmonics names the rolling element, although BPFO = z FTF lies on it.
    #[test]
    fn a_defect_modulated_at_the_cage_rate_is_a_rolling_element() {
        let g = BearingGeometry::skf_6205().orders();
        let f1 = 1796.0 / 60.0;
        let n = 32768;
        let mut rng = Rng::new(11);
        let mut x: Vec<f64> = (0..n).map(|_| 0.5 * rng.gaussian()).collect();
        let mut t = 0.003;
        while t < n as f64 / RATE {
            let a = 0.5 + 0.5 * (2.0 * PI * g.ftf * f1 * t).cos().max(0.0).powi(2);
            let i0 = (t * RATE) as usize;
            for i in i0..(i0 + 150).min(n) {
                let tau = (i - i0) as f64 / RATE;
                x[i] += 4.0 * a * (-tau * 900.0).exp() * (2.0 * PI * 3000.0 * tau).sin();
            }
            t += 1.0 / (2.0 * g.bsf * f1);
        }
        let mut plan = EnvelopePlan::new(n, RATE);
        let r = plan.analyze(&x, f1, &g);
        let best = r
            .families
            .iter()
            .max_by(|a, b| a.score_db.total_cmp(&b.score_db))
            .unwrap();
        assert_eq!(best.defect, Defect::RollingElement, "{r:#?}");
        assert!(
            r.comb_db > 10.0 && r.family(Defect::OuterRace).unwrap().score_db < best.score_db,
            "{r:#?}"
        );
    }

    /// The SES against its closed form: an amplitude-modulated tone inside the band.
    #[test]
    fn ses_of_an_am_tone_is_its_modulation_index() {
        let n = 16384;
        let (fc, fm, mi) = (3000.0, 100.0, 0.5);
        let x: Vec<f64> = (0..n)
            .map(|i| i as f64 / RATE)
            .map(|t| (1.0 + mi * (2.0 * PI * fm * t).cos()) * (2.0 * PI * fc * t).cos())
            .collect();
        let mut plan = EnvelopePlan::new(n, RATE);
        let ses = plan.ses_of_band(&x, 2500.0, 3500.0);
        let k = (fm / (RATE / n as f64)).round() as usize;
        // |c|^2 = A^2 (1 + m cos)^2 = A^2 (1 + m^2/2 + 2 m cos + ...): line 2m over mean 1 + m^2/2,
        // one-sided amplitude split in half by the complex FFT: m / (1 + m^2/2).
        let want = mi / (1.0 + mi * mi / 2.0);
        assert!(
            (ses[k] / want - 1.0).abs() < 0.01,
            "SES at {fm} Hz {} vs {want}",
            ses[k]
        );
        // Nothing but the modulation and its second harmonic.
        let others = ses
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != k && j != 2 * k && j > 0)
            .map(|(_, v)| *v)
            .fold(0.0, f64::max);
        assert!(others < 1e-6, "{others}");
    }

    /// Geometries at the ends of the documented ranges, speeds from crawl to fast, short and
    /// long windows: a reading (perhaps with nothing read), never a panic.
    #[test]
    fn extreme_geometries_and_speeds_read_without_panicking() {
        let mut rng = Rng::new(5);
        for n in [1024, 32768] {
            let x: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
            let mut plan = EnvelopePlan::new(n, RATE);
            for (balls, d, pd, a) in [
                (3, 1e-4, 1e-3, 0.0),
                (200, 4.76e-3, 20e-3, 80.0),
                (8, 0.99, 1.0, 15.0),
                (9, 7.94e-3, 39.04e-3, 0.0),
            ] {
                let g = BearingGeometry {
                    balls,
                    ball_diameter_m: d,
                    pitch_diameter_m: pd,
                    contact_angle_deg: a,
                }
                .orders();
                for f1 in [0.5, 16.7, 50.0, 200.0] {
                    let r = plan.analyze(&x, f1, &g);
                    assert!(
                        r.families.iter().all(|f| f.score_db.is_finite()) && r.kurtosis.is_finite(),
                        "{balls} balls at {f1} Hz: {r:?}"
                    );
                }
            }
        }
    }

    /// The same window twice gives the same reading (scratch reused).
    #[test]
    fn reuse_does_not_change_the_reading() {
        let g = BearingGeometry::default().orders();
        let n = 8192;
        let mut plan = EnvelopePlan::new(n, RATE);
        let a = impulsive(n, 110.0, None, 1);
        let b = impulsive(n, 170.0, Some(33.0), 2);
        let r1 = plan.analyze(&a, 33.3, &g);
        let _ = plan.analyze(&b, 33.3, &g);
        assert_eq!(plan.analyze(&a, 33.3, &g), r1);
    }
}
