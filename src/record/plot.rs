//! PNG plots for reports: line charts in stacked panels, a histogram and a bar chart, drawn with plotters into
//! an RGB buffer and written with `image`. Text uses DejaVu Sans (Debian `fonts-dejavu-core`, installed by
//! scripts/setup; `ESFP_FONT` names another TrueType file).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

use super::RecordError;

/// Where the font is looked for when `ESFP_FONT` is not set.
const FONT_CANDIDATES: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// One line of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Name in the panel's legend.
    pub name: String,
    /// Line colour, (red, green, blue).
    pub color: (u8, u8, u8),
    /// The line's (x, y) points, in the axes' units; points with a non-finite coordinate are not drawn.
    pub points: Vec<(f64, f64)>,
}

/// One panel of a stacked line chart: its own y axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Label of the panel's y axis.
    pub y_label: String,
    /// The lines drawn in the panel.
    pub series: Vec<Series>,
}

fn font_path() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ESFP_FONT") {
        return Some(PathBuf::from(path));
    }
    FONT_CANDIDATES
        .iter()
        .map(PathBuf::from)
        .find(|path| path.is_file())
}

/// Registers the font once for the whole process.
pub(super) fn ensure_font() -> Result<(), RecordError> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    let outcome = REGISTERED.get_or_init(|| {
        let path = font_path().ok_or_else(|| {
            format!(
                "no font for the plots: install fonts-dejavu-core (scripts/setup does) or set ESFP_FONT to a .ttf \
                 (looked for {})",
                FONT_CANDIDATES.join(", ")
            )
        })?;
        let bytes = std::fs::read(&path).map_err(|e| format!("cannot read the font {}: {e}", path.display()))?;
        // plotters keeps fonts for the process lifetime; the font is read once.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{} is not a usable TrueType font", path.display()))
    });
    outcome.clone().map_err(|message| RecordError::Plot {
        path: PathBuf::new(),
        message,
    })
}

pub(super) fn plot_error(path: &Path) -> impl Fn(String) -> RecordError + '_ {
    move |message| RecordError::Plot {
        path: path.to_path_buf(),
        message,
    }
}

fn rgb((r, g, b): (u8, u8, u8)) -> RGBColor {
    RGBColor(r, g, b)
}

/// Extent of values with a margin; a flat or empty range still gets some height.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        low = low.min(v);
        high = high.max(v);
    }
    if !low.is_finite() || !high.is_finite() {
        return (0.0, 1.0);
    }
    let span = (high - low).max(1e-9);
    let margin = (span * 0.08).max(if span < 1e-6 { 1.0 } else { 0.0 });
    (low - margin, high + margin)
}

pub(super) fn write_png(buffer: Vec<u8>, size: (u32, u32), path: &Path) -> Result<(), RecordError> {
    let image =
        image::RgbImage::from_raw(size.0, size.1, buffer).ok_or_else(|| RecordError::Plot {
            path: path.to_path_buf(),
            message: "the drawing buffer has the wrong size".to_string(),
        })?;
    image.save(path).map_err(|source| RecordError::Image {
        path: path.to_path_buf(),
        source,
    })
}

/// Stacked panels over a shared x axis (one chart per panel, the x label under the last).
pub fn stacked_lines(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
    size: (u32, u32),
) -> Result<(), RecordError> {
    ensure_font()?;
    let fail = plot_error(path);
    let mut buffer = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        let root = root
            .titled(title, ("sans-serif", 22))
            .map_err(|e| fail(e.to_string()))?;
        let x_range = padded_range(
            panels
                .iter()
                .flat_map(|p| p.series.iter())
                .flat_map(|s| s.points.iter().map(|(x, _)| *x)),
        );
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (index, (panel, area)) in panels.iter().zip(areas.iter()).enumerate() {
            let y_range = padded_range(
                panel
                    .series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|(_, y)| *y)),
            );
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(if index + 1 == panels.len() { 36 } else { 18 })
                .y_label_area_size(64)
                .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
                .map_err(|e| fail(e.to_string()))?;
            let mut mesh = chart.configure_mesh();
            mesh.y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 15))
                .light_line_style(RGBColor(235, 235, 235));
            if index + 1 == panels.len() {
                mesh.x_desc(x_label);
            }
            mesh.draw().map_err(|e| fail(e.to_string()))?;
            for series in &panel.series {
                let color = rgb(series.color);
                chart
                    .draw_series(LineSeries::new(
                        series
                            .points
                            .iter()
                            .copied()
                            .filter(|(x, y)| x.is_finite() && y.is_finite()),
                        color.stroke_width(2),
                    ))
                    .map_err(|e| fail(e.to_string()))?
                    .label(series.name.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 13))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| fail(e.to_string()))?;
        }
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    write_png(buffer, size, path)
}

/// A histogram of `values` in `bins` equal bins from 0 (errors and distances are non-negative).
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    values: &[f64],
    bins: usize,
    size: (u32, u32),
) -> Result<(), RecordError> {
    ensure_font()?;
    let fail = plot_error(path);
    let bins = bins.max(1);
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let high = finite.iter().copied().fold(0.0, f64::max).max(1e-6) * 1.0001;
    let width = high / bins as f64;
    let mut counts = vec![0u32; bins];
    for v in &finite {
        let bin = ((v.max(0.0) / width) as usize).min(bins - 1);
        if let Some(count) = counts.get_mut(bin) {
            *count += 1;
        }
    }
    let top = counts.iter().copied().max().unwrap_or(0).max(1);
    let mut buffer = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..high, 0u32..(top + top / 10 + 1))
            .map_err(|e| fail(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("samples")
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| fail(e.to_string()))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, count)| {
                let x0 = i as f64 * width;
                Rectangle::new(
                    [(x0, 0), (x0 + width, *count)],
                    RGBColor(70, 130, 200).filled(),
                )
            }))
            .map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    write_png(buffer, size, path)
}

/// Vertical bars, one per label (a method comparison).
pub fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    values: &[(String, f64)],
    size: (u32, u32),
) -> Result<(), RecordError> {
    ensure_font()?;
    let fail = plot_error(path);
    let top = values
        .iter()
        .map(|(_, v)| *v)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.12;
    let count = values.len().max(1);
    let mut buffer = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d((0..count).into_segmented(), 0.0..top)
            .map_err(|e| fail(e.to_string()))?;
        chart
            .configure_mesh()
            .y_desc(y_label)
            .x_labels(count)
            .x_label_formatter(&|segment| match segment {
                SegmentValue::CenterOf(i) => {
                    values.get(*i).map(|(n, _)| n.clone()).unwrap_or_default()
                }
                _ => String::new(),
            })
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| fail(e.to_string()))?;
        chart
            .draw_series(
                values
                    .iter()
                    .enumerate()
                    .filter(|(_, (_, v))| v.is_finite())
                    .map(|(i, (_, v))| {
                        Rectangle::new(
                            [
                                (SegmentValue::Exact(i), 0.0),
                                (SegmentValue::Exact(i + 1), *v),
                            ],
                            RGBColor(70, 130, 200).filled(),
                        )
                    }),
            )
            .map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    write_png(buffer, size, path)
}
