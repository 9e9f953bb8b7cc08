//! Crack depth for raised crack alerts (`[depth]`, opt-in): the twin's sensitivity tables
//! ([`SensitivityTable`]) per learned speed band, built from the rig's twin scenario on a
//! thread of their own and cached beside the baseline under a hash of everything they depend on
//! (the scenario, the analysis, the depths, the speed), so a changed twin config builds new ones
//! and a restart reads the old ones in milliseconds. The fit is [`SensitivityTable::estimate`].
//!
//! Determinism: the tracking stage asks for a band's table when the band is learned (or loaded)
//! and, at a depth alert, waits for it if it is still being built, so a replay at full pace
//! gives the same depth alerts as live.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;

use anyhow::{anyhow, Context, Result};
use serde::{Deserialize, Serialize};

use crate::dsp::analysis::{Speed, WindowAnalysis, WindowAnalyzer};
use crate::dsp::ceemdan::CeemdanPlan;
use crate::dsp::cwt::Morlet;
use crate::dsp::orders::{Ridge, SpeedSource};
use crate::dsp::select::SelectConfig;
use crate::monitor::depth::{DepthEstimate, SensitivityTable};
use crate::monitor::{referenced_orders, Vector};
use crate::twin::scenario::Scenario;
use crate::twin::sim::Simulator;

/// The relative model error of a table's change: what rig assemblies and the analysis move the
/// crack's 2X response by (assemblies 1, 2 and 7 on the twin: within 8 %).
pub const MODEL_REL: f64 = 0.1;

/// A cache file larger than this is not a table of ours: refused before it is read.
const MAX_CACHE_BYTES: u64 = 1 << 20;

pub use crate::monitor::depth::DepthSection;

/// One window of the twin's channels as the daemon's workers read it: per channel the analysis
/// and its 1X..4X against the keyphasor at the window centre.
pub struct TwinWindow {
    pub rpm: f64,
    pub channels: Vec<(WindowAnalysis, Vec<Vector>)>,
}

/// Runs `sc` through the twin for `windows` windows of `n` samples and analyses its outputs
/// `chans` (indices into the simulator's outputs) with `an`, each channel's band choice carried
/// to its next window as a worker does; `each` gets every window.
pub fn twin_windows(
    sc: &Scenario,
    an: &mut WindowAnalyzer,
    n: usize,
    windows: usize,
    chans: &[usize],
    mut each: impl FnMut(usize, TwinWindow) -> Result<()>,
) -> Result<()> {
    let mut sim = Simulator::new(sc)?;
    let length_s = n as f64 / sc.rate_hz;
    let mut prev: Vec<Option<Vec<usize>>> = vec![None; chans.len()];
    let mut xy: Vec<Vec<f64>> = chans.iter().map(|_| Vec::with_capacity(n)).collect();
    let mut marks = Vec::new();
    for k in 0..windows {
        xy.iter_mut().for_each(Vec::clear);
        marks.clear();
        for _ in 0..n {
            let (v, mark) = sim.next_sample();
            for (x, &c) in xy.iter_mut().zip(chans) {
                x.push(v[c]);
            }
            marks.extend(mark.map(|t| (t * 1e9).round() as u64));
        }
        let rpm = sc.rpm_at(k as f64 * length_s);
        let centre_ns = (((k as f64 + 0.5) * length_s) * 1e9).round() as u64;
        let mut channels = Vec::with_capacity(chans.len());
        for (c, x) in xy.iter().enumerate() {
            let w = an.analyze(
                x,
                Speed::Known {
                    hz: rpm / 60.0,
                    source: SpeedSource::Channel,
                },
                prev[c].as_deref(),
            )?;
            prev[c] = Some(w.selection.chosen.clone());
            let v = referenced_orders(&w.cwt, &marks, centre_ns, w.speed_hz);
            channels.push((w, v));
        }
        each(k, TwinWindow { rpm, channels })?;
    }
    Ok(())
}

/// The analysed channels' indices among the twin scenario's outputs, which must carry them by
/// name, at the source's rate and not integrated (the table reads the twin's outputs as they are).
pub fn twin_outputs(
    sc: &Scenario,
    analysed: &[String],
    integrate: &[Option<(f64, u32)>],
    rate_hz: f64,
) -> Result<Vec<usize>> {
    let sim = Simulator::new(sc).map_err(|e| anyhow!("depth.scenario {:?}: {e}", sc.name))?;
    let names: Vec<&str> = crate::source::SampleSource::channels(&sim)
        .iter()
        .map(|c| c.name.as_str())
        .collect();
    anyhow::ensure!((sc.rate_hz - rate_hz).abs() < 1e-9, "depth: the twin scenario {:?} runs at {} Hz, the source at {rate_hz} Hz; the table needs the source's rate", sc.name, sc.rate_hz);
    analysed
        .iter()
        .zip(integrate.iter().chain(std::iter::repeat(&None)))
        .map(|(a, i)| {
            anyhow::ensure!(i.is_none(), "depth: channel {a} is integrated before the analysis (analysis.integrate); the table reads the twin's outputs as they are");
            names.iter().position(|n| n == a).ok_or_else(|| anyhow!("depth: channel {a} is not an output of the twin scenario {:?} (it has {}); name the analysed channels as the twin's outputs (window.channels)", sc.name, names.join(", ")))
        })
        .collect()
}

