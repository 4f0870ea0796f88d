//! Plots of an evaluation, as PNG and SVG (the paper's Figs. 6, 9 and 14):
//! - `trajectories`: the aligned estimates over the reference (markers as squares, labelled),
//!   equal metres per pixel on both axes;
//! - `error_vs_step`: error (m) against the detected step;
//! - `error_cdf`: the empirical cumulative distribution of the errors.
//!
//! Text uses DejaVu Sans (embedded by the `dejavu` crate) registered with plotters' ab_glyph
//! font table, so rendering does not depend on system fonts. PNGs are rendered into memory and
//! written atomically like every other output.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle, Palette99};

use reloc_pdr_core::io::write_atomic;

use crate::error::{EvalError, Result};
use crate::evaluate::Evaluation;
use crate::metrics::empirical_cdf;

/// Size of every plot, pixels.
pub const PLOT_SIZE: (u32, u32) = (1000, 800);
/// Font family name the DejaVu font is registered under.
const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 28;
const LABEL_PX: u32 = 20;
const MARGIN_PX: u32 = 20;
const X_LABEL_AREA_PX: u32 = 55;
const Y_LABEL_AREA_PX: u32 = 75;
/// Height of one legend row and the legend's padding, pixels (room kept free above the data).
const LEGEND_ROW_PX: f64 = 26.0;
const LEGEND_PAD_PX: f64 = 30.0;
/// Relative padding after the last detected step on the step axis.
const STEP_AXIS_PAD: f64 = 0.02;
/// Relative padding added around the data of the trajectory plot.
const TRAJECTORY_PAD: f64 = 0.05;

type DrawResult<T> = std::result::Result<T, String>;

/// Registers DejaVu Sans (regular and bold) once; later calls return the first outcome.
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(EvalError::Plot {
            path: PathBuf::from("DejaVuSans.ttf"),
            message: "the embedded DejaVu font could not be registered".into(),
        })
    }
}

fn color(k: usize) -> RGBColor {
    let c = Palette99::pick(k).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

fn de<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn title_for(ev: &Evaluation) -> String {
    format!(
        "{} errors, alignment {}",
        ev.config.errors.name(),
        ev.config.align.name()
    )
}

/// Clears `root` to white and draws the plot's title (`what` and the evaluation settings).
fn titled_canvas<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    what: &str,
    ev: &Evaluation,
) -> DrawResult<DrawingArea<DB, Shift>> {
    root.fill(&WHITE).map_err(de)?;
    root.titled(&format!("{what} ({})", title_for(ev)), (FONT, TITLE_PX))
        .map_err(de)
}

