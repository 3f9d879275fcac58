//! The run's curve plot: training loss against steps (left) and a validation metric against
//! steps (right), drawn with plotters into memory and written as PNG by fathom's own writer (no
//! system fonts or image libraries: the font is a small embedded subset of DejaVu Sans).

use std::path::Path;
use std::sync::Once;

use fathom_data::io::write_rgb_png;
use fathom_tensor::{Error, Result, Tensor};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use super::run_dir::MetricRow;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");

fn ensure_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn plot_err(e: impl std::fmt::Display) -> Error {
    Error::invalid("plot", format!("drawing failed: {e}"))
}

/// Writes plotters' interleaved RGB buffer as a PNG (through fathom's planar image writer).
fn write_buffer(path: &Path, buf: &[u8], w: u32, h: u32) -> Result<()> {
    let n = (w * h) as usize;
    let mut planar = vec![0.0f32; 3 * n];
    for (i, px) in buf.chunks_exact(3).enumerate() {
        for c in 0..3 {
            planar[c * n + i] = px[c] as f32 / 255.0;
        }
    }
    write_rgb_png(
        path,
        &Tensor::from_vec(planar, &[3, h as usize, w as usize])?,
    )
}

/// A named curve of (x, y) points in its colour.
type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);

/// Draws one series (x, y) in a chart area with a title; empty series draw an empty frame.
fn draw_series<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    series: &[Series<'_>],
    log_y: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let pts = series
        .iter()
        .flat_map(|(_, p, _)| p.iter())
        .filter(|(_, y)| y.is_finite() && (!log_y || *y > 0.0));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.1, 1.0);
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        y1 = y0 * 1.1 + 1e-6;
    }
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(56);
    if log_y {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0 * 0.9..y1 * 1.1).log_scale())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        for (name, p, c) in series {
            let p: Vec<_> = p
                .iter()
                .copied()
                .filter(|(_, y)| *y > 0.0 && y.is_finite())
                .collect();
            let c = *c;
            chart
                .draw_series(LineSeries::new(p, c.stroke_width(2)))
                .map_err(plot_err)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 12))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
    } else {
        let pad = (y1 - y0) * 0.05;
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        for (name, p, c) in series {
            let c = *c;
            chart
                .draw_series(LineSeries::new(p.iter().copied(), c.stroke_width(2)))
                .map_err(plot_err)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(p.iter().map(|&(x, y)| Circle::new((x, y), 3, c.filled())))
                .map_err(plot_err)?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 12))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
    }
    Ok(())
}

/// Redraws the run's plot from its metric rows: training loss (log scale) and the validation
/// metric `metric` (and the constant baseline, if given).
pub fn draw_run_plot(
    path: &Path,
    rows: &[MetricRow],
    metric: &str,
    baseline: Option<f64>,
) -> Result<()> {
    ensure_font();
    let (w, h) = (1000u32, 380u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (left, right) = root.split_horizontally(w / 2);
        let loss: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.kind == "step")
            .filter_map(|r| {
                r.values
                    .iter()
                    .find(|(k, _)| k == "loss")
                    .map(|(_, v)| (r.step as f64, *v))
            })
            .collect();
        draw_series(&left, "training loss", &[("loss", loss, BLUE)], true)?;
        let val: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.kind == "val")
            .filter_map(|r| {
                r.values
                    .iter()
                    .find(|(k, _)| k == metric)
                    .map(|(_, v)| (r.step as f64, *v))
            })
            .collect();
        let mut series = vec![("model", val.clone(), RED)];
        if let (Some(b), Some(first), Some(last)) = (baseline, val.first(), val.last()) {
            series.push((
                "constant depth",
                vec![(first.0, b), (last.0.max(first.0 + 1.0), b)],
                RGBColor(120, 120, 120),
            ));
        }
        draw_series(&right, &format!("validation {metric}"), &series, false)?;
        root.present().map_err(plot_err)?;
    }
    write_buffer(path, &buf, w, h)
}

/// Draws fastai's LR-finder curve (smoothed loss against a log-scaled learning rate) with the
/// suggested rate marked.
pub fn draw_lr_plot(path: &Path, lrs: &[f64], losses: &[f64], suggestion: f64) -> Result<()> {
    ensure_font();
    let (w, h) = (640u32, 420u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let pts: Vec<(f64, f64)> = lrs
            .iter()
            .zip(losses)
            .map(|(&x, &y)| (x, y))
            .filter(|(x, y)| *x > 0.0 && y.is_finite())
            .collect();
        let (x0, x1) = (
            pts.first().map(|p| p.0).unwrap_or(1e-7),
            pts.last().map(|p| p.0).unwrap_or(10.0),
        );
        let (y0, y1) = pts
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
        let (y0, y1) = if y0 < y1 { (y0, y1) } else { (0.0, 1.0) };
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("LR finder (suggestion {suggestion:.2e})"),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((x0..x1.max(x0 * 1.01)).log_scale(), y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("learning rate")
            .y_desc("loss")
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
            .map_err(plot_err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(suggestion, y0), (suggestion, y1)],
                RED.stroke_width(1),
            )))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    write_buffer(path, &buf, w, h)
}
