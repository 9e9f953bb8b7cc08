//! One window's CEEMDAN-CWT analysis: decompose, choose the rotor band, read 1X..4X from the
//! raw FFT and from the CWT of the band sum. Built once per window length and reused.

use rustfft::FftPlanner;

use std::sync::Arc;

use super::ceemdan::{CeemdanConfig, CeemdanPlan, CeemdanWorkspace};
use super::cwt::Morlet;
use super::emd::{DecomposeError, Decomposition};
use super::orders::{cwt_orders, estimate_speed, fft_orders, line_excess_db, OrderReading, Ridge, SpeedSource};
use super::select::{select_rotor_band, sum_of, BandSelection, SelectConfig};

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
    /// The rotor-band signal (sum of the chosen IMFs).
    pub band: Vec<f64>,
}

/// Reusable analyzer for windows of one length.
pub struct WindowAnalyzer {
    plan: Arc<CeemdanPlan>,
    ws: CeemdanWorkspace,
    planner: FftPlanner<f32>,
    planner64: FftPlanner<f64>,
    spectrum: Vec<rustfft::num_complex::Complex<f64>>,
    pub select: SelectConfig,
    pub wavelet: Morlet,
    /// How the CWT ridge is read over time (the mean unless configured).
    pub ridge: Ridge,
    pub rate_hz: f64,
}

impl WindowAnalyzer {
    /// Build the CEEMDAN plan for `len`-sample windows at `rate_hz`.
    ///
    /// # Errors
    /// As [`CeemdanPlan::new`].
    pub fn new(len: usize, rate_hz: f64, ceemdan: CeemdanConfig, select: SelectConfig, wavelet: Morlet) -> Result<Self, DecomposeError> {
        Ok(Self::with_plan(Arc::new(CeemdanPlan::new(len, ceemdan)?), rate_hz, select, wavelet))
    }

    /// An analyzer on a plan shared with others (the daemon's workers share one).
    pub fn with_plan(plan: Arc<CeemdanPlan>, rate_hz: f64, select: SelectConfig, wavelet: Morlet) -> Self {
        WindowAnalyzer { plan, ws: CeemdanWorkspace::default(), planner: FftPlanner::new(), planner64: FftPlanner::new(), spectrum: Vec::new(), select, wavelet, ridge: Ridge::Mean, rate_hz }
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
    pub fn analyze(&mut self, x: &[f64], speed: Speed, previous: Option<&[usize]>) -> Result<WindowAnalysis, AnalysisError> {
        let d = self.plan.decompose_with(x, &mut self.ws)?;
        let (speed_hz, speed_source) = match speed {
            Speed::Known { hz, source } => (hz, source),
            Speed::Estimate { min_hz, max_hz } => {
                let e = estimate_speed(x, self.rate_hz, min_hz, max_hz).ok_or(AnalysisError::NoSpeed { min_hz, max_hz })?;
                (e.speed_hz, SpeedSource::Estimated)
            }
        };
        let selection = select_rotor_band(&d.imfs, self.rate_hz, speed_hz, &self.select, previous);
        let band = sum_of(&d.imfs, &selection.chosen, x.len());
        let fft = fft_orders(x, self.rate_hz, speed_hz, 4);
        let cwt = cwt_orders(&band, self.rate_hz, speed_hz, 4, self.wavelet, self.ridge, &mut self.planner);
        let line_db_2x = line_excess_db(x, self.rate_hz, 2.0 * speed_hz, speed_hz, &mut self.planner64, &mut self.spectrum);
        Ok(WindowAnalysis { speed_hz, speed_source, fft, cwt, line_db_2x, selection, decomposition: d, band })
    }
}