fn draw_trajectories<DB: DrawingBackend>(
    ev: &Evaluation,
    root: DrawingArea<DB, Shift>,
) -> DrawResult<()> {
    let area = titled_canvas(&root, "Trajectories", ev)?;
    let refs: Vec<(f64, f64)> = ev.reference.points.iter().map(|p| (p.x, p.y)).collect();
    let mut xs: Vec<f64> = refs.iter().map(|p| p.0).collect();
    let mut ys: Vec<f64> = refs.iter().map(|p| p.1).collect();
    for r in &ev.results {
        xs.extend(r.aligned.iter().map(|p| p.position.x));
        ys.extend(r.aligned.iter().map(|p| p.position.y));
    }
    let (x0, x1) = bounds(&xs);
    let (y0, y1) = bounds(&ys);
    // Equal scale: one metres-per-pixel for both axes, the data in the lower part of the plot and
    // a free band at the top for the legend.
    let (w, h) = area.dim_in_pixel();
    let plot_w = f64::from(w.saturating_sub(2 * MARGIN_PX + Y_LABEL_AREA_PX).max(1));
    let plot_h = f64::from(h.saturating_sub(2 * MARGIN_PX + X_LABEL_AREA_PX).max(1));
    let legend_entries = ev.results.len() + 2;
    let legend_px = (LEGEND_ROW_PX * legend_entries as f64 + LEGEND_PAD_PX).min(0.5 * plot_h);
    let m_per_px =
        ((x1 - x0) / plot_w).max((y1 - y0) / (plot_h - legend_px)) * (1.0 + 2.0 * TRAJECTORY_PAD);
    let cx = 0.5 * (x0 + x1);
    let hx = 0.5 * m_per_px * plot_w;
    let data_h = (y1 - y0) / m_per_px;
    let y_bottom = y0 - 0.5 * (plot_h - legend_px - data_h) * m_per_px;
    let y_top = y_bottom + plot_h * m_per_px;
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d((cx - hx)..(cx + hx), y_bottom..y_top)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FONT, LABEL_PX))
        .axis_desc_style((FONT, LABEL_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(de)?;
    let grey = RGBColor(90, 90, 90);
    if ev.reference.format.is_dense() {
        chart
            .draw_series(LineSeries::new(refs.iter().copied(), grey.stroke_width(3)))
            .map_err(de)?
            .label("reference")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 25, y)], grey.stroke_width(3))
            });
    } else {
        chart
            .draw_series(LineSeries::new(
                refs.iter().copied(),
                grey.mix(0.5).stroke_width(1),
            ))
            .map_err(de)?;
        chart
            .draw_series(refs.iter().map(|&p| Rectangle::new([p, p], BLACK.filled())))
            .map_err(de)?;
        chart
            .draw_series(
                refs.iter().map(|&p| {
                    EmptyElement::at(p) + Rectangle::new([(-5, -5), (5, 5)], BLACK.filled())
                }),
            )
            .map_err(de)?
            .label("reference markers")
            .legend(|(x, y)| Rectangle::new([(x + 7, y - 5), (x + 17, y + 5)], BLACK.filled()));
        chart
            .draw_series(
                marker_labels(&ev.reference.points)
                    .into_iter()
                    .map(|(p, text)| {
                        EmptyElement::at(p)
                            + Text::new(text, (7, -18), (FONT, LABEL_PX - 4).into_font())
                    }),
            )
            .map_err(de)?;
    }
    for (k, r) in ev.results.iter().enumerate() {
        let c = color(k);
        let origin = r.aligned_origin.map(|o| (o.x, o.y));
        chart
            .draw_series(LineSeries::new(
                origin
                    .into_iter()
                    .chain(r.aligned.iter().map(|p| (p.position.x, p.position.y))),
                c.stroke_width(2),
            ))
            .map_err(de)?
            .label(r.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 25, y)], c.stroke_width(3)));
    }
    if let Some(start) = refs.first() {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                *start,
                9,
                RED.filled(),
            )))
            .map_err(de)?
            .label("start")
            .legend(|(x, y)| TriangleMarker::new((x + 12, y), 7, RED.filled()));
    }
    draw_legend(&mut chart)?;
    root.present().map_err(de)
}

type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart2d<'a, DB>) -> DrawResult<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, LABEL_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(de)
}

/// Markers closer than this share one label, metres (a walk passes the same marker twice).
const SAME_MARKER_M: f64 = 0.5;

/// One label per distinct marker position: the ids of every pass there, comma-separated.
fn marker_labels(points: &[crate::reference::RefPoint]) -> Vec<((f64, f64), String)> {
    let mut labels: Vec<((f64, f64), Vec<String>)> = Vec::new();
    for p in points {
        let Some(id) = &p.id else { continue };
        match labels
            .iter_mut()
            .find(|(q, _)| (q.0 - p.x).hypot(q.1 - p.y) < SAME_MARKER_M)
        {
            Some((_, ids)) => ids.push(id.clone()),
            None => labels.push(((p.x, p.y), vec![id.clone()])),
        }
    }
    labels
        .into_iter()
        .map(|(p, ids)| (p, ids.join(",")))
        .collect()
}

/// Data ranges narrower than this are widened to one unit so that the axis is drawable.
const MIN_AXIS_RANGE: f64 = 1e-9;

fn bounds(v: &[f64]) -> (f64, f64) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < MIN_AXIS_RANGE {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

fn draw_error_vs_step<DB: DrawingBackend>(
    ev: &Evaluation,
    root: DrawingArea<DB, Shift>,
) -> DrawResult<()> {
    let area = titled_canvas(&root, "Error vs detected step", ev)?;
    let max_step = ev
        .results
        .iter()
        .flat_map(|r| r.aligned.iter().map(|p| p.step))
        .max()
        .unwrap_or(1)
        .max(1) as f64
        * (1.0 + STEP_AXIS_PAD);
    let max_err = ev
        .results
        .iter()
        .flat_map(|r| r.step_errors.iter().map(|s| s.error))
        .fold(0.0, f64::max)
        .max(1e-3)
        * 1.1;
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d(0.0..max_step, 0.0..max_err)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc("detected step")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_desc(format!("{} error (m)", ev.config.errors.name()))
        .label_style((FONT, LABEL_PX))
        .axis_desc_style((FONT, LABEL_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(de)?;
    for (k, r) in ev.results.iter().enumerate() {
        let c = color(k);
        let pts: Vec<(f64, f64)> = r
            .step_errors
            .iter()
            .map(|s| (s.step as f64, s.error))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
            .map_err(de)?
            .label(r.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 25, y)], c.stroke_width(3)));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(de)?;
    }
    draw_legend(&mut chart)?;
    root.present().map_err(de)
}