/// The crack's own 2X at `rpm` and `depth` on channels `chans`: the rig's model at that steady
/// speed with the crack throughout and no interference, the second window's 2X ([re, im]).
pub fn crack_2x(
    base: &Scenario,
    chans: &[usize],
    rpm: f64,
    depth: f64,
    seed: u64,
    n: usize,
    an: &mut WindowAnalyzer,
) -> Result<Vec<[f64; 2]>> {
    let sc = steady_model(base, rpm, depth, seed, n);
    let mut out = Vec::new();
    twin_windows(&sc, an, n, 2, chans, |k, w| {
        if k == 1 {
            out = w.channels.iter().map(|(_, v)| [v[1].re, v[1].im]).collect();
        }
        Ok(())
    })?;
    Ok(out)
}

/// `base`'s rotor at a steady `rpm` for two windows of `n` samples, the crack at `depth`
/// throughout, no interference and no unbalance change: what a run's profile, crack growth,
/// name and seed do not change.
fn steady_model(base: &Scenario, rpm: f64, depth: f64, seed: u64, n: usize) -> Scenario {
    let mut sc = base.clone();
    sc.name.clear();
    sc.description.clear();
    sc.interference.enabled = false;
    sc.speed = Default::default();
    sc.speed.rpm = rpm;
    sc.crack.depth_ratio = depth;
    sc.crack.growth.clear();
    sc.unbalance_change = Default::default();
    sc.seed = seed;
    sc.duration_s = 2.0 * n as f64 / sc.rate_hz;
    sc
}

/// The table's depths: 0 and then `depths`.
pub fn table_depths(depths: &[f64]) -> Vec<f64> {
    std::iter::once(0.0)
        .chain(depths.iter().copied().filter(|&d| d > 0.0))
        .collect()
}

/// The table at `rpm` from per-depth 2X readings (`v2[depth][channel]`, the first at depth 0).
pub fn table_of(rpm: f64, depths: Vec<f64>, v2: &[Vec<[f64; 2]>]) -> SensitivityTable {
    let chans = v2.first().map_or(0, Vec::len);
    let changes = (0..chans)
        .map(|c| {
            v2.iter()
                .map(|r| [r[c][0] - v2[0][c][0], r[c][1] - v2[0][c][1]])
                .collect()
        })
        .collect();
    SensitivityTable {
        rpm,
        depths,
        changes,
    }
}

/// The seed of the table's twin runs: one fixed draw, so a table is a function of its key.
pub const TABLE_SEED: u64 = 77;

/// What a daemon's tables are built from.
pub struct TableSpec {
    pub scenario: Scenario,
    /// Indices of the analysed channels among the twin's outputs.
    pub outputs: Vec<usize>,
    pub depths: Vec<f64>,
    pub plan: Arc<CeemdanPlan>,
    pub ridge: Ridge,
    /// Window length, samples.
    pub n: usize,
    /// Identifies the analysis (ensemble, noise, rule) in the cache key.
    pub analysis_key: String,
}

impl TableSpec {
    /// A 16-hex-digit FNV-1a hash of everything a table at `band_rpm` depends on.
    fn key(&self, band_rpm: i64) -> String {
        let model = steady_model(&self.scenario, 0.0, 0.0, TABLE_SEED, self.n);
        let text = format!(
            "v1|{}|{:?}|{:?}|{:?}|{}|{}|{band_rpm}",
            serde_json::to_string(&model).unwrap_or_default(),
            self.outputs,
            self.depths,
            self.ridge,
            self.n,
            self.analysis_key
        );
        let h = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
        });
        format!("{h:016x}")
    }

    /// Builds the table, one depth at a time; `stop` ends it between depths (the run is over).
    fn build(&self, band_rpm: i64, stop: &AtomicBool) -> Result<SensitivityTable> {
        let mut an = WindowAnalyzer::with_plan(
            self.plan.clone(),
            self.scenario.rate_hz,
            SelectConfig::default(),
            Morlet::default(),
        )
        .with_ridge(self.ridge);
        let ds = table_depths(&self.depths);
        let mut v2 = Vec::with_capacity(ds.len());
        for &d in &ds {
            anyhow::ensure!(
                !stop.load(Ordering::Relaxed),
                "stopped: the run ended before the table was built"
            );
            v2.push(crack_2x(
                &self.scenario,
                &self.outputs,
                band_rpm as f64,
                d,
                TABLE_SEED,
                self.n,
                &mut an,
            )?);
        }
        Ok(table_of(band_rpm as f64, ds, &v2))
    }
}

