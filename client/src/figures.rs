//! The paper's figures from plain data (PNG, or SVG when the path ends in `.svg`).
//!
//! - [`sweep_plot`]: errors and log-likelihood against the number of basis functions (Figure 5);
//! - [`demos_and_mean_panels`]: demonstrations, ProMP mean and ±2σ band per digit (Figure 4);
//! - [`pose_axes_plot`]: a 3-D mean pose trajectory with the tool axes along it (Figure 7);
//! - [`paths_overlay`]: an executed TCP path over the ProMP mean;
//! - [`targets_plot`]: conditioned means to several targets over the table (Figure 6);
//! - [`landmarks_over_frames`]: tracked hand landmarks drawn over colour frames.
//!
//! Text uses DejaVu Sans, loaded at run time from `fonts-dejavu-core`
//! (`/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf`, or the file named by `MIMIC_FONT`).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{UnitQuaternion, Vector3};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;

/// Default font file (Debian package `fonts-dejavu-core`).
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// Font family name the figures use once the font is registered.
const FAMILY: &str = "sans-serif";

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// The TTF font could not be loaded.
    #[error("font {path}: {reason}; install the Debian package fonts-dejavu-core or set MIMIC_FONT to a .ttf file")]
    Font {
        /// Font file tried.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The data cannot be plotted (empty, non-finite, mismatched lengths).
    #[error("{figure}: {reason}")]
    Data {
        /// Figure function.
        figure: &'static str,
        /// What is wrong with the data.
        reason: String,
    },
    /// The output path has an unsupported extension.
    #[error("{path}: unsupported extension; use .png or .svg")]
    Format {
        /// Requested path.
        path: PathBuf,
    },
    /// Drawing or writing the file failed.
    #[error("{path}: {reason}")]
    Draw {
        /// Output path.
        path: PathBuf,
        /// Backend error.
        reason: String,
    },
}

/// Registers DejaVu Sans once per process (the font bytes live for the whole process).
pub fn ensure_font() -> Result<(), FigureError> {
    static REGISTERED: OnceLock<Result<(), (PathBuf, String)>> = OnceLock::new();
    let r = REGISTERED.get_or_init(|| {
        let path = std::env::var_os("MIMIC_FONT")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(DEFAULT_FONT));
        let bytes = std::fs::read(&path).map_err(|e| (path.clone(), e.to_string()))?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        for style in [FontStyle::Normal, FontStyle::Bold] {
            plotters::style::register_font(FAMILY, style, bytes).map_err(|_| {
                (
                    path.clone(),
                    "not a valid TrueType/OpenType font".to_string(),
                )
            })?;
        }
        Ok(())
    });
    r.clone()
        .map_err(|(path, reason)| FigureError::Font { path, reason })
}

/// One row of a basis-count sweep (Figure 5).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SweepRow {
    /// Number of basis functions per dimension.
    pub n_basis: usize,
    /// Mean fit error, metres.
    pub fit_error_m: f64,
    /// Mean reproduction error of the ProMP mean, metres.
    pub reproduction_error_m: f64,
    /// Log-likelihood of the demonstrations under the ProMP.
    pub log_likelihood: f64,
}

/// One panel of Figure 4: demonstrations, the ProMP mean and its ±2σ band, x–y in millimetres.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Panel title, e.g. `"digit 3"`.
    pub title: String,
    /// Demonstrations, each a path of `[x, y]` mm.
    pub demos: Vec<Vec<[f64; 2]>>,
    /// ProMP mean path `[x, y]` mm.
    pub mean: Vec<[f64; 2]>,
    /// Per mean sample, the corners `(mean − 2σ, mean + 2σ)` of the ±2σ box, mm.
    pub band: Vec<([f64; 2], [f64; 2])>,
    /// Descriptions of the horizontal and vertical axes (which frame axis, unit).
    pub axis_labels: [String; 2],
}

type DrawResult<T> = Result<T, String>;

fn e2s<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Renders with `draw` onto a PNG or SVG backend chosen by the path's extension.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl Fn(&DrawingArea<BitMapBackend<'_>, Shift>) -> DrawResult<()>,
    draw_svg: impl Fn(&DrawingArea<SVGBackend<'_>, Shift>) -> DrawResult<()>,
) -> Result<(), FigureError> {
    ensure_font()?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let fail = |reason: String| FigureError::Draw {
        path: path.to_path_buf(),
        reason,
    };
    match ext.as_deref() {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(e2s(e)))?;
            draw(&root).map_err(fail)?;
            root.present().map_err(|e| fail(e2s(e)))
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(e2s(e)))?;
            draw_svg(&root).map_err(fail)?;
            root.present().map_err(|e| fail(e2s(e)))
        }
        _ => Err(FigureError::Format {
            path: path.to_path_buf(),
        }),
    }
}

/// `(min, max)` of values, widened by `pad` of the span (and to a non-zero span).
fn range_of(values: impl Iterator<Item = f64>, pad: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return None;
    }
    let span = (hi - lo).max(1e-9 * (1.0 + hi.abs())).max(1e-12);
    Some((lo - pad * span, hi + pad * span))
}

/// Makes a 2-D range square in data units around its centre (so paths are not distorted).
fn equal_aspect(x: (f64, f64), y: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let half = 0.5 * (x.1 - x.0).max(y.1 - y.0);
    let (cx, cy) = (0.5 * (x.0 + x.1), 0.5 * (y.0 + y.1));
    ((cx - half, cx + half), (cy - half, cy + half))
}

