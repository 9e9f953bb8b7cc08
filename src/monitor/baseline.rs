//! The healthy baseline: per channel and speed band, running means of the 1X and 2X vectors and
//! the 2X scatter matrix, and the bearing families' envelope scores; per channel and direction
//! the healthy run-up and coast-down; saved as versioned JSON so a restart keeps what was
//! learned.
//!
//! A speed band is centred on the speed it was first seen at and keyed by that centre (rpm): a
//! window belongs to the nearest band centre within half a band width, else it starts a new band
//! at its own speed. A rig held at 2000 +- 3 rpm thus learns one band, where fixed band edges at
//! multiples of the width would split it in two half-learned ones.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A phasor (amplitude in m, phase against the reference).
pub type Vector = nalgebra::Complex<f64>;

pub const FORMAT: &str = "rotorwatch-baseline";
/// Version 2 adds the 2X scatter matrix, version 3 the bearing scores, version 4 centred bands
/// (keys are band centres in rpm, before: band indices rpm / band_rpm) and the transients,
/// version 5 the sequential rule's 2X series and model (older bands learn them afresh),
/// version 6 the 1X and 3X scatter the 1X rule and the cause ranking read (older bands learn
/// them from their next windows);
/// version 1 files (isotropic scatter only), version 2 files (no bearing scores: those bands
/// relearn them) and version 3 files still load, their band indices turned into centres.
pub const VERSION: u32 = 6;

/// Statistics of one band (Welford running mean and scatter of the 2X vector).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BandStats {
    pub n: usize,
    pub learned: bool,
    pub mean1: [f64; 2],
    pub mean2: [f64; 2],
    /// Sum of squared distances of the 2X vectors from their running mean, m^2.
    pub m2: f64,
    /// Co-moment sums of the 2X vectors' (re, im) about their running mean: [xx, xy, yy], m^2.
    /// Version 1 files lack it; loading them fills it as isotropic from `m2`.
    #[serde(default)]
    pub cov2: [f64; 3],
    /// When the band finished learning, Unix ns (set by the daemon; older files lack it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_unix_ns: Option<u64>,
    /// The 2X series the sequential rule's model is fitted to: (window sequence number,
    /// [re, im] m), oldest first (version 5).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seq: Vec<(u64, [f64; 2])>,
    /// The sequential rule's model, once fitted (version 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ar: Option<super::sequential::ArModel>,
    /// The 1X vectors' mean and scatter (version 6), for the 1X rule and the cause ranking.
    #[serde(default)]
    pub h1: VecStats,
    /// The 3X vectors' mean and scatter (version 6), for the cause ranking.
    #[serde(default)]
    pub h3: VecStats,
}

/// Welford running mean and scatter of one order's vector.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VecStats {
    pub n: usize,
    pub mean: [f64; 2],
    /// Co-moment sums about the running mean: [re re, re im, im im], (unit)^2.
    pub cov: [f64; 3],
}

impl VecStats {
    pub fn add(&mut self, v: Vector) {
        self.n += 1;
        let m = self.mean();
        let n = m + (v - m) / self.n as f64;
        let (d_old, d_new) = (v - m, v - n);
        self.cov[0] += d_old.re * d_new.re;
        self.cov[1] += d_old.re * d_new.im;
        self.cov[2] += d_old.im * d_new.im;
        self.mean = [n.re, n.im];
    }
    pub fn mean(&self) -> Vector {
        Vector::new(self.mean[0], self.mean[1])
    }
    /// Sample covariance [re re, re im, im im] (zero below two vectors).
    pub fn covariance(&self) -> [f64; 3] {
        if self.n < 2 {
            return [0.0; 3];
        }
        let k = (self.n - 1) as f64;
        self.cov.map(|c| c / k)
    }
    /// RMS distance of the vectors from their mean.
    pub fn rms(&self) -> f64 {
        let c = self.covariance();
        (c[0] + c[2]).max(0.0).sqrt()
    }
}