/// A cache file's content.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CachedTable {
    key: String,
    table: SensitivityTable,
}

/// Reads a cached table; a file that is not one (too big, not JSON, another key or shape) is an
/// error naming it.
fn load_cached(
    path: &Path,
    key: &str,
    channels: usize,
    depths: usize,
) -> Result<Option<SensitivityTable>> {
    let Ok(meta) = std::fs::metadata(path) else {
        return Ok(None);
    };
    anyhow::ensure!(
        meta.len() <= MAX_CACHE_BYTES,
        "{}: {} bytes, not a depth table (at most {MAX_CACHE_BYTES})",
        path.display(),
        meta.len()
    );
    let text = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let c: CachedTable = serde_json::from_slice(&text)
        .with_context(|| format!("{}: not a depth table", path.display()))?;
    let t = &c.table;
    anyhow::ensure!(
        c.key == key,
        "{}: key {:?}, expected {key:?}",
        path.display(),
        c.key
    );
    anyhow::ensure!(
        t.changes.len() == channels
            && t.depths.len() == depths
            && t.changes
                .iter()
                .all(|c| c.len() == depths && c.iter().flatten().all(|v| v.is_finite())),
        "{}: a table of another shape or with non-finite entries",
        path.display()
    );
    Ok(Some(c.table))
}

enum Slot {
    Building,
    Ready(SensitivityTable),
    Failed(String),
}

/// The daemon's tables: built on the `rw-depth` thread, one band at a time, in the order asked.
pub struct DepthTables {
    slots: BTreeMap<i64, Slot>,
    jobs: Option<mpsc::Sender<i64>>,
    done: mpsc::Receiver<(i64, Result<SensitivityTable, String>)>,
    thread: Option<std::thread::JoinHandle<()>>,
    stop: Arc<AtomicBool>,
}

