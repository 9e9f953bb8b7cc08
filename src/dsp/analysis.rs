//! One window's CEEMDAN-CWT analysis: decompose, choose the rotor band, read 1X..4X from the
//! raw FFT and from the CWT of the band sum. Built once per window length and reused.
//!
//! Optionally multi-rate ([`WindowAnalyzer::with_decimation`], a research option of `rotorwatch
//! study`, not of the daemon): the window is low-passed and decimated by a whole factor before
//! everything else. It failed its validation against the full-rate method (docs/benchmarks.md:
//! the rotor band's IMF boundaries move with the rate and the 2X reading with them), so the
//! daemon always analyses at full rate.

use rustfft::FftPlanner;

use std::sync::Arc;

use super::ceemdan::{CeemdanConfig, CeemdanPlan, CeemdanWorkspace};
use super::cwt::Morlet;
use super::emd::{DecomposeError, Decomposition};
use super::orders::{
    cwt_orders_into, estimate_speed, fft_orders_into, line_excess_db, CwtOrders, LineScratch,
    OrderReading, Ridge, SpeedSource, WindowedSignal,
};
use super::select::{select_rotor_band_into, sum_into, BandSelection, SelectConfig, SelectScratch};

/// How the running speed of a window is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Given (a speed channel, a keyphasor or the user), in Hz.
    Known { hz: f64, source: SpeedSource },
    /// Estimate from the signal within this range, Hz.
    Estimate { min_hz: f64, max_hz: f64 },
}

/// Errors of a window analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    #[error(transparent)]
    Decompose(#[from] DecomposeError),
    #[error("no running speed found between {min_hz:.2} and {max_hz:.2} Hz (no harmonic family stands out); give the speed")]
    NoSpeed { min_hz: f64, max_hz: f64 },
    #[error("2X at {two_x_hz:.1} Hz is above the decimated analysis's passband ({passband_hz:.1} Hz with analysis.decimate = {factor}): lower the factor")]
    AboveDecimatedBand {
        two_x_hz: f64,
        passband_hz: f64,
        factor: usize,
    },
}

/// The result for one window.
#[derive(Debug, Clone)]
pub struct WindowAnalysis {
    pub speed_hz: f64,
    pub speed_source: SpeedSource,
    /// 1X..4X of the raw window (Hann DTFT).
    pub fft: Vec<OrderReading>,
    /// 1X..4X of the rotor band (CWT ridge outside the cone of influence).
    pub cwt: Vec<OrderReading>,
    /// The raw window's 2X line over its neighbouring spectral floor, dB
    /// ([`line_excess_db`]).
    pub line_db_2x: f64,
    pub selection: BandSelection,
    pub decomposition: Decomposition,
    /// The rotor-band signal (sum of the chosen IMFs), at the analysis rate.
    pub band: Vec<f64>,
    /// The window as analysed: the decimated window when multi-rate, else empty (the input).
    pub decimated: Vec<f64>,
    /// The rate of `band` and `decimated`, Hz.
    pub rate_hz: f64,
}

impl Default for WindowAnalysis {
    fn default() -> Self {
        WindowAnalysis {
            speed_hz: 0.0,
            speed_source: SpeedSource::Channel,
            fft: Vec::new(),
            cwt: Vec::new(),
            line_db_2x: 0.0,
            selection: BandSelection::default(),
            decomposition: Decomposition::default(),
            band: Vec::new(),
            decimated: Vec::new(),
            rate_hz: 0.0,
        }
    }
}

/// Reusable analyzer for windows of one length.
pub struct WindowAnalyzer {
    plan: Arc<CeemdanPlan>,
    ws: CeemdanWorkspace,
    planner: FftPlanner<f32>,
    planner64: FftPlanner<f64>,
    /// Reused per window: the selection's spectra, the raw orders' window, the ridge rows'
    /// plan, the 2X line's spectrum.
    select_scratch: SelectScratch,
    windowed: WindowedSignal,
    orders: CwtOrders,
    line: LineScratch,
    pub select: SelectConfig,
    pub wavelet: Morlet,
    /// How the CWT ridge is read over time (the mean unless configured).
    pub ridge: Ridge,
    /// The input's rate, Hz.
    pub rate_hz: f64,
    /// Multi-rate: the whole decimation factor, the resampler, and the reflected input.
    decimate: usize,
    resampler: Option<super::resample::Resampler>,
    padded: Vec<f64>,
}

/// Highest frequency a decimated analysis reads unattenuated, as a fraction of its rate (the
/// resampler's passband edge).
pub const DECIMATED_PASSBAND: f64 = 0.40;

impl WindowAnalyzer {
    /// Build the CEEMDAN plan for `len`-sample windows at `rate_hz`.
    ///
    /// # Errors
    /// As [`CeemdanPlan::new`].
    pub fn new(
        len: usize,
        rate_hz: f64,
        ceemdan: CeemdanConfig,
        select: SelectConfig,
        wavelet: Morlet,
    ) -> Result<Self, DecomposeError> {
        Ok(Self::with_plan(
            Arc::new(CeemdanPlan::new(len, ceemdan)?),
            rate_hz,
            select,
            wavelet,
        ))
    }

