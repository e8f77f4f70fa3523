//! Figures from results: line charts (SVG and PNG) and image contact sheets.
//! All plotters usage lives here, so backend and font choices stay
//! local: text is drawn with ab_glyph from the embedded DejaVu Sans
//! (assets/DejaVuSans.ttf, Bitstream Vera licence), so figures render on a
//! machine without fontconfig or any installed font. Each function draws one
//! figure from data it is given; nothing is recomputed here. Figures are
//! drawn in memory and written through `output` (temporary name, rename).

use crate::camera::Image;
use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn fonts() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(Error::config(
            "assets/DejaVuSans.ttf",
            "the embedded font could not be parsed",
        ))
    }
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Encode {
        path: path.into(),
        message: e.to_string(),
    }
}

/// One curve of a line chart.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// (x, y) points, in data units.
    pub points: Vec<(f64, f64)>,
    /// Dashed reference line (e.g. a predicted rate) instead of a solid curve.
    pub dashed: bool,
    /// Draw markers at the points.
    pub markers: bool,
}

impl Series {
    /// A solid curve with markers.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            dashed: false,
            markers: true,
        }
    }

    /// A dashed reference line without markers.
    pub fn reference(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            dashed: true,
            markers: false,
        }
    }
}

/// Axes of a chart.
#[derive(Clone, Debug)]
pub struct Axes {
    /// Title above the chart.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Writes `stem.svg` and `stem.png`: one line chart. Log axes plot log₁₀ of
/// the values with labels 10^k; non-positive values on a log axis are
/// dropped (they have no place on it).
pub fn line_chart(stem: &Path, axes: &Axes, series: &[Series]) -> Result<()> {
    fonts()?;
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let (w, h) = (900u32, 560u32);
    // Both drawn in memory, then written to a temporary name and renamed
    // (DESIGN "Conventions"), so an interrupted run leaves no half figure.
    let mut text = String::new();
    draw_chart(
        SVGBackend::with_string(&mut text, (w, h)).into_drawing_area(),
        axes,
        series,
    )
    .map_err(|e| plot_err(&svg, e))?;
    crate::output::write_atomic(&svg, text.as_bytes())?;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw_chart(
        BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area(),
        axes,
        series,
    )
    .map_err(|e| plot_err(&png, e))?;
    crate::output::write_png_rgb8(&png, w, h, &rgb)
}

fn draw_chart<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    axes: &Axes,
    series: &[Series],
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let tx = |x: f64| if axes.log_x { x.log10() } else { x };
    let ty = |y: f64| if axes.log_y { y.log10() } else { y };
    let keep = |&(x, y): &(f64, f64)| {
        x.is_finite() && y.is_finite() && (!axes.log_x || x > 0.0) && (!axes.log_y || y > 0.0)
    };
    let data: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .filter(|p| keep(p))
                .map(|&(x, y)| (tx(x), ty(y)))
                .collect()
        })
        .collect();
    let all: Vec<&(f64, f64)> = data.iter().flatten().collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &all {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        if (b - a).abs() < 1e-12 {
            (a - 0.5, b + 0.5)
        } else {
            (a - 0.04 * (b - a), b + 0.04 * (b - a))
        }
    };
    let ((x0, x1), (y0, y1)) = (pad(x0, x1), pad(y0, y1));
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(&axes.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(78)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    let fmt_x = |v: &f64| tick_label(*v, axes.log_x);
    let fmt_y = |v: &f64| tick_label(*v, axes.log_y);
    chart
        .configure_mesh()
        .x_desc(&axes.x_label)
        .y_desc(&axes.y_label)
        .x_label_formatter(&fmt_x)
        .y_label_formatter(&fmt_y)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (k, (s, pts)) in series.iter().zip(&data).enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let style = ShapeStyle::from(&color).stroke_width(2);
        if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))
                .map_err(|e| e.to_string())?
                .label(&s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        } else {
            chart
                .draw_series(LineSeries::new(pts.clone(), style))
                .map_err(|e| e.to_string())?
                .label(&s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        if s.markers {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| e.to_string())?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// A tick label: 10^v on a log axis (as 3.2e-2), else v without trailing zeros.
fn tick_label(v: f64, log: bool) -> String {
    if log {
        format!("{:.1e}", 10f64.powf(v))
    } else if v.abs() >= 1e4 || (v != 0.0 && v.abs() < 1e-3) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A labelled grid of images (rows × columns, all the same size), written
/// as one PNG: the contact sheet of the bounce decomposition. `rows[r]` is
/// (row label, images); `col_labels` head the columns.
pub fn contact_sheet(
    path: &Path,
    col_labels: &[String],
    rows: &[(String, Vec<Image>)],
    exposure: f32,
) -> Result<()> {
    fonts()?;
    let (tw, th) = rows
        .first()
        .and_then(|r| r.1.first())
        .map_or((64, 64), |i| (i.width, i.height));
    let ncols = rows
        .iter()
        .map(|r| r.1.len())
        .max()
        .unwrap_or(0)
        .max(col_labels.len()) as u32;
    let (left, top, gap) = (230u32, 34u32, 4u32);
    let (w, h) = (
        left + ncols * (tw + gap),
        top + rows.len() as u32 * (th + gap),
    );
    let mut buf = vec![255u8; (w * h * 3) as usize];
    for (r, (_, imgs)) in rows.iter().enumerate() {
        for (c, img) in imgs.iter().enumerate() {
            let (ox, oy) = (left + c as u32 * (tw + gap), top + r as u32 * (th + gap));
            for y in 0..img.height.min(th) {
                for x in 0..img.width.min(tw) {
                    let p = img.data[(y * img.width + x) as usize];
                    let o = (((oy + y) * w + ox + x) * 3) as usize;
                    for ch in 0..3 {
                        buf[o + ch] = crate::output::to_srgb8(p[ch], exposure);
                    }
                }
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let font = ("sans-serif", 16).into_font().color(&BLACK);
        for (c, label) in col_labels.iter().enumerate() {
            let x = (left + c as u32 * (tw + gap) + 4) as i32;
            root.draw_text(label, &font, (x, 8))
                .map_err(|e| plot_err(path, e))?;
        }
        for (r, (label, _)) in rows.iter().enumerate() {
            let y = (top + r as u32 * (th + gap) + th / 2 - 8) as i32;
            root.draw_text(label, &font, (6, y))
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    crate::output::write_png_rgb8(path, w, h, &buf)
}