impl DepthTables {
    /// Starts the builder; tables are cached as `<cache_dir>/<rig>.depth-<key>.json`.
    pub fn start(spec: TableSpec, cache_dir: PathBuf, rig: &str) -> Result<Self> {
        let (jobs, job_rx) = mpsc::channel::<i64>();
        let (done_tx, done) = mpsc::channel();
        let rig = rig.to_string();
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::Builder::new()
            .name("rw-depth".into())
            .spawn(move || {
                for band in job_rx {
                    let key = spec.key(band);
                    let path = cache_dir.join(format!("{rig}.depth-{key}.json"));
                    let (channels, depths) = (spec.outputs.len(), spec.depths.len() + 1);
                    let cached = load_cached(&path, &key, channels, depths).unwrap_or_else(|e| {
                        tracing::warn!(error = %format!("{e:#}"), "Depth table: the cached file is not used; building the table again.");
                        None
                    });
                    let r = match cached {
                        Some(t) => Ok(t),
                        None => {
                            let t0 = std::time::Instant::now();
                            let built = spec.build(band, &stopped).map_err(|e| format!("{e:#}"));
                            if let Ok(t) = &built {
                                tracing::info!(band_rpm = band, seconds = t0.elapsed().as_secs_f64(), file = %path.display(), "Depth table built from the twin.");
                                // Only a file that is not there is written: never one of another run's.
                                if !path.exists() {
                                    let c = CachedTable { key: key.clone(), table: t.clone() };
                                    if let Err(e) = serde_json::to_vec(&c).map_err(std::io::Error::other).and_then(|b| crate::recording::write_atomic(&path, &b)) {
                                        tracing::warn!(file = %path.display(), error = %e, "Depth table: not cached.");
                                    }
                                }
                            }
                            built
                        }
                    };
                    if done_tx.send((band, r)).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| anyhow!("depth: cannot start the table thread: {e}"))?;
        Ok(Self {
            slots: BTreeMap::new(),
            jobs: Some(jobs),
            done,
            thread: Some(thread),
            stop,
        })
    }

    /// Tables already built (a study's, at its speeds), keyed by their speed; no thread.
    pub fn ready(tables: Vec<SensitivityTable>) -> Self {
        let (_, done) = mpsc::channel();
        let slots = tables
            .into_iter()
            .map(|t| (t.rpm.round() as i64, Slot::Ready(t)))
            .collect();
        Self {
            slots,
            jobs: None,
            done,
            thread: None,
            stop: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Asks for the table of the band centred at `band_rpm` (does not wait).
    pub fn want(&mut self, band_rpm: i64) {
        if self.slots.contains_key(&band_rpm) {
            return;
        }
        let sent = self.jobs.as_ref().is_some_and(|j| j.send(band_rpm).is_ok());
        self.slots.insert(
            band_rpm,
            if sent {
                Slot::Building
            } else {
                Slot::Failed(format!("no table for the {band_rpm} rpm band"))
            },
        );
    }

    /// The band's table, waiting for it if it is being built.
    pub fn table(&mut self, band_rpm: i64) -> Result<&SensitivityTable, String> {
        self.want(band_rpm);
        while matches!(self.slots.get(&band_rpm), Some(Slot::Building)) {
            match self.done.recv() {
                Ok((band, r)) => {
                    self.slots
                        .insert(band, r.map_or_else(Slot::Failed, Slot::Ready));
                }
                Err(_) => {
                    self.slots.insert(
                        band_rpm,
                        Slot::Failed("the table thread has stopped".into()),
                    );
                }
            }
        }
        match self.slots.get(&band_rpm) {
            Some(Slot::Ready(t)) => Ok(t),
            Some(Slot::Failed(e)) => Err(e.clone()),
            _ => Err("no table".into()),
        }
    }

    /// A raised change's depth: `observed[i]` the 2X change of analysed channel `channels[i]`
    /// with its SD `sd[i]`.
    pub fn estimate(
        &mut self,
        band_rpm: i64,
        channels: &[usize],
        observed: &[Vector],
        sd: &[f64],
    ) -> Result<DepthEstimate, String> {
        let t = self.table(band_rpm)?;
        let sub = SensitivityTable {
            rpm: t.rpm,
            depths: t.depths.clone(),
            changes: channels.iter().map(|&c| t.changes[c].clone()).collect(),
        };
        sub.estimate(observed, sd, MODEL_REL)
            .ok_or_else(|| "the table has fewer than two depths".to_string())
    }
}

impl Drop for DepthTables {
    fn drop(&mut self) {
        // The run is over: the thread ends between two depths of the table it is building.
        self.stop.store(true, Ordering::Relaxed);
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depths_are_checked_and_the_table_starts_at_zero() {
        assert!(DepthSection::default().validate().is_ok());
        for bad in [
            vec![],
            vec![0.2, 0.1],
            vec![0.0, 0.1],
            vec![0.1, 0.6],
            vec![f64::NAN],
        ] {
            let e = DepthSection {
                depths: bad.clone(),
                ..Default::default()
            }
            .validate()
            .unwrap_err();
            assert_eq!(e.key, "depth.depths", "{bad:?}");
        }
        assert_eq!(table_depths(&[0.1, 0.2]), vec![0.0, 0.1, 0.2]);
        let t = table_of(
            2000.0,
            vec![0.0, 0.1],
            &[vec![[1.0, 2.0], [0.0, 0.0]], vec![[1.5, 2.0], [0.0, -1.0]]],
        );
        assert_eq!(
            t.changes,
            vec![vec![[0.0, 0.0], [0.5, 0.0]], vec![[0.0, 0.0], [0.0, -1.0]]]
        );
    }

    #[test]
    fn a_cached_file_of_another_key_size_or_shape_is_refused_by_name() {
        let d = std::env::temp_dir().join(format!("rw_depth_cache_{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("r.depth-k.json");
        let t = table_of(
            2000.0,
            vec![0.0, 0.1],
            &[vec![[0.0, 0.0]], vec![[1e-8, 0.0]]],
        );
        std::fs::write(
            &p,
            serde_json::to_vec(&CachedTable {
                key: "k".into(),
                table: t.clone(),
            })
            .unwrap(),
        )
        .unwrap();
        assert_eq!(load_cached(&p, "k", 1, 2).unwrap(), Some(t));
        assert!(load_cached(&d.join("absent.json"), "k", 1, 2)
            .unwrap()
            .is_none());
        for (key, ch, n) in [("other", 1, 2), ("k", 2, 2), ("k", 1, 3)] {
            let e = load_cached(&p, key, ch, n).unwrap_err().to_string();
            assert!(e.contains("r.depth-k.json"), "{e}");
        }
        std::fs::write(&p, vec![b' '; (MAX_CACHE_BYTES + 1) as usize]).unwrap();
        assert!(load_cached(&p, "k", 1, 2)
            .unwrap_err()
            .to_string()
            .contains("not a depth table"));
        std::fs::write(&p, b"{\"key\": 1}").unwrap();
        assert!(load_cached(&p, "k", 1, 2)
            .unwrap_err()
            .to_string()
            .contains("not a depth table"));
        let _ = std::fs::remove_dir_all(&d);
    }
}