/// Principal axes of the learned 2X scatter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScatterAxes {
    /// Unit phasor along the major axis.
    pub major: Vector,
    /// Standard deviations along the major and minor axes, m.
    pub sd_major: f64,
    pub sd_minor: f64,
}

impl BandStats {
    pub fn add(&mut self, v1: Vector, v2: Vector) {
        self.n += 1;
        let k = self.n as f64;
        let (m1, m2) = (self.mean1(), self.mean2());
        let n1 = m1 + (v1 - m1) / k;
        let n2 = m2 + (v2 - m2) / k;
        self.m2 += ((v2 - m2).conj() * (v2 - n2)).re;
        let (d_old, d_new) = (v2 - m2, v2 - n2);
        self.cov2[0] += d_old.re * d_new.re;
        self.cov2[1] += d_old.re * d_new.im;
        self.cov2[2] += d_old.im * d_new.im;
        self.mean1 = [n1.re, n1.im];
        self.mean2 = [n2.re, n2.im];
    }
    pub fn mean1(&self) -> Vector {
        Vector::new(self.mean1[0], self.mean1[1])
    }
    pub fn mean2(&self) -> Vector {
        Vector::new(self.mean2[0], self.mean2[1])
    }
    /// RMS distance of the learned 2X vectors from their mean, m.
    pub fn scatter2(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2.max(0.0) / (self.n - 1) as f64).sqrt()
        }
    }
    /// Sample covariance of the 2X vectors [re re, re im, im im] (zero below two).
    pub fn covariance2(&self) -> [f64; 3] {
        if self.n < 2 {
            return [0.0; 3];
        }
        self.cov2.map(|c| c / (self.n - 1) as f64)
    }
    /// Principal axes of the 2X scatter (sample covariance).
    pub fn scatter_axes(&self) -> ScatterAxes {
        if self.n < 2 {
            return ScatterAxes {
                major: Vector::new(1.0, 0.0),
                sd_major: 0.0,
                sd_minor: 0.0,
            };
        }
        let [a, b, c] = self.covariance2();
        // Eigen-decomposition of [[a, b], [b, c]] in closed form.
        let mid = 0.5 * (a + c);
        let half = (0.25 * (a - c) * (a - c) + b * b).sqrt();
        let angle = 0.5 * (2.0 * b).atan2(a - c);
        ScatterAxes {
            major: Vector::from_polar(1.0, angle),
            sd_major: (mid + half).max(0.0).sqrt(),
            sd_minor: (mid - half).max(0.0).sqrt(),
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Baseline {
    pub format: String,
    pub version: u32,
    pub band_rpm: f64,
    /// channel -> band centre, rpm -> stats.
    pub channels: BTreeMap<String, BTreeMap<i64, BandStats>>,
    /// channel -> band centre -> bearing families' scores (version 3).
    #[serde(default)]
    pub bearing: BTreeMap<String, BTreeMap<i64, super::bearing::BearingStats>>,
    /// channel -> direction -> the healthy transient (version 4), read against the keyphasor.
    #[serde(default)]
    pub transients:
        BTreeMap<String, BTreeMap<super::transient::Direction, super::transient::TransientRecord>>,
    /// The same for transients read without a keyphasor (phases against the 1X): what is not
    /// synchronous with the shaft reads differently there, so each kind has its own baseline.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub transients_1x:
        BTreeMap<String, BTreeMap<super::transient::Direction, super::transient::TransientRecord>>,
}

#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error("{path}: cannot read baseline: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a rotorwatch baseline: {message}")]
    Format { path: String, message: String },
    #[error("{path}: baseline has band width {file} rpm, the configuration {config} rpm")]
    BandMismatch {
        path: String,
        file: f64,
        config: f64,
    },
}

impl Baseline {
    pub fn new(band_rpm: f64) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            band_rpm,
            channels: BTreeMap::new(),
            bearing: BTreeMap::new(),
            transients: BTreeMap::new(),
            transients_1x: BTreeMap::new(),
        }
    }

    /// The band of channel `ch` a window at `rpm` belongs to: the nearest band centre within
    /// half a band width, else a new band centred on `rpm` (rounded to 1 rpm).
    pub fn band_of(&self, ch: &str, rpm: f64) -> i64 {
        let near = self.channels.get(ch).and_then(|m| {
            m.keys()
                .map(|&k| (k, (k as f64 - rpm).abs()))
                .filter(|&(_, d)| d <= 0.5 * self.band_rpm)
                .min_by(|a, b| a.1.total_cmp(&b.1))
        });
        near.map_or(rpm.round() as i64, |(k, _)| k)
    }

    /// Centres of the learned bands of `ch`, rpm (ascending).
    pub fn learned_centres(&self, ch: &str) -> Vec<i64> {
        self.channels.get(ch).map_or(vec![], |m| {
            m.iter()
                .filter(|(_, s)| s.learned)
                .map(|(&k, _)| k)
                .collect()
        })
    }

    pub fn bearing_mut(&mut self, ch: &str, band: i64) -> &mut super::bearing::BearingStats {
        self.bearing
            .entry(ch.to_string())
            .or_default()
            .entry(band)
            .or_default()
    }

    pub fn band_mut(&mut self, ch: &str, band: i64) -> &mut BandStats {
        self.channels
            .entry(ch.to_string())
            .or_default()
            .entry(band)
            .or_default()
    }

    /// The oldest and newest learning times of the learned bands, Unix ns (bands without one
    /// are left out).
    pub fn learned_times(&self) -> (Option<u64>, Option<u64>) {
        let t = || {
            self.channels
                .values()
                .flat_map(|b| b.values())
                .filter(|s| s.learned)
                .filter_map(|s| s.learned_unix_ns)
        };
        (t().min(), t().max())
    }

    pub fn learned_bands(&self) -> usize {
        self.channels
            .values()
            .flat_map(|b| b.values())
            .filter(|s| s.learned)
            .count()
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("baseline serialises")
    }

    /// Parses a baseline file's text; `path` names it in errors.
    pub fn from_json(text: &str, path: &str, band_rpm: f64) -> Result<Self, BaselineError> {
        let mut b: Baseline = serde_json::from_str(text).map_err(|e| BaselineError::Format {
            path: path.into(),
            message: e.to_string(),
        })?;
        if b.format != FORMAT || !(1..=VERSION).contains(&b.version) {
            return Err(BaselineError::Format {
                path: path.into(),
                message: format!(
                    "format {:?} version {} (want {FORMAT:?} {VERSION})",
                    b.format, b.version
                ),
            });
        }
        if b.band_rpm != band_rpm {
            return Err(BaselineError::BandMismatch {
                path: path.into(),
                file: b.band_rpm,
                config: band_rpm,
            });
        }
        if b.version == 1 {
            // Version 1 kept only the total scatter: take it as isotropic.
            for st in b.channels.values_mut().flat_map(|m| m.values_mut()) {
                st.cov2 = [0.5 * st.m2, 0.0, 0.5 * st.m2];
            }
        }
        if b.version < 4 {
            // Band index k covered [k, k + 1) x band_rpm: its centre.
            let centre = |k: i64| ((k as f64 + 0.5) * band_rpm).round() as i64;
            for m in b.channels.values_mut() {
                *m = std::mem::take(m)
                    .into_iter()
                    .map(|(k, v)| (centre(k), v))
                    .collect();
            }
            for m in b.bearing.values_mut() {
                *m = std::mem::take(m)
                    .into_iter()
                    .map(|(k, v)| (centre(k), v))
                    .collect();
            }
        }
        b.version = VERSION;
        Ok(b)
    }
}