fn draw_cdf<DB: DrawingBackend>(ev: &Evaluation, root: DrawingArea<DB, Shift>) -> DrawResult<()> {
    let area = titled_canvas(&root, "Cumulative distribution of errors", ev)?;
    let cdfs: Vec<Vec<(f64, f64)>> = ev
        .results
        .iter()
        .map(|r| empirical_cdf(&r.step_errors.iter().map(|s| s.error).collect::<Vec<_>>()))
        .collect();
    let max_err = cdfs
        .iter()
        .flat_map(|c| c.iter().map(|p| p.0))
        .fold(0.0, f64::max)
        .max(1e-3)
        * 1.05;
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d(0.0..max_err, 0.0..1.02)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc(format!("{} error (m)", ev.config.errors.name()))
        .y_desc("cumulative fraction")
        .label_style((FONT, LABEL_PX))
        .axis_desc_style((FONT, LABEL_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(de)?;
    for (k, (r, cdf)) in ev.results.iter().zip(&cdfs).enumerate() {
        let c = color(k);
        // A step function: up at each sorted error.
        let mut pts = vec![(0.0, 0.0)];
        let mut prev = 0.0;
        for &(e, f) in cdf {
            pts.push((e, prev));
            pts.push((e, f));
            prev = f;
        }
        pts.push((max_err, prev));
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))
            .map_err(de)?
            .label(r.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 25, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, LABEL_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(de)?;
    root.present().map_err(de)
}

/// The three plots.
#[derive(Debug, Clone, Copy)]
enum PlotKind {
    Trajectories,
    ErrorVsStep,
    ErrorCdf,
}

impl PlotKind {
    fn name(self) -> &'static str {
        match self {
            PlotKind::Trajectories => "trajectories",
            PlotKind::ErrorVsStep => "error_vs_step",
            PlotKind::ErrorCdf => "error_cdf",
        }
    }

    fn draw<DB: DrawingBackend>(
        self,
        ev: &Evaluation,
        root: DrawingArea<DB, Shift>,
    ) -> DrawResult<()> {
        match self {
            PlotKind::Trajectories => draw_trajectories(ev, root),
            PlotKind::ErrorVsStep => draw_error_vs_step(ev, root),
            PlotKind::ErrorCdf => draw_cdf(ev, root),
        }
    }
}

fn plot_err(path: &Path, message: String) -> EvalError {
    EvalError::Plot {
        path: path.to_path_buf(),
        message,
    }
}

fn write_png(path: &Path, ev: &Evaluation, kind: PlotKind) -> Result<()> {
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![0u8; (w as usize) * (h as usize) * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, PLOT_SIZE).into_drawing_area();
        kind.draw(ev, root).map_err(|m| plot_err(path, m))?;
    }
    write_atomic(path, |out| {
        use image::ImageEncoder;
        image::codecs::png::PngEncoder::new(out)
            .write_image(&buf, w, h, image::ColorType::Rgb8)
            .map_err(|e| reloc_pdr_core::Error::invalid(path, format!("png: {e}")))
    })?;
    Ok(())
}

fn write_svg(path: &Path, ev: &Evaluation, kind: PlotKind) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE).into_drawing_area();
        kind.draw(ev, root).map_err(|m| plot_err(path, m))?;
    }
    write_atomic(path, |out| {
        out.write_all(svg.as_bytes())
            .map_err(|e| reloc_pdr_core::Error::io(path, e))
    })?;
    Ok(())
}

/// Draws the three plots as `<name>.png` and `<name>.svg` in `out_dir` and returns their paths.
///
/// # Errors
/// [`EvalError::Plot`] when drawing fails; I/O errors naming the file.
pub fn write_plots(ev: &Evaluation, out_dir: &Path) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    let mut written = Vec::new();
    for kind in [
        PlotKind::Trajectories,
        PlotKind::ErrorVsStep,
        PlotKind::ErrorCdf,
    ] {
        let p = out_dir.join(format!("{}.png", kind.name()));
        write_png(&p, ev, kind)?;
        written.push(p);
        let s = out_dir.join(format!("{}.svg", kind.name()));
        write_svg(&s, ev, kind)?;
        written.push(s);
    }
    Ok(written)
}
