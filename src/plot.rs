//! PNG figures: scalograms (time x log-frequency heat maps) and waterfalls (spectra along time
//! or speed, orders marked) on a dB colour scale referred to an amplitude in the channel's
//! units, and line charts (Campbell diagrams, Bode and polar plots, orbits, trends). Drawn with plotters on a bitmap, text in the embedded DejaVu Sans so that no system
//! font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::register_font;

static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Errors drawing a figure: the file and what failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw figure: {what}")]
pub struct PlotError {
    pub path: String,
    pub what: String,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        what: e.to_string(),
    }
}

fn ensure_font() {
    REGISTER.call_once(|| {
        // The embedded font is valid; a failure here would only lose text, so it is not fatal.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One heat-map panel: magnitudes `values` row-major `[freqs, cols]`, rows ascending in Hz.
pub struct Panel<'a> {
    pub title: String,
    pub freqs_hz: &'a [f64],
    pub values: &'a [f32],
    pub cols: usize,
    /// Time span of the columns, seconds.
    pub t0_s: f64,
    pub t1_s: f64,
    /// Samples inside the cone of influence at each end, per row, in columns (shaded).
    pub coi_cols: Vec<usize>,
}

/// Reduce rows of `n` samples to `cols` columns by the maximum of each chunk.
pub fn downsample_rows(values: &[f32], rows: usize, n: usize, cols: usize) -> Vec<f32> {
    let cols = cols.min(n).max(1);
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        let row = &values[r * n..(r + 1) * n];
        for c in 0..cols {
            let (a, b) = (c * n / cols, ((c + 1) * n / cols).max(c * n / cols + 1));
            out[r * cols + c] = row[a..b].iter().fold(0.0f32, |m, v| m.max(*v));
        }
    }
    out
}

/// Approximate viridis: dark blue through green to yellow.
fn viridis(u: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let u = u.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (u.floor() as usize).min(STOPS.len() - 2);
    let f = u - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Dynamic range of the heat maps' colour scale, dB below the largest magnitude.
pub const HEAT_RANGE_DB: f64 = 60.0;

/// A magnitude's place on the dB colour scale: 0 at `HEAT_RANGE_DB` below `vmax`, 1 at it.
fn db_unit(v: f64, vmax: f64) -> f64 {
    let db = 20.0 * (v.max(vmax * 1e-12) / vmax).log10();
    (db + HEAT_RANGE_DB) / HEAT_RANGE_DB
}

/// A short amplitude for a colour bar's reference ("0.732", "12.3", "1.2e-5").
fn short(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else {
        format!(
            "{:.*}",
            (2 - a.log10().floor() as i32).clamp(0, 4) as usize,
            v
        )
    }
}

/// The shared dB colour bar: 0 dB is `vmax` (`unit`), down to `-HEAT_RANGE_DB`.
fn db_colour_bar<DB: DrawingBackend>(
    bar: &DrawingArea<DB, plotters::coord::Shift>,
    vmax: f64,
    unit: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let mut cb = ChartBuilder::on(bar)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(10)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, -HEAT_RANGE_DB..0.0)
        .map_err(|e| err(path, e))?;
    cb.configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc(format!("dB re {} {unit}", short(vmax)))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .axis_desc_style(("sans-serif", 15))
        .disable_y_mesh()
        .draw()
        .map_err(|e| err(path, e))?;
    let steps = 100;
    cb.draw_series((0..steps).map(|i| {
        let (a, b) = (
            -HEAT_RANGE_DB + HEAT_RANGE_DB * i as f64 / steps as f64,
            -HEAT_RANGE_DB + HEAT_RANGE_DB * (i + 1) as f64 / steps as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis(i as f64 / (steps - 1) as f64).filled(),
        )
    }))
    .map_err(|e| err(path, e))?;
    Ok(())
}

/// Draw `panels` stacked vertically into a PNG on one dB colour scale (0 dB: the largest
/// magnitude of all panels, in `unit`), so weak components stay visible beside the 1X.
pub fn scalogram_png(path: &Path, panels: &[Panel], unit: &str) -> Result<(), PlotError> {
    ensure_font();
    let (w, h_panel) = (1100u32, 420u32);
    let root = BitMapBackend::new(path, (w, h_panel * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let vmax = panels
        .iter()
        .flat_map(|p| p.values.iter())
        .fold(0.0f32, |m, v| m.max(*v))
        .max(f32::MIN_POSITIVE) as f64;
    for (area, p) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let (plot, bar) = area.split_horizontally(w - 150);
        let (fmin, fmax) = (p.freqs_hz[0], p.freqs_hz[p.freqs_hz.len() - 1]);
        let mut chart = ChartBuilder::on(&plot)
            .caption(&p.title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(p.t0_s..p.t1_s, (fmin..fmax).log_scale())
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("frequency (Hz)")
            .y_labels(8)
            .y_label_formatter(&|v| short(*v))
            .disable_mesh()
            .draw()
            .map_err(|e| err(path, e))?;
        let rows = p.freqs_hz.len();
        let dt = (p.t1_s - p.t0_s) / p.cols as f64;
        chart
            .draw_series((0..rows).flat_map(|k| {
                let (lo, hi) = (row_edge(p.freqs_hz, k), row_edge(p.freqs_hz, k + 1));
                let coi = p.coi_cols.get(k).copied().unwrap_or(0);
                (0..p.cols).map(move |c| {
                    let mut colour = viridis(db_unit(p.values[k * p.cols + c] as f64, vmax));
                    if c < coi || c + coi >= p.cols {
                        // Inside the cone of influence: edge-affected, shown faded.
                        colour = RGBColor(
                            ((colour.0 as u16 + 2 * 255) / 3) as u8,
                            ((colour.1 as u16 + 2 * 255) / 3) as u8,
                            ((colour.2 as u16 + 2 * 255) / 3) as u8,
                        );
                    }
                    let (t0, t1) = (p.t0_s + c as f64 * dt, p.t0_s + (c + 1) as f64 * dt);
                    Rectangle::new([(t0, lo), (t1, hi)], colour.filled())
                })
            }))
            .map_err(|e| err(path, e))?;
        db_colour_bar(&bar, vmax, unit, path)?;
    }
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// Row `k`'s lower edge on a log frequency grid: half-way (geometrically) between rows.
fn row_edge(freqs: &[f64], k: usize) -> f64 {
    let rows = freqs.len();
    if k == 0 {
        freqs[0]
    } else if k == rows {
        freqs[rows - 1]
    } else {
        (freqs[k - 1] * freqs[k]).sqrt()
    }
}

/// One line of a waterfall: a spectrum (`values` at `freqs_hz`, ascending) over `y0..y1`.
pub struct WaterfallRow {
    pub y0: f64,
    pub y1: f64,
    pub freqs_hz: Vec<f64>,
    pub values: Vec<f64>,
}

/// A waterfall: spectra stacked along time or speed on one dB colour scale, with order lines
/// (label, points (Hz, y)) drawn over them.
pub struct Waterfall<'a> {
    pub title: &'a str,
    pub y_desc: &'a str,
    pub unit: &'a str,
    pub rows: Vec<WaterfallRow>,
    pub orders: Vec<(String, Vec<(f64, f64)>)>,
}

pub fn waterfall_png(path: &Path, wf: &Waterfall) -> Result<(), PlotError> {
    ensure_font();
    let w = 1100u32;
    let root = BitMapBackend::new(path, (w, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let ok = |r: &&WaterfallRow| {
        r.freqs_hz.len() >= 2 && r.freqs_hz.len() == r.values.len() && r.y1 > r.y0
    };
    let rows: Vec<&WaterfallRow> = wf.rows.iter().filter(ok).collect();
    if rows.is_empty() {
        return Err(err(path, "no spectrum to draw"));
    }
    let vmax = rows
        .iter()
        .flat_map(|r| r.values.iter())
        .fold(0.0f64, |m, v| m.max(*v))
        .max(f64::MIN_POSITIVE);
    let fmin = rows
        .iter()
        .map(|r| r.freqs_hz[0])
        .fold(f64::INFINITY, f64::min);
    let fmax = rows
        .iter()
        .map(|r| r.freqs_hz[r.freqs_hz.len() - 1])
        .fold(0.0, f64::max);
    let (ylo, yhi) = (
        rows.iter().map(|r| r.y0).fold(f64::INFINITY, f64::min),
        rows.iter().map(|r| r.y1).fold(f64::NEG_INFINITY, f64::max),
    );
    let (plot, bar) = root.split_horizontally(w - 150);
    let mut chart = ChartBuilder::on(&plot)
        .caption(wf.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((fmin..fmax).log_scale(), ylo..yhi)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc(wf.y_desc)
        .x_labels(8)
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| short(*v))
        .disable_mesh()
        .draw()
        .map_err(|e| err(path, e))?;
    chart
        .draw_series(rows.iter().flat_map(|r| {
            (0..r.freqs_hz.len()).map(move |k| {
                Rectangle::new(
                    [
                        (row_edge(&r.freqs_hz, k), r.y0),
                        (row_edge(&r.freqs_hz, k + 1), r.y1),
                    ],
                    viridis(db_unit(r.values[k], vmax)).filled(),
                )
            })
        }))
        .map_err(|e| err(path, e))?;
    for (label, pts) in &wf.orders {
        let inside: Vec<(f64, f64)> = pts
            .iter()
            .copied()
            .filter(|p| p.0 >= fmin && p.0 <= fmax)
            .collect();
        chart
            .draw_series(LineSeries::new(
                inside.iter().copied(),
                WHITE.stroke_width(2),
            ))
            .map_err(|e| err(path, e))?;
        if let Some(&(f, y)) = inside.last() {
            chart
                .draw_series(std::iter::once(Text::new(
                    format!(" {label}"),
                    (f, y),
                    ("sans-serif", 16).into_font().color(&WHITE),
                )))
                .map_err(|e| err(path, e))?;
        }
    }
    db_colour_bar(&bar, vmax, wf.unit, path)?;
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// One curve of a line chart.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
}

/// A line chart with optional dots (`scatter`: each series' points drawn unjoined), markers
/// (x, y, label) and equal axes when `equal_axes`.
pub struct LineChart<'a> {
    pub title: &'a str,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    pub series: Vec<Series>,
    pub scatter: Vec<Series>,
    pub markers: Vec<(f64, f64, String)>,
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    pub equal_axes: bool,
}

pub const BLUE_: RGBColor = RGBColor(31, 119, 180);
pub const RED_: RGBColor = RGBColor(214, 39, 40);
pub const GREY_: RGBColor = RGBColor(120, 120, 120);
pub const GREEN_: RGBColor = RGBColor(44, 160, 44);
pub const ORANGE_: RGBColor = RGBColor(255, 127, 14);
pub const BLACK_: RGBColor = RGBColor(0, 0, 0);

fn data_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05)
        .max(hi.abs().max(lo.abs()) * 1e-9)
        .max(f64::MIN_POSITIVE);
    (lo - pad, hi + pad)
}

pub fn line_chart_png(path: &Path, c: &LineChart) -> Result<(), PlotError> {
    ensure_font();
    let size = if c.equal_axes {
        (800u32, 800u32)
    } else {
        (1100u32, 650u32)
    };
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let all = || {
        c.series
            .iter()
            .chain(&c.scatter)
            .flat_map(|s| s.points.iter().copied())
            .chain(c.markers.iter().map(|m| (m.0, m.1)))
    };
    let mut xr = c.x_range.unwrap_or_else(|| data_range(all().map(|p| p.0)));
    let mut yr = c.y_range.unwrap_or_else(|| data_range(all().map(|p| p.1)));
    if c.equal_axes {
        let half = ((xr.1 - xr.0).max(yr.1 - yr.0)) / 2.0;
        let (cx, cy) = ((xr.0 + xr.1) / 2.0, (yr.0 + yr.1) / 2.0);
        xr = (cx - half, cx + half);
        yr = (cy - half, cy + half);
    }
    let mut chart = ChartBuilder::on(&root)
        .caption(c.title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(c.x_desc)
        .y_desc(c.y_desc)
        .draw()
        .map_err(|e| err(path, e))?;
    for s in &c.series {
        let color = s.color;
        // Segment by segment: a wide polyline gets mitred joins, which at the sharp reversals
        // of a noisy signal (a raw orbit) shoot out as long thin needles.
        let drawn = chart
            .draw_series(
                s.points
                    .windows(2)
                    .map(|w| PathElement::new(vec![w[0], w[1]], color.stroke_width(2))),
            )
            .map_err(|e| err(path, e))?;
        if !s.label.is_empty() {
            drawn.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        }
    }
    for s in &c.scatter {
        let color = s.color;
        let drawn = chart
            .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(|e| err(path, e))?;
        if !s.label.is_empty() {
            drawn
                .label(s.label.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
        }
    }
    for (x, y, label) in &c.markers {
        chart
            .draw_series(std::iter::once(Circle::new((*x, *y), 6, BLACK.filled())))
            .map_err(|e| err(path, e))?;
        chart
            .draw_series(std::iter::once(Text::new(
                label.clone(),
                (*x, *y),
                ("sans-serif", 16).into_font(),
            )))
            .map_err(|e| err(path, e))?;
    }
    if c.series
        .iter()
        .chain(&c.scatter)
        .any(|s| !s.label.is_empty())
    {
        // Orbits and polar plots leave their corners empty; other charts keep the default.
        let at = if c.equal_axes {
            SeriesLabelPosition::UpperLeft
        } else {
            SeriesLabelPosition::MiddleRight
        };
        chart
            .configure_series_labels()
            .position(at)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(path, e))?;
    }
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}