    /// An analyzer on a plan shared with others (the daemon's workers share one).
    pub fn with_plan(
        plan: Arc<CeemdanPlan>,
        rate_hz: f64,
        select: SelectConfig,
        wavelet: Morlet,
    ) -> Self {
        WindowAnalyzer {
            plan,
            ws: CeemdanWorkspace::default(),
            planner: FftPlanner::new(),
            planner64: FftPlanner::new(),
            select_scratch: SelectScratch::default(),
            windowed: WindowedSignal::default(),
            orders: CwtOrders::default(),
            line: LineScratch::default(),
            select,
            wavelet,
            ridge: Ridge::Mean,
            rate_hz,
            decimate: 1,
            resampler: None,
            padded: Vec::new(),
        }
    }

    /// The same analyzer decimating each window by `factor` first (1: full rate). The plan
    /// must then be for windows `factor` times shorter.
    pub fn with_decimation(mut self, factor: usize) -> Self {
        self.decimate = factor.max(1);
        self.resampler =
            (self.decimate > 1).then(|| super::resample::Resampler::new(self.decimate as f64, 1.0));
        self
    }

    /// The rate the decomposition and readings run at, Hz.
    pub fn analysis_rate_hz(&self) -> f64 {
        self.rate_hz / self.decimate as f64
    }

    /// `x` decimated into `out`: reflected at both ends by whole multiples of the factor
    /// beyond the kernel's reach (no zero-padding edge), resampled, trimmed to `x.len() / d`.
    fn decimate_into(&mut self, x: &[f64], out: &mut Vec<f64>) {
        let (d, r) = (
            self.decimate,
            self.resampler.as_ref().expect("set with the factor"),
        );
        let pad = r.half_width().div_ceil(d) * d;
        let pad = pad.min(x.len().saturating_sub(1) / d * d);
        // Odd reflection about the end samples: value and slope carry on, so the low-pass
        // leaves no edge transient.
        let (first, last) = (x[0], x[x.len() - 1]);
        self.padded.clear();
        self.padded
            .extend(x[1..=pad].iter().rev().map(|v| 2.0 * first - v));
        self.padded.extend_from_slice(x);
        self.padded.extend(
            x[x.len() - 1 - pad..x.len() - 1]
                .iter()
                .rev()
                .map(|v| 2.0 * last - v),
        );
        r.process_into(&self.padded, out);
        out.drain(..pad / d);
        out.truncate(x.len() / d);
    }

    /// The same analyzer reading its CWT ridges by `ridge`.
    pub fn with_ridge(mut self, ridge: Ridge) -> Self {
        self.ridge = ridge;
        self
    }

    /// The FFT planner the CWT readings use (its plans are reused across windows).
    pub fn planner(&mut self) -> &mut FftPlanner<f32> {
        &mut self.planner
    }

    pub fn plan(&self) -> &CeemdanPlan {
        &self.plan
    }

    /// Analyse one window; `previous` is the last window's band choice on this channel.
    ///
    /// # Errors
    /// [`AnalysisError`] for a signal the decomposition rejects or an unknown speed.
    pub fn analyze(
        &mut self,
        x: &[f64],
        speed: Speed,
        previous: Option<&[usize]>,
    ) -> Result<WindowAnalysis, AnalysisError> {
        let mut out = WindowAnalysis::default();
        self.analyze_into(x, speed, previous, &mut out)?;
        Ok(out)
    }

    /// [`WindowAnalyzer::analyze`] into `out`, whose buffers are reused: at full rate, with a
    /// one-thread plan and a known speed, a window allocates nothing once the buffers have
    /// grown (tests/alloc_per_window.rs). `out` is unspecified on error.
    ///
    /// # Errors
    /// As [`WindowAnalyzer::analyze`].
    pub fn analyze_into(
        &mut self,
        x: &[f64],
        speed: Speed,
        previous: Option<&[usize]>,
        out: &mut WindowAnalysis,
    ) -> Result<(), AnalysisError> {
        let mut decimated = std::mem::take(&mut out.decimated);
        decimated.clear();
        let (x, rate) = if self.decimate > 1 {
            self.decimate_into(x, &mut decimated);
            (&decimated[..], self.analysis_rate_hz())
        } else {
            (x, self.rate_hz)
        };
        let result = self.analyze_at(x, rate, speed, previous, out);
        out.decimated = decimated;
        result
    }

