//! The sample-source contract the daemon's ingest reads: the twin simulator and recording replays
//! both produce frames of all channels at one rate, with the shaft speed and keyphasor marks.

/// One measured channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub name: String,
    pub units: String,
    pub location: String,
}

/// Consecutive samples of every channel, starting at `first_sample_time_ns`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    pub first_sample_time_ns: u64,
    pub rate_hz: f64,
    /// One vector per channel, all the same length.
    pub samples: Vec<Vec<f32>>,
    /// Mean shaft speed over the frame, rpm.
    pub speed_rpm: f64,
    /// Keyphasor marks (once per revolution) inside the frame, ns.
    pub keyphasor_ns: Vec<u64>,
}

impl Frame {
    pub fn len(&self) -> usize {
        self.samples.first().map_or(0, Vec::len)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A source of frames. `next_frame` fills `out` (reusing its buffers) and returns false at the
/// end of a finite source.
pub trait SampleSource {
    fn channels(&self) -> &[ChannelInfo];
    fn rate_hz(&self) -> f64;
    fn next_frame(&mut self, out: &mut Frame) -> Result<bool, SourceError>;
    /// A problem the source met and read past or stopped at (a damaged recording), once, for
    /// the log and the results.
    fn take_notice(&mut self) -> Option<String> {
        None
    }
}

#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {message}")]
pub struct SourceError {
    pub source_name: String,
    pub message: String,
}
