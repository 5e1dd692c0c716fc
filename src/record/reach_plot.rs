//! The picture of the mapping in a run report: the firmware's reachable set (two sections through the workspace
//! ellipsoid's centre, drawn from `arm::kinematics`), the image of the performer's whole reach under the
//! `workspace` mapping (the ellipsoid, from the run summary's `workspace_centre_mm` / `workspace_semi_axes_mm`),
//! and the run's mapped wrist and twin tool paths.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Vector3;
use plotters::prelude::*;

use super::RecordError;
use super::plot::{ensure_font, plot_error, write_png};
use super::report::RunSeries;
use crate::arm::kinematics::{EndEffector, Kinematics};

/// File name of the picture inside the report folder.
pub const REACH_PLOT: &str = "reach.png";

/// Grid step at which the reachable set's sections are drawn, mm.
const CELL_MM: f64 = 5.0;
/// Extent of the drawing, robot frame, mm.
const X_RANGE: (f64, f64) = (-20.0, 380.0);
const Y_RANGE: (f64, f64) = (-380.0, 380.0);
const Z_RANGE: (f64, f64) = (-150.0, 250.0);

fn vector(summary: &serde_json::Value, key: &str) -> Option<Vector3<f64>> {
    let values = summary.get(key)?.as_array()?;
    let component = |i: usize| values.get(i).and_then(serde_json::Value::as_f64);
    Some(Vector3::new(component(0)?, component(1)?, component(2)?))
}

/// Writes the picture into `dir` and its section into the report `text`.
pub fn write(
    dir: &Path,
    summary: &serde_json::Value,
    series: &RunSeries,
    text: &mut String,
) -> Result<(), RecordError> {
    let path = dir.join(REACH_PLOT);
    ensure_font()?;
    let fail = plot_error(&path);
    let kinematics = Kinematics::new(EndEffector::Normal);
    let ellipsoid =
        vector(summary, "workspace_centre_mm").zip(vector(summary, "workspace_semi_axes_mm"));
    let centre = ellipsoid.map_or(Vector3::new(200.0, 0.0, 80.0), |(c, _)| c);
    let mapped: Vec<Vector3<f64>> = series
        .ticks
        .iter()
        .filter_map(|t| t.mapped_in_robot_mm)
        .collect();
    let tool: Vec<Vector3<f64>> = series
        .ticks
        .iter()
        .filter_map(|t| t.tool_in_robot_mm)
        .collect();
    let size = (1200_u32, 620_u32);
    let mut buffer = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        let root = root
            .titled(
                "the performer's reach (ellipsoid) inside the arm's reachable set (grey)",
                ("sans-serif", 20),
            )
            .map_err(|e| fail(e.to_string()))?;
        let areas = root.split_evenly((1, 2));
        let views = [
            View {
                caption: format!("top view, section at z = {:.0} mm", centre.z),
                h_range: Y_RANGE,
                v_range: X_RANGE,
                h_axis: 1,
                v_axis: 0,
                project: |p| (p.y, p.x),
            },
            View {
                caption: format!("side view, section at y = {:.0} mm", centre.y),
                h_range: X_RANGE,
                v_range: Z_RANGE,
                h_axis: 0,
                v_axis: 2,
                project: |p| (p.x, p.z),
            },
        ];
        for (view, area) in views.iter().zip(areas.iter()) {
            let View {
                caption,
                h_range,
                v_range,
                h_axis,
                v_axis,
                project,
            } = view;
            let mut chart = ChartBuilder::on(area)
                .caption(caption.as_str(), ("sans-serif", 15))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(50)
                .build_cartesian_2d(h_range.0..h_range.1, v_range.0..v_range.1)
                .map_err(|e| fail(e.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(["x (mm)", "y (mm)", "z (mm)"][*h_axis])
                .y_desc(["x (mm)", "y (mm)", "z (mm)"][*v_axis])
                .label_style(("sans-serif", 12))
                .light_line_style(RGBColor(240, 240, 240))
                .draw()
                .map_err(|e| fail(e.to_string()))?;
            let mut cells = Vec::new();
            let mut h = h_range.0;
            while h < h_range.1 {
                let mut v = v_range.0;
                while v < v_range.1 {
                    let mut point = centre;
                    point[*h_axis] = h + CELL_MM / 2.0;
                    point[*v_axis] = v + CELL_MM / 2.0;
                    if kinematics.is_reachable(&point) {
                        cells.push(Rectangle::new(
                            [(h, v), (h + CELL_MM, v + CELL_MM)],
                            RGBColor(215, 215, 215).filled(),
                        ));
                    }
                    v += CELL_MM;
                }
                h += CELL_MM;
            }
            chart.draw_series(cells).map_err(|e| fail(e.to_string()))?;
            if let Some((c, axes)) = ellipsoid {
                let outline = (0..=180).map(|k| {
                    let angle = std::f64::consts::TAU * f64::from(k) / 180.0;
                    let mut point = c;
                    point[*h_axis] += axes[*h_axis] * angle.cos();
                    point[*v_axis] += axes[*v_axis] * angle.sin();
                    project(&point)
                });
                chart
                    .draw_series(LineSeries::new(
                        outline,
                        RGBColor(220, 50, 50).stroke_width(3),
                    ))
                    .map_err(|e| fail(e.to_string()))?
                    .label("image of the performer's reach")
                    .legend(|(x, y)| {
                        PathElement::new(
                            vec![(x, y), (x + 18, y)],
                            RGBColor(220, 50, 50).stroke_width(3),
                        )
                    });
            }
            chart
                .draw_series(
                    mapped
                        .iter()
                        .map(|p| Circle::new(project(p), 1, RGBColor(240, 150, 40).filled())),
                )
                .map_err(|e| fail(e.to_string()))?
                .label("mapped wrist")
                .legend(|(x, y)| Circle::new((x + 9, y), 3, RGBColor(240, 150, 40).filled()));
            chart
                .draw_series(LineSeries::new(
                    tool.iter().map(project),
                    RGBColor(40, 160, 80).stroke_width(1),
                ))
                .map_err(|e| fail(e.to_string()))?
                .label("twin tool")
                .legend(|(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 18, y)],
                        RGBColor(40, 160, 80).stroke_width(2),
                    )
                });
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 12))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| fail(e.to_string()))?;
        }
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    write_png(buffer, size, &path)?;
    text.push_str("\n## The performer's reach in the arm's workspace\n\n");
    text.push_str(
        "Grey: sections of the firmware's reachable set through the workspace ellipsoid's centre; red: the image of \
         the performer's whole reach under the `workspace` mapping (absent for `affine`); orange: the mapped wrist \
         (projected onto the section's plane); green: the twin's tool.\n\n",
    );
    let _ = writeln!(text, "![reach]({REACH_PLOT})");
    Ok(())
}

/// One panel of the reach picture: a section through the workspace's centre.
struct View {
    /// The panel's title.
    caption: String,
    /// The horizontal and vertical axes' ranges, mm.
    h_range: (f64, f64),
    v_range: (f64, f64),
    /// Which coordinates (0 = x, 1 = y, 2 = z) the axes show.
    h_axis: usize,
    v_axis: usize,
    /// A point, robot frame, mm → the panel's (horizontal, vertical) coordinates.
    project: fn(&Vector3<f64>) -> (f64, f64),
}