    fn analyze_at(
        &mut self,
        x: &[f64],
        rate: f64,
        speed: Speed,
        previous: Option<&[usize]>,
        out: &mut WindowAnalysis,
    ) -> Result<(), AnalysisError> {
        self.plan
            .decompose_into(x, &mut self.ws, &mut out.decomposition)?;
        let (speed_hz, speed_source) = match speed {
            Speed::Known { hz, source } => (hz, source),
            Speed::Estimate { min_hz, max_hz } => {
                let e = estimate_speed(x, rate, min_hz, max_hz)
                    .ok_or(AnalysisError::NoSpeed { min_hz, max_hz })?;
                (e.speed_hz, SpeedSource::Estimated)
            }
        };
        if self.decimate > 1 && 2.0 * speed_hz > DECIMATED_PASSBAND * rate {
            return Err(AnalysisError::AboveDecimatedBand {
                two_x_hz: 2.0 * speed_hz,
                passband_hz: DECIMATED_PASSBAND * rate,
                factor: self.decimate,
            });
        }
        let imfs = &out.decomposition.imfs;
        select_rotor_band_into(
            imfs,
            rate,
            speed_hz,
            &self.select,
            previous,
            &mut self.select_scratch,
            &mut out.selection,
        );
        sum_into(imfs, &out.selection.chosen, x.len(), &mut out.band);
        fft_orders_into(x, rate, speed_hz, 4, &mut self.windowed, &mut out.fft);
        cwt_orders_into(
            &out.band,
            rate,
            speed_hz,
            4,
            self.wavelet,
            self.ridge,
            &mut self.planner,
            &mut self.orders,
            &mut out.cwt,
        );
        out.line_db_2x = line_excess_db(
            x,
            rate,
            2.0 * speed_hz,
            speed_hz,
            &mut self.planner64,
            &mut self.line,
        );
        (out.speed_hz, out.speed_source, out.rate_hz) = (speed_hz, speed_source, rate);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::synth::{rotor_window, RotorWindowSpec};

    fn config() -> CeemdanConfig {
        CeemdanConfig {
            ensemble: 20,
            max_imfs: Some(10),
            ..CeemdanConfig::default()
        }
    }

    #[test]
    fn decimating_keeps_the_window_in_band_and_aligned_to_its_samples() {
        let n = 32768;
        let mut an = WindowAnalyzer::new(
            n / 8,
            8192.0,
            config(),
            SelectConfig::default(),
            Morlet::default(),
        )
        .unwrap()
        .with_decimation(8);
        assert_eq!(an.analysis_rate_hz(), 1024.0);
        let x: Vec<f64> = (0..n)
            .map(|i| {
                (std::f64::consts::TAU * 33.3 * i as f64 / 8192.0).sin()
                    + 0.5 * (std::f64::consts::TAU * 2500.0 * i as f64 / 8192.0).sin()
            })
            .collect();
        let mut y = Vec::new();
        an.decimate_into(&x, &mut y);
        assert_eq!(y.len(), n / 8);
        // Output k is the in-band part at input sample 8 k; the 2500 Hz tone is gone. The
        // last few outputs feel the end (inside the CWT's cone of influence, never read).
        let ends = 2 * an.resampler.as_ref().unwrap().half_width() / 8;
        let worst = y[..y.len() - ends]
            .iter()
            .enumerate()
            .map(|(k, v)| {
                (v - (std::f64::consts::TAU * 33.3 * (8 * k) as f64 / 8192.0).sin()).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst < 2e-3, "{worst}");
    }

    #[test]
    fn a_decimated_analysis_runs_at_the_lower_rate_and_refuses_a_2x_above_its_passband() {
        let spec = RotorWindowSpec::default();
        let mut dec = WindowAnalyzer::new(
            spec.len / 8,
            spec.rate_hz,
            config(),
            SelectConfig::default(),
            Morlet::default(),
        )
        .unwrap()
        .with_decimation(8);
        let w = rotor_window(&spec, 2);
        let b = dec
            .analyze(
                &w.signal,
                Speed::Known {
                    hz: spec.speed_hz,
                    source: SpeedSource::Channel,
                },
                None,
            )
            .unwrap();
        assert_eq!(
            (b.rate_hz, b.band.len(), b.decimated.len()),
            (1024.0, spec.len / 8, spec.len / 8)
        );
        // The raw FFT orders of the decimated window are the full-rate ones (the passband is flat).
        for k in 0..4 {
            assert!(
                (b.fft[k].amplitude / spec.orders[k] - 1.0).abs() < 0.03,
                "{}X {}",
                k + 1,
                b.fft[k].amplitude
            );
        }
        // A speed whose 2X is above the passband is refused, not read attenuated.
        let w = rotor_window(
            &RotorWindowSpec {
                speed_hz: 250.0,
                ..RotorWindowSpec::default()
            },
            1,
        );
        let e = dec
            .analyze(
                &w.signal,
                Speed::Known {
                    hz: 250.0,
                    source: SpeedSource::Channel,
                },
                None,
            )
            .unwrap_err();
        assert!(matches!(e, AnalysisError::AboveDecimatedBand { .. }), "{e}");
    }
}