fn check_finite(
    figure: &'static str,
    what: &str,
    vals: impl Iterator<Item = f64>,
) -> Result<(), FigureError> {
    for (i, v) in vals.enumerate() {
        if !v.is_finite() {
            return Err(FigureError::Data {
                figure,
                reason: format!("{what}: value {i} is not finite ({v})"),
            });
        }
    }
    Ok(())
}

/// One panel of Figure 5: a captioned chart over the basis counts `x` and values `y`, with its
/// mesh and axis descriptions drawn.
fn sweep_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    y_label_area: u32,
    x: (f64, f64),
    y: (f64, f64),
    y_desc: &str,
) -> DrawResult<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>> {
    let mut c = ChartBuilder::on(area)
        .caption(caption, (FAMILY, 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(y_label_area)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(e2s)?;
    c.configure_mesh()
        .x_desc("number of basis functions per dimension")
        .y_desc(y_desc)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .draw()
        .map_err(e2s)?;
    Ok(c)
}

/// Figure 5: fit and reproduction error (mm, left panel) and log-likelihood (right panel)
/// against the number of basis functions. `rows` must be non-empty and finite.
pub fn sweep_plot(path: &Path, rows: &[SweepRow]) -> Result<(), FigureError> {
    const FIG: &str = "sweep_plot";
    if rows.is_empty() {
        return Err(FigureError::Data {
            figure: FIG,
            reason: "no rows".into(),
        });
    }
    check_finite(
        FIG,
        "rows",
        rows.iter()
            .flat_map(|r| [r.fit_error_m, r.reproduction_error_m, r.log_likelihood]),
    )?;
    let mut rows = rows.to_vec();
    rows.sort_by_key(|r| r.n_basis);
    let nx = (
        rows[0].n_basis as f64 - 0.5,
        rows[rows.len() - 1].n_basis as f64 + 0.5,
    );
    let ey = range_of(
        rows.iter()
            .flat_map(|r| [r.fit_error_m * 1e3, r.reproduction_error_m * 1e3])
            .chain([0.0]),
        0.05,
    )
    .unwrap_or((0.0, 1.0));
    let ly = range_of(rows.iter().map(|r| r.log_likelihood), 0.08).unwrap_or((0.0, 1.0));
    macro_rules! body {
        ($root:expr) => {{
            let root = $root;
            let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
            let mut c = sweep_chart(&left, "Mean errors", 64, nx, ey, "error [mm]")?;
            let fit: Vec<(f64, f64)> = rows
                .iter()
                .map(|r| (r.n_basis as f64, r.fit_error_m * 1e3))
                .collect();
            let rep: Vec<(f64, f64)> = rows
                .iter()
                .map(|r| (r.n_basis as f64, r.reproduction_error_m * 1e3))
                .collect();
            c.draw_series(LineSeries::new(fit.clone(), BLUE.stroke_width(2)))
                .map_err(e2s)?
                .label("fit error (per-demo weights)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            c.draw_series(fit.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))
                .map_err(e2s)?;
            c.draw_series(LineSeries::new(rep.clone(), RED.stroke_width(2)))
                .map_err(e2s)?
                .label("reproduction error (ProMP mean)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
            c.draw_series(rep.iter().map(|&p| Circle::new(p, 3, RED.filled())))
                .map_err(e2s)?;
            c.configure_series_labels()
                .label_font((FAMILY, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(e2s)?;
            let mut c = sweep_chart(
                &right,
                "Log-likelihood of the demonstrations",
                84,
                nx,
                ly,
                "log-likelihood [nats]",
            )?;
            let ll: Vec<(f64, f64)> = rows
                .iter()
                .map(|r| (r.n_basis as f64, r.log_likelihood))
                .collect();
            c.draw_series(LineSeries::new(ll.clone(), GREEN.stroke_width(2)))
                .map_err(e2s)?;
            c.draw_series(ll.iter().map(|&p| Circle::new(p, 3, GREEN.filled())))
                .map_err(e2s)?;
            Ok(())
        }};
    }
    render(path, (1400, 560), |r| body!(r), |r| body!(r))
}

/// Fill of the ±2σ band: light blue, opaque so that overlapping pieces blend into one even tube
/// (the grid is drawn over it, so it reads as translucent).
const BAND_FILL: RGBColor = RGBColor(196, 218, 255);
/// Demonstrations: thin grey.
const DEMO_STROKE: RGBColor = RGBColor(120, 120, 120);
/// Vertices of one σ ellipse of the band.
const ELLIPSE_VERTICES: usize = 24;
/// Most band samples drawn per panel (longer bands are subsampled evenly, keeping both ends).
const MAX_BAND_SAMPLES: usize = 200;

/// The ±2σ band of a [`Panel`] as filled polygons (data units): at every sample the axis-aligned
/// ellipse with semi-axes 2σx, 2σy around the mean, and between consecutive samples the quad
/// joining the ellipses' outermost points perpendicular to the path (where the moving ellipse
/// touches the envelope). Their union is the tube swept by the ellipses.
fn band_polygons(band: &[([f64; 2], [f64; 2])]) -> Vec<Vec<(f64, f64)>> {
    if band.is_empty() {
        return Vec::new();
    }
    let n = band.len();
    let m = n.min(MAX_BAND_SAMPLES);
    let idx: Vec<usize> = if m < 2 {
        vec![0]
    } else {
        (0..m).map(|k| k * (n - 1) / (m - 1)).collect()
    };
    // Centre and semi-axes (2σ) per kept sample.
    let s: Vec<([f64; 2], [f64; 2])> = idx
        .iter()
        .map(|&i| {
            let (lo, hi) = band[i];
            (
                [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])],
                [0.5 * (hi[0] - lo[0]).abs(), 0.5 * (hi[1] - lo[1]).abs()],
            )
        })
        .collect();
    // Point of the ellipse (centre c, semi-axes r) whose outward normal is the unit vector u.
    let support = |c: [f64; 2], r: [f64; 2], u: [f64; 2]| {
        let (ax, ay) = (r[0] * r[0] * u[0], r[1] * r[1] * u[1]);
        let h = (ax * u[0] + ay * u[1]).sqrt();
        if h > 0.0 {
            (c[0] + ax / h, c[1] + ay / h)
        } else {
            (c[0], c[1])
        }
    };
    let mut polys = Vec::with_capacity(2 * s.len());
    for &(c, r) in &s {
        polys.push(
            (0..ELLIPSE_VERTICES)
                .map(|k| {
                    let a = k as f64 / ELLIPSE_VERTICES as f64 * std::f64::consts::TAU;
                    (c[0] + r[0] * a.cos(), c[1] + r[1] * a.sin())
                })
                .collect(),
        );
    }
    // Unit normal of the path at each kept sample (central differences; the last good one
    // where the path stands still).
    let mut normals = Vec::with_capacity(s.len());
    let mut last = [0.0, 1.0];
    for k in 0..s.len() {
        let (a, b) = (s[k.saturating_sub(1)].0, s[(k + 1).min(s.len() - 1)].0);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if len > 1e-12 {
            last = [-dy / len, dx / len];
        }
        normals.push(last);
    }
    for k in 1..s.len() {
        let (c0, r0, n0) = (s[k - 1].0, s[k - 1].1, normals[k - 1]);
        let (c1, r1, n1) = (s[k].0, s[k].1, normals[k]);
        polys.push(vec![
            support(c0, r0, n0),
            support(c1, r1, n1),
            support(c1, r1, [-n1[0], -n1[1]]),
            support(c0, r0, [-n0[0], -n0[1]]),
        ]);
    }
    polys
}

/// Widens the shorter of two data ranges so that one data unit spans the same number of pixels
/// on both axes of a `px`-sized plotting area.
fn match_pixel_aspect(x: (f64, f64), y: (f64, f64), px: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let (sx, sy) = (x.1 - x.0, y.1 - y.0);
    if sx / w > sy / h {
        let half = 0.5 * sx * h / w;
        let c = 0.5 * (y.0 + y.1);
        (x, (c - half, c + half))
    } else {
        let half = 0.5 * sy * w / h;
        let c = 0.5 * (x.0 + x.1);
        ((c - half, c + half), y)
    }
}

/// Figure 4: one panel per skill (digit) with its demonstrations (thin grey), the ProMP mean
/// (bold blue) and the ±2σ band as a light-blue tube underneath, x–y in mm with equal axis
/// scales; a legend runs along the top.
pub fn demos_and_mean_panels(path: &Path, panels: &[Panel]) -> Result<(), FigureError> {
    const FIG: &str = "demos_and_mean_panels";
    const LEGEND_H: u32 = 30;
    const MARGIN: u32 = 8;
    const X_LABELS: u32 = 36;
    const Y_LABELS: u32 = 48;
    if panels.is_empty() {
        return Err(FigureError::Data {
            figure: FIG,
            reason: "no panels".into(),
        });
    }
    for (i, p) in panels.iter().enumerate() {
        if p.mean.is_empty() && p.demos.iter().all(|d| d.is_empty()) {
            return Err(FigureError::Data {
                figure: FIG,
                reason: format!("panel {i} ({:?}) has no data", p.title),
            });
        }
        let pts = p
            .demos
            .iter()
            .flatten()
            .chain(p.mean.iter())
            .chain(p.band.iter().flat_map(|(a, b)| [a, b]))
            .flat_map(|q| [q[0], q[1]]);
        check_finite(FIG, &format!("panel {i}"), pts)?;
    }
    let tubes: Vec<Vec<Vec<(f64, f64)>>> = panels.iter().map(|p| band_polygons(&p.band)).collect();
    // Up to five panels per row, like the paper's digit grid.
    let cols = panels.len().clamp(1, 5);
    let rows_n = panels.len().div_ceil(cols);
    let size = (360 * cols as u32, 360 * rows_n as u32);
    macro_rules! body {
        ($root:expr) => {{
            let root = $root;
            let (legend, grid) = root.split_vertically(LEGEND_H);
            draw_fig4_legend(&legend)?;
            let areas = grid.split_evenly((rows_n, cols));
            for ((area, p), tube) in areas.iter().zip(panels).zip(&tubes) {
                let all = || {
                    p.demos
                        .iter()
                        .flatten()
                        .chain(p.mean.iter())
                        .chain(p.band.iter().flat_map(|(a, b)| [a, b]))
                };
                let xr = range_of(all().map(|q| q[0]), 0.06).unwrap_or((0.0, 1.0));
                let yr = range_of(all().map(|q| q[1]), 0.06).unwrap_or((0.0, 1.0));
                let (xr, yr) = equal_aspect(xr, yr);
                let area = area.titled(&p.title, (FAMILY, 18)).map_err(e2s)?;
                let (w, h) = area.dim_in_pixel();
                let plot_px = (
                    w.saturating_sub(2 * MARGIN + Y_LABELS),
                    h.saturating_sub(2 * MARGIN + X_LABELS),
                );
                let (xr, yr) = match_pixel_aspect(xr, yr, plot_px);
                let mut c = ChartBuilder::on(&area)
                    .margin(MARGIN)
                    .x_label_area_size(X_LABELS)
                    .y_label_area_size(Y_LABELS)
                    .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
                    .map_err(e2s)?;
                c.draw_series(
                    tube.iter()
                        .map(|poly| Polygon::new(poly.clone(), BAND_FILL.filled())),
                )
                .map_err(e2s)?;
                c.configure_mesh()
                    .x_desc(p.axis_labels[0].as_str())
                    .y_desc(p.axis_labels[1].as_str())
                    .x_labels(5)
                    .y_labels(5)
                    .light_line_style(RGBColor(232, 232, 232).mix(0.6))
                    .label_style((FAMILY, 12))
                    .axis_desc_style((FAMILY, 13))
                    .draw()
                    .map_err(e2s)?;
                for d in &p.demos {
                    c.draw_series(LineSeries::new(
                        d.iter().map(|q| (q[0], q[1])),
                        DEMO_STROKE.stroke_width(1),
                    ))
                    .map_err(e2s)?;
                }
                c.draw_series(LineSeries::new(
                    p.mean.iter().map(|q| (q[0], q[1])),
                    BLUE.stroke_width(3),
                ))
                .map_err(e2s)?;
            }
            Ok(())
        }};
    }
    render(path, size, |r| body!(r), |r| body!(r))
}

/// The legend strip of Figure 4: demonstrations, ProMP mean, ±2σ band, centred.
fn draw_fig4_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> DrawResult<()> {
    let font = TextStyle::from((FAMILY, 15).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let labels = ["demonstrations", "ProMP mean", "±2σ band of the ProMP"];
    let (swatch, gap, after) = (28i32, 8i32, 36i32);
    let widths: Vec<i32> = labels
        .iter()
        .map(|l| {
            area.estimate_text_size(l, &font)
                .map(|(w, _)| w as i32)
                .map_err(e2s)
        })
        .collect::<DrawResult<_>>()?;
    let total: i32 = widths.iter().map(|w| swatch + gap + w).sum::<i32>() + after * 2;
    let (w, h) = area.dim_in_pixel();
    let y = h as i32 / 2;
    let mut x = (w as i32 - total).max(0) / 2;
    for (k, (label, tw)) in labels.iter().zip(&widths).enumerate() {
        match k {
            0 => area.draw(&PathElement::new(
                vec![(x, y), (x + swatch, y)],
                DEMO_STROKE.stroke_width(1),
            )),
            1 => area.draw(&PathElement::new(
                vec![(x, y), (x + swatch, y)],
                BLUE.stroke_width(3),
            )),
            _ => area.draw(&Rectangle::new(
                [(x, y - 7), (x + swatch, y + 7)],
                BAND_FILL.filled(),
            )),
        }
        .map_err(e2s)?;
        area.draw(&Text::new(*label, (x + swatch + gap, y), font.clone()))
            .map_err(e2s)?;
        x += swatch + gap + tw + after;
    }
    Ok(())
}

/// Figure 7: the mean TCP path in 3-D (metres, robot frame) with the tool's x (red), y (green)
/// and z (blue) axes drawn at `n_frames` evenly spaced samples. `positions` and `rotations`
/// must have the same non-zero length.
pub fn pose_axes_plot(
    path: &Path,
    positions: &[Vector3<f64>],
    rotations: &[UnitQuaternion<f64>],
    n_frames: usize,
) -> Result<(), FigureError> {
    const FIG: &str = "pose_axes_plot";
    if positions.is_empty() || positions.len() != rotations.len() {
        return Err(FigureError::Data {
            figure: FIG,
            reason: format!(
                "{} positions and {} rotations; need the same non-zero number",
                positions.len(),
                rotations.len()
            ),
        });
    }
    check_finite(
        FIG,
        "positions",
        positions.iter().flat_map(|p| [p.x, p.y, p.z]),
    )?;
    check_finite(
        FIG,
        "rotations",
        rotations.iter().flat_map(|q| [q.w, q.i, q.j, q.k]),
    )?;
    let xr = range_of(positions.iter().map(|p| p.x), 0.15).unwrap_or((0.0, 1.0));
    let yr = range_of(positions.iter().map(|p| p.y), 0.15).unwrap_or((0.0, 1.0));
    let zr = range_of(positions.iter().map(|p| p.z), 0.15).unwrap_or((0.0, 1.0));
    let half = 0.5 * (xr.1 - xr.0).max(yr.1 - yr.0).max(zr.1 - zr.0);
    let c3 = |r: (f64, f64)| (0.5 * (r.0 + r.1) - half, 0.5 * (r.0 + r.1) + half);
    let (xr, yr, zr) = (c3(xr), c3(yr), c3(zr));
    let axis_len = 0.15 * half;
    let k = n_frames.clamp(1, positions.len());
    let idx: Vec<usize> = (0..k)
        .map(|i| {
            if k == 1 {
                0
            } else {
                i * (positions.len() - 1) / (k - 1)
            }
        })
        .collect();
    macro_rules! body {
        ($root:expr) => {{
            let root = $root;
            // Plotters' 3-D y axis is vertical: plot (x, z, y) so robot z points up.
            let mut c = ChartBuilder::on(root)
                .caption(
                    "Mean TCP pose: path and tool axes (x red, y green, z blue); robot frame, metres, z up",
                    (FAMILY, 18),
                )
                .margin(16)
                .build_cartesian_3d(xr.0..xr.1, zr.0..zr.1, yr.0..yr.1)
                .map_err(e2s)?;
            c.with_projection(|mut pb| {
                pb.yaw = 0.6;
                pb.pitch = 0.35;
                pb.scale = 0.85;
                pb.into_matrix()
            });
            c.configure_axes()
                .light_grid_style(BLACK.mix(0.1))
                .max_light_lines(4)
                .label_style((FAMILY, 12))
                .draw()
                .map_err(e2s)?;
            c.draw_series(LineSeries::new(positions.iter().map(|p| (p.x, p.z, p.y)), BLACK.stroke_width(2)))
                .map_err(e2s)?;
            for &i in &idx {
                let p = positions[i];
                let r = rotations[i].to_rotation_matrix();
                for (axis, colour) in [(0, RED), (1, GREEN), (2, BLUE)] {
                    let a = r.matrix().column(axis) * axis_len;
                    let e = p + a;
                    c.draw_series(LineSeries::new([(p.x, p.z, p.y), (e.x, e.z, e.y)], colour.stroke_width(2)))
                        .map_err(e2s)?;
                }
            }
            Ok(())
        }};
    }
    render(path, (1000, 800), |r| body!(r), |r| body!(r))
}

/// An executed TCP path (red, thin) over the ProMP mean (blue, thick): the table's x–y plane
/// (mm, top view) and the height z against phase. Inputs in metres, both non-empty.
pub fn paths_overlay(
    path: &Path,
    executed: &[[f64; 3]],
    mean: &[[f64; 3]],
) -> Result<(), FigureError> {
    const FIG: &str = "paths_overlay";
    if executed.is_empty() || mean.is_empty() {
        return Err(FigureError::Data {
            figure: FIG,
            reason: format!(
                "executed has {} samples, mean {}; both must be non-empty",
                executed.len(),
                mean.len()
            ),
        });
    }
    check_finite(FIG, "executed", executed.iter().flatten().copied())?;
    check_finite(FIG, "mean", mean.iter().flatten().copied())?;
    let mm = |v: &[f64; 3]| [v[0] * 1e3, v[1] * 1e3, v[2] * 1e3];
    let ex: Vec<[f64; 3]> = executed.iter().map(mm).collect();
    let me: Vec<[f64; 3]> = mean.iter().map(mm).collect();
    let all = || ex.iter().chain(me.iter());
    let xr = range_of(all().map(|p| p[0]), 0.06).unwrap_or((0.0, 1.0));
    let yr = range_of(all().map(|p| p[1]), 0.06).unwrap_or((0.0, 1.0));
    let (xr, yr) = equal_aspect(xr, yr);
    let zr = range_of(all().map(|p| p[2]), 0.1).unwrap_or((0.0, 1.0));
    macro_rules! body {
        ($root:expr) => {{
            let root = $root;
            let (left, right) = root.split_horizontally(root.dim_in_pixel().1);
            let mut c = ChartBuilder::on(&left)
                .caption("TCP path, top view", (FAMILY, 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
                .map_err(e2s)?;
            c.configure_mesh()
                .x_desc("x [mm]")
                .y_desc("y [mm]")
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 15))
                .draw()
                .map_err(e2s)?;
            c.draw_series(LineSeries::new(
                me.iter().map(|p| (p[0], p[1])),
                BLUE.stroke_width(4),
            ))
            .map_err(e2s)?
            .label("ProMP mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(4)));
            c.draw_series(LineSeries::new(
                ex.iter().map(|p| (p[0], p[1])),
                RED.stroke_width(2),
            ))
            .map_err(e2s)?
            .label("executed")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
            c.configure_series_labels()
                .label_font((FAMILY, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(e2s)?;
            let mut c = ChartBuilder::on(&right)
                .caption("Height", (FAMILY, 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..1.0, zr.0..zr.1)
                .map_err(e2s)?;
            c.configure_mesh()
                .x_desc("phase z")
                .y_desc("z [mm]")
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 15))
                .draw()
                .map_err(e2s)?;
            let phase = |i: usize, len: usize| {
                if len > 1 {
                    i as f64 / (len - 1) as f64
                } else {
                    0.0
                }
            };
            c.draw_series(LineSeries::new(
                me.iter()
                    .enumerate()
                    .map(|(i, p)| (phase(i, me.len()), p[2])),
                BLUE.stroke_width(4),
            ))
            .map_err(e2s)?;
            c.draw_series(LineSeries::new(
                ex.iter()
                    .enumerate()
                    .map(|(i, p)| (phase(i, ex.len()), p[2])),
                RED.stroke_width(2),
            ))
            .map_err(e2s)?;
            Ok(())
        }};
    }
    render(path, (1500, 760), |r| body!(r), |r| body!(r))
}

/// Figure 6: ProMP means conditioned on several targets, over the table (top view, mm).
/// `table` is `[x0, x1, y0, y1]` in metres (drawn as the table plate), `means[i]` the path
/// (metres) conditioned to `targets[i]` (metres); the unconditioned mean may be passed as
/// `original`.
pub fn targets_plot(
    path: &Path,
    table: [f64; 4],
    means: &[Vec<[f64; 3]>],
    targets: &[[f64; 3]],
    original: Option<&[[f64; 3]]>,
) -> Result<(), FigureError> {
    const FIG: &str = "targets_plot";
    if means.is_empty() || means.len() != targets.len() || means.iter().any(|m| m.is_empty()) {
        return Err(FigureError::Data {
            figure: FIG,
            reason: format!(
                "{} means and {} targets; need one non-empty mean per target",
                means.len(),
                targets.len()
            ),
        });
    }
    check_finite(FIG, "table", table.iter().copied())?;
    if table[0] >= table[1] || table[2] >= table[3] {
        return Err(FigureError::Data {
            figure: FIG,
            reason: format!("table {table:?} is not [x0 < x1, y0 < y1]"),
        });
    }
    check_finite(FIG, "means", means.iter().flatten().flatten().copied())?;
    check_finite(FIG, "targets", targets.iter().flatten().copied())?;
    if let Some(o) = original {
        check_finite(FIG, "original", o.iter().flatten().copied())?;
    }
    let t = [
        table[0] * 1e3,
        table[1] * 1e3,
        table[2] * 1e3,
        table[3] * 1e3,
    ];
    let xs = means
        .iter()
        .flatten()
        .chain(targets.iter())
        .chain(original.unwrap_or(&[]).iter())
        .map(|p| p[0] * 1e3)
        .chain([t[0], t[1]]);
    let ys = means
        .iter()
        .flatten()
        .chain(targets.iter())
        .chain(original.unwrap_or(&[]).iter())
        .map(|p| p[1] * 1e3)
        .chain([t[2], t[3]]);
    let xr = range_of(xs, 0.05).unwrap_or((0.0, 1.0));
    let yr = range_of(ys, 0.05).unwrap_or((0.0, 1.0));
    let (xr, yr) = equal_aspect(xr, yr);
    let palette = [
        RED,
        GREEN,
        MAGENTA,
        CYAN,
        RGBColor(255, 140, 0),
        RGBColor(128, 0, 128),
    ];
    macro_rules! body {
        ($root:expr) => {{
            let root = $root;
            let mut c = ChartBuilder::on(root)
                .caption(
                    "Placing ProMP conditioned on new targets (top view)",
                    (FAMILY, 20),
                )
                .margin(14)
                .x_label_area_size(44)
                .y_label_area_size(64)
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
                .map_err(e2s)?;
            c.configure_mesh()
                .x_desc("x [mm] (robot frame)")
                .y_desc("y [mm] (robot frame)")
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 15))
                .draw()
                .map_err(e2s)?;
            c.draw_series([Rectangle::new(
                [(t[0], t[2]), (t[1], t[3])],
                RGBColor(222, 200, 160).mix(0.5).filled(),
            )])
            .map_err(e2s)?
            .label("table")
            .legend(|(x, y)| {
                Rectangle::new(
                    [(x, y - 5), (x + 20, y + 5)],
                    RGBColor(222, 200, 160).filled(),
                )
            });
            if let Some(o) = original {
                c.draw_series(LineSeries::new(
                    o.iter().map(|p| (p[0] * 1e3, p[1] * 1e3)),
                    BLUE.stroke_width(3),
                ))
                .map_err(e2s)?
                .label("learned mean")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(3)));
            }
            for (i, (m, tg)) in means.iter().zip(targets).enumerate() {
                let col = palette[i % palette.len()];
                c.draw_series(LineSeries::new(
                    m.iter().map(|p| (p[0] * 1e3, p[1] * 1e3)),
                    col.stroke_width(2),
                ))
                .map_err(e2s)?;
                let cross = c
                    .draw_series([Cross::new(
                        (tg[0] * 1e3, tg[1] * 1e3),
                        8,
                        col.stroke_width(3),
                    )])
                    .map_err(e2s)?;
                if i == 0 {
                    cross
                        .label("conditioned mean → target (×)")
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                        });
                }
            }
            c.configure_series_labels()
                .label_font((FAMILY, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(e2s)?;
            Ok(())
        }};
    }
    render(path, (1000, 900), |r| body!(r), |r| body!(r))
}

/// Colour of a landmark dot in [`landmarks_over_frames`]: pure green, which neither skin nor the
/// grey scenes show, so a reader of the figure can find the dots by colour.
pub const LANDMARK_RGB: [u8; 3] = [0, 255, 0];
/// Colour of the bones between landmarks.
const BONE_RGB: RGBColor = RGBColor(255, 220, 0);
/// Radius of a landmark dot (px).
pub const LANDMARK_RADIUS_PX: i32 = 3;

/// One tile of [`landmarks_over_frames`]: a colour frame and the landmarks tracked on it.
pub struct LandmarkFrame {
    /// Caption (drawn in the tile's top-left corner).
    pub title: String,
    /// Frame width (px).
    pub width: u32,
    /// Frame height (px).
    pub height: u32,
    /// Row-major RGB8 pixels, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Landmark pixels `[u, v]` in the frame (MediaPipe's 21-joint layout: the wrist, then four
    /// joints per finger from the thumb to the little finger), or none when no hand was found.
    pub landmarks: Option<Vec<[f64; 2]>>,
}

/// Where [`landmarks_over_frames`] put tile `index` of frames `width` wide: its top-left corner
/// in the figure (tiles side by side at their native size, so a frame pixel (u, v) is figure
/// pixel (x + u, y + v)).
pub fn landmark_tile_origin(index: usize, width: u32) -> [u32; 2] {
    [index as u32 * width, 0]
}

/// Tracked landmarks (green dots, yellow bones) over colour frames, the frames side by side at
/// their native size (PNG). Every frame must have the size of the first.
pub fn landmarks_over_frames(path: &Path, frames: &[LandmarkFrame]) -> Result<(), FigureError> {
    const FIG: &str = "landmarks_over_frames";
    let first = frames.first().ok_or(FigureError::Data {
        figure: FIG,
        reason: "no frames".into(),
    })?;
    let (w, h) = (first.width, first.height);
    for (i, f) in frames.iter().enumerate() {
        if (f.width, f.height) != (w, h) || f.rgb.len() != (w * h * 3) as usize {
            return Err(FigureError::Data {
                figure: FIG,
                reason: format!(
                    "frame {i}: {}×{} with {} bytes, expected {w}×{h} RGB like frame 0",
                    f.width,
                    f.height,
                    f.rgb.len()
                ),
            });
        }
        if let Some(l) = &f.landmarks {
            check_finite(FIG, "landmarks", l.iter().flatten().copied())?;
        }
    }
    if !path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return Err(FigureError::Format {
            path: path.to_path_buf(),
        });
    }
    ensure_font()?;
    let fail = |reason: String| FigureError::Draw {
        path: path.to_path_buf(),
        reason,
    };
    let size = (w * frames.len() as u32, h);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    let draw = || -> DrawResult<()> {
        root.fill(&WHITE).map_err(e2s)?;
        let green = RGBColor(LANDMARK_RGB[0], LANDMARK_RGB[1], LANDMARK_RGB[2]);
        for (i, f) in frames.iter().enumerate() {
            let [x0, y0] = landmark_tile_origin(i, w).map(|v| v as i32);
            for (k, px) in f.rgb.chunks_exact(3).enumerate() {
                let (u, v) = ((k as u32 % w) as i32, (k as u32 / w) as i32);
                root.draw_pixel((x0 + u, y0 + v), &RGBColor(px[0], px[1], px[2]))
                    .map_err(e2s)?;
            }
            if let Some(l) = &f.landmarks {
                let at = |p: &[f64; 2]| (x0 + p[0].round() as i32, y0 + p[1].round() as i32);
                for finger in 0..5 {
                    let chain: Vec<(i32, i32)> = std::iter::once(0)
                        .chain((1..=4).map(|j| 4 * finger + j))
                        .filter_map(|j| l.get(j).map(at))
                        .collect();
                    root.draw(&PathElement::new(chain, BONE_RGB.stroke_width(2)))
                        .map_err(e2s)?;
                }
                for p in l {
                    root.draw(&Circle::new(at(p), LANDMARK_RADIUS_PX, green.filled()))
                        .map_err(e2s)?;
                }
            }
            root.draw(&Text::new(
                f.title.clone(),
                (x0 + 8, y0 + 8),
                (FAMILY, 18).into_font().color(&WHITE),
            ))
            .map_err(e2s)?;
        }
        Ok(())
    };
    draw().map_err(fail)?;
    root.present().map_err(|e| fail(e2s(e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks the PNG signature and decodes the header and image with the `png` crate.
    fn assert_png(path: &Path, w: u32, h: u32) {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (w, h));
        let mut buf = vec![0; reader.output_buffer_size()];
        let frame = reader.next_frame(&mut buf).unwrap();
        // Not a blank canvas: something other than white was drawn.
        assert!(buf[..frame.buffer_size()].iter().any(|&b| b < 200));
    }

    /// A fresh path under a per-process directory (removed by [`cleanup`] at the end of a test).
    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("mimic-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn cleanup(paths: &[&Path]) {
        for p in paths {
            let _ = std::fs::remove_file(p);
        }
    }

    fn circle(n: usize, r: f64, c: [f64; 2]) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * 6.0;
                [c[0] + r * a.cos(), c[1] + r * a.sin()]
            })
            .collect()
    }

    #[test]
    fn sweep_plot_writes_png_and_svg() {
        let rows: Vec<SweepRow> = (4..=18)
            .map(|n| SweepRow {
                n_basis: n,
                fit_error_m: 0.01 / n as f64,
                reproduction_error_m: 0.02 / n as f64 + 0.001,
                log_likelihood: 1000.0 * n as f64,
            })
            .collect();
        let p = tmp("sweep.png");
        sweep_plot(&p, &rows).unwrap();
        assert_png(&p, 1400, 560);
        let s = tmp("sweep.svg");
        sweep_plot(&s, &rows).unwrap();
        assert!(std::fs::read_to_string(&s).unwrap().contains("<svg"));
        assert!(matches!(sweep_plot(&p, &[]), Err(FigureError::Data { .. })));
        let mut bad = rows.clone();
        bad[3].log_likelihood = f64::NAN;
        assert!(sweep_plot(&p, &bad)
            .unwrap_err()
            .to_string()
            .contains("not finite"));
        assert!(matches!(
            sweep_plot(&tmp("x.jpg"), &rows),
            Err(FigureError::Format { .. })
        ));
        cleanup(&[&p, &s]);
    }

    #[test]
    fn panels_write_png() {
        let panels: Vec<Panel> = (0..10)
            .map(|d| {
                let mean = circle(200, 30.0, [d as f64, 0.0]);
                Panel {
                    title: format!("digit {d}"),
                    demos: (0..3)
                        .map(|k| circle(150, 28.0 + k as f64 * 2.0, [d as f64, 0.0]))
                        .collect(),
                    band: mean
                        .iter()
                        .map(|p| ([p[0] - 2.0, p[1] - 2.0], [p[0] + 2.0, p[1] + 2.0]))
                        .collect(),
                    mean,
                    axis_labels: ["x [mm]".into(), "y [mm]".into()],
                }
            })
            .collect();
        let p = tmp("panels.png");
        demos_and_mean_panels(&p, &panels).unwrap();
        assert_png(&p, 360 * 5, 360 * 2);
        assert!(demos_and_mean_panels(&p, &[Panel::default()]).is_err());
        cleanup(&[&p]);
    }

    #[test]
    fn pose_axes_writes_png() {
        let pos: Vec<Vector3<f64>> = (0..100)
            .map(|i| {
                let a = i as f64 * 0.06;
                Vector3::new(0.4 + 0.05 * a.cos(), 0.05 * a.sin(), 0.1 + 0.001 * i as f64)
            })
            .collect();
        let rot: Vec<UnitQuaternion<f64>> = (0..100)
            .map(|i| UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, i as f64 * 0.01))
            .collect();
        let p = tmp("pose.png");
        pose_axes_plot(&p, &pos, &rot, 12).unwrap();
        assert_png(&p, 1000, 800);
        assert!(pose_axes_plot(&p, &pos, &rot[..3], 12).is_err());
        cleanup(&[&p]);
    }

    #[test]
    fn landmarks_are_drawn_at_their_pixels_in_each_tile() {
        let (w, h) = (120, 100);
        let frame = |l: Option<Vec<[f64; 2]>>| LandmarkFrame {
            title: "f".into(),
            width: w,
            height: h,
            rgb: vec![90; (w * h * 3) as usize],
            landmarks: l,
        };
        let marks: Vec<[f64; 2]> = (0..21).map(|i| [30.0 + 3.0 * i as f64, 60.0]).collect();
        let p = tmp("landmarks.png");
        landmarks_over_frames(&p, &[frame(None), frame(Some(marks.clone()))]).unwrap();
        let dec = png::Decoder::new(std::fs::File::open(&p).unwrap());
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (2 * w, h));
        let px = |x: u32, y: u32| {
            let k = 3 * (y * info.width + x) as usize;
            [buf[k], buf[k + 1], buf[k + 2]]
        };
        let [x0, _] = landmark_tile_origin(1, w);
        for m in &marks {
            assert_eq!(px(x0 + m[0] as u32, m[1] as u32), LANDMARK_RGB);
            // The first tile has no hand: its frame is untouched there.
            assert_eq!(px(m[0] as u32, m[1] as u32), [90; 3]);
        }
        let short = LandmarkFrame {
            rgb: vec![0; 3],
            ..frame(None)
        };
        assert!(landmarks_over_frames(&p, &[frame(None), short]).is_err());
        cleanup(&[&p]);
    }

    #[test]
    fn overlay_and_targets_write_png() {
        let mean: Vec<[f64; 3]> = (0..200)
            .map(|i| [0.4 + i as f64 * 1e-4, 0.01 * (i as f64 * 0.05).sin(), 0.05])
            .collect();
        let exec: Vec<[f64; 3]> = mean
            .iter()
            .map(|p| [p[0] + 5e-4, p[1], p[2] + 2e-4])
            .collect();
        let p = tmp("overlay.png");
        paths_overlay(&p, &exec, &mean).unwrap();
        assert_png(&p, 1500, 760);
        assert!(paths_overlay(&p, &[], &mean).is_err());
        cleanup(&[&p]);
        let targets = [[0.5, -0.2, 0.05], [0.55, -0.25, 0.05], [0.45, -0.3, 0.05]];
        let means: Vec<Vec<[f64; 3]>> = targets
            .iter()
            .map(|t| {
                (0..50)
                    .map(|i| {
                        let s = i as f64 / 49.0;
                        [0.5 + s * (t[0] - 0.5), s * t[1], 0.1]
                    })
                    .collect()
            })
            .collect();
        let p = tmp("targets.png");
        targets_plot(&p, [0.2, 0.8, -0.4, 0.4], &means, &targets, Some(&mean)).unwrap();
        assert_png(&p, 1000, 900);
        assert!(targets_plot(&p, [0.8, 0.2, -0.4, 0.4], &means, &targets, None).is_err());
        cleanup(&[&p]);
    }
}
