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

/// Redraws the run's plot from its metric rows: training loss and its logged parts (a GAN's
/// `d_loss`, `g_gan`, `g_l1`, …; log scale) and the validation metric `metric` (and the constant
/// baseline, if given).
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
        let steps: Vec<&MetricRow> = rows.iter().filter(|r| r.kind == "step").collect();
        let mut names: Vec<&str> = vec!["loss"];
        for r in &steps {
            for (k, _) in &r.values {
                if !names.contains(&k.as_str()) {
                    names.push(k);
                }
            }
        }
        let colours = [
            BLUE,
            RGBColor(230, 120, 0),
            RGBColor(0, 150, 60),
            MAGENTA,
            RGBColor(120, 80, 40),
            CYAN,
        ];
        let series: Vec<Series<'_>> = names
            .iter()
            .enumerate()
            .map(|(i, &name)| {
                let pts = steps
                    .iter()
                    .filter_map(|r| {
                        r.values
                            .iter()
                            .find(|(k, _)| k == name)
                            .map(|(_, v)| (r.step as f64, *v))
                    })
                    .collect();
                (name, pts, colours[i % colours.len()])
            })
            .collect();
        draw_series(&left, "training loss", &series, true)?;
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

/// The loss of the sweep at `lr`: interpolated in log-lr between the two nearest steps (the
/// first or last step's outside the sweep).
fn loss_at(pts: &[(f64, f64)], lr: f64) -> Option<f64> {
    let i = pts.iter().position(|p| p.0 >= lr)?;
    if i == 0 {
        return Some(pts[0].1);
    }
    let ((xa, ya), (xb, yb)) = (pts[i - 1], pts[i]);
    let t = (lr.ln() - xa.ln()) / (xb.ln() - xa.ln());
    Some(ya + t * (yb - ya))
}

/// Writes fastai's `plot_lr_find`: the smoothed loss against the learning rate (log axis), each
/// suggestion `(name, lr)` a marker on the curve with its rate in the legend.
pub fn draw_lr_plot(
    path: &Path,
    lrs: &[f64],
    losses: &[f64],
    suggestions: &[(&str, f64)],
) -> Result<()> {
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
            .caption("Learning-rate finder", ("sans-serif", 18))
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
            .draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2)))
            .map_err(plot_err)?;
        let colours = [RED, GREEN, MAGENTA, CYAN, BLACK];
        for (i, &(name, lr)) in suggestions.iter().enumerate() {
            let Some(loss) = loss_at(&pts, lr).filter(|_| lr.is_finite() && lr > 0.0) else {
                continue;
            };
            let c = colours[i % colours.len()];
            chart
                .draw_series(std::iter::once(Circle::new((lr, loss), 5, c.filled())))
                .map_err(plot_err)?
                .label(format!("{name}: {lr:.2e}"))
                .legend(move |(x, y)| Circle::new((x, y), 5, c.filled()));
        }
        if !suggestions.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .position(SeriesLabelPosition::LowerLeft)
                .draw()
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    write_buffer(path, &buf, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_suggestion_sits_on_the_curve_interpolated_in_log_lr() {
        let pts = [(1e-4, 2.0), (1e-2, 1.0), (1.0, 3.0)];
        assert_eq!(loss_at(&pts, 1e-5), Some(2.0));
        assert!((loss_at(&pts, 1e-3).unwrap() - 1.5).abs() < 1e-12);
        assert!((loss_at(&pts, 1e-1).unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(loss_at(&pts, 10.0), None, "beyond the sweep: no marker");
    }

    /// Every suggestion gets its own marker colour in the written plot.
    #[test]
    fn every_suggestion_is_marked() {
        let dir = std::env::temp_dir().join(format!("fathom-lr-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let lrs: Vec<f64> = (0..50).map(|i| 1e-6 * 10f64.powf(i as f64 / 7.0)).collect();
        let losses: Vec<f64> = lrs
            .iter()
            .map(|l| 1.0 + (l.log10() + 2.0).powi(2) * 0.1)
            .collect();
        let count = |path: &Path, rgb: [f32; 3]| {
            let img = fathom_data::io::read_rgb_png(path).unwrap();
            let (c, n) = (img.shape()[0], img.shape()[1] * img.shape()[2]);
            assert_eq!(c, 3);
            let d = img.data();
            (0..n)
                .filter(|&p| (0..3).all(|k| (d[k * n + p] - rgb[k]).abs() < 0.02))
                .count()
        };
        let (red, green) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let bare = dir.join("bare.png");
        draw_lr_plot(&bare, &lrs, &losses, &[]).unwrap();
        let marked = dir.join("marked.png");
        draw_lr_plot(&marked, &lrs, &losses, &[("valley", 1e-3), ("steep", 1e-4)]).unwrap();
        assert_eq!((count(&bare, red), count(&bare, green)), (0, 0));
        assert!(count(&marked, red) > 20 && count(&marked, green) > 20);
        let _ = std::fs::remove_dir_all(dir);
    }
}
