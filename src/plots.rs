//! The paper's figures: the ground track of vehicle, load and reference (Figs. 2a/3a) and
//! x(t) (Figs. 2b/3b), written as SVG and PNG with plotters. The PNG text uses the DejaVu
//! Sans font shipped in `assets/`, so no system font is needed.

use crate::metrics::Tick;
use crate::model::idx;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// One line of a plot.
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        // The font is compiled in; a failure here would be a build defect, not user input.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// A plot failed to render or write.
#[derive(Debug, thiserror::Error)]
#[error("cannot write figure {path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

fn bounds(series: &[Series], equal: bool) -> ((f64, f64), (f64, f64)) {
    let mut xr = (f64::INFINITY, f64::NEG_INFINITY);
    let mut yr = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                xr = (xr.0.min(x), xr.1.max(x));
                yr = (yr.0.min(y), yr.1.max(y));
            }
        }
    }
    if !xr.0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |r: (f64, f64)| {
        let w = (r.1 - r.0).max(1e-3);
        (r.0 - 0.05 * w, r.1 + 0.05 * w)
    };
    let (mut xr, mut yr) = (pad(xr), pad(yr));
    if equal {
        let w = (xr.1 - xr.0).max(yr.1 - yr.0);
        let cx = 0.5 * (xr.0 + xr.1);
        let cy = 0.5 * (yr.0 + yr.1);
        xr = (cx - w / 2.0, cx + w / 2.0);
        yr = (cy - w / 2.0, cy + w / 2.0);
    }
    (xr, yr)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    equal: bool,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let ((x0, x1), (y0, y1)) = bounds(series, equal);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for s in series {
        let c = s.color;
        chart
            .draw_series(LineSeries::new(
                s.points
                    .iter()
                    .cloned()
                    .filter(|p| p.0.is_finite() && p.1.is_finite()),
                c.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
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

/// Write `<base>.svg` and `<base>.png`; returns both paths.
pub fn line_plot(
    base: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    equal_aspect: bool,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let size = if equal_aspect { (720, 720) } else { (960, 540) };
    let svg = base.with_extension("svg");
    let png = base.with_extension("png");
    let err = |p: &Path, m: String| PlotError {
        path: p.display().to_string(),
        message: m,
    };
    draw(
        SVGBackend::new(&svg, size).into_drawing_area(),
        title,
        xlabel,
        ylabel,
        series,
        equal_aspect,
    )
    .map_err(|m| err(&svg, m))?;
    draw(
        BitMapBackend::new(&png, size).into_drawing_area(),
        title,
        xlabel,
        ylabel,
        series,
        equal_aspect,
    )
    .map_err(|m| err(&png, m))?;
    Ok(vec![svg, png])
}

pub const REF_COLOR: RGBColor = RGBColor(40, 40, 40);
pub const VEHICLE_COLOR: RGBColor = RGBColor(31, 119, 180);
pub const LOAD_COLOR: RGBColor = RGBColor(214, 39, 40);

/// The ground track (Figs. 2a/3a): y over x, NED [m], for vehicle, load and reference.
pub fn ground_track(dir: &Path, ticks: &[Tick], title: &str) -> Result<Vec<PathBuf>, PlotError> {
    let s = vec![
        Series {
            label: "reference".into(),
            color: REF_COLOR,
            points: ticks
                .iter()
                .map(|k| (k.x_ref[idx::X], k.x_ref[idx::Y]))
                .collect(),
        },
        Series {
            label: "vehicle".into(),
            color: VEHICLE_COLOR,
            points: ticks.iter().map(|k| (k.x[idx::X], k.x[idx::Y])).collect(),
        },
        Series {
            label: "load".into(),
            color: LOAD_COLOR,
            points: ticks.iter().map(|k| (k.x[idx::XL], k.x[idx::YL])).collect(),
        },
    ];
    line_plot(
        &dir.join("ground_track"),
        &format!("Ground track: {title}"),
        "x (north) [m]",
        "y (east) [m]",
        &s,
        true,
    )
}

/// x(t) (Figs. 2b/3b) for vehicle, load and reference [m].
pub fn x_of_t(dir: &Path, ticks: &[Tick], title: &str) -> Result<Vec<PathBuf>, PlotError> {
    let s = vec![
        Series {
            label: "reference x*".into(),
            color: REF_COLOR,
            points: ticks.iter().map(|k| (k.t, k.x_ref[idx::X])).collect(),
        },
        Series {
            label: "vehicle x".into(),
            color: VEHICLE_COLOR,
            points: ticks.iter().map(|k| (k.t, k.x[idx::X])).collect(),
        },
        Series {
            label: "load x_L".into(),
            color: LOAD_COLOR,
            points: ticks.iter().map(|k| (k.t, k.x[idx::XL])).collect(),
        },
    ];
    line_plot(
        &dir.join("x_of_t"),
        &format!("x(t): {title}"),
        "t [s]",
        "x (north) [m]",
        &s,
        false,
    )
}
