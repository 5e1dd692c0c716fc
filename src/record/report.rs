//! `report.md` and its PNG plots, in a folder next to the recording (`recordings/run.rrd` →
//! `recordings/run.report/`), so that several runs in one folder keep their own reports.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::RecordError;
use super::plot::{self, Panel, Series};

const TARGET_COLOR: (u8, u8, u8) = (220, 50, 50);
const GOAL_COLOR: (u8, u8, u8) = (240, 160, 40);
const TOOL_COLOR: (u8, u8, u8) = (40, 160, 80);

/// The per-tick positions a run report plots, robot frame, mm; collected by the recording's writer thread.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSeries {
    /// Tick times, s, with the performer's wrist mapped into the robot frame (before projection onto the
    /// reachable set), the goal after projection, and the twin's tool.
    pub ticks: Vec<TickPositions>,
    /// Tracking samples: time, s, and error, mm (the run's definition, `pipeline::TrackingSample`).
    pub tracking_error_mm: Vec<(f64, f64)>,
}

/// The positions of one tick, robot frame, mm; each is missing when the tick had none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickPositions {
    /// Pipeline time of the tick since the run started, s.
    pub t_s: f64,
    /// The performer's wrist mapped into the robot frame, before projection onto the reachable set.
    pub mapped_in_robot_mm: Option<Vector3<f64>>,
    /// The goal after projection onto the firmware's reachable set.
    pub goal_in_robot_mm: Option<Vector3<f64>>,
    /// The twin's tool at the start of the tick.
    pub tool_in_robot_mm: Option<Vector3<f64>>,
}

impl RunSeries {
    /// Takes one tick of the run loop.
    pub fn push(&mut self, report: &crate::pipeline::TickReport) {
        self.ticks.push(TickPositions {
            t_s: report.t_s,
            mapped_in_robot_mm: report.retarget.mapped_in_robot_mm,
            goal_in_robot_mm: report.retarget.goal_in_robot_mm,
            tool_in_robot_mm: report.tool_in_robot_mm,
        });
        if let Some(sample) = &report.tracking {
            self.tracking_error_mm.push((sample.t_s, sample.error_mm()));
        }
    }
}

/// The folder the report of `recording` goes in.
pub fn report_dir(recording: &Path) -> PathBuf {
    let stem = recording
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("recording");
    recording.with_file_name(format!("{stem}.report"))
}

/// File names inside the report folder.
pub const REPORT_FILE: &str = "report.md";
/// Plot of the mapped wrist, the goal and the tool over time, per axis.
pub const TRACKING_PLOT: &str = "tracking.png";
/// Histogram of the tracking error.
pub const ERROR_HISTOGRAM: &str = "error_histogram.png";
/// Bar chart of a benchmark comparison's first metric.
pub const METHODS_PLOT: &str = "methods.png";

fn create_dir(dir: &Path) -> Result<(), RecordError> {
    std::fs::create_dir_all(dir).map_err(|source| RecordError::Folder {
        path: dir.to_path_buf(),
        source,
    })
}

fn write_text(path: &Path, text: &str) -> Result<(), RecordError> {
    std::fs::write(path, text).map_err(|source| RecordError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Flattens a JSON summary into `key | value` rows (nested objects as `outer.inner`).
pub fn summary_rows(summary: &serde_json::Value) -> Vec<(String, String)> {
    fn walk(prefix: &str, value: &serde_json::Value, rows: &mut Vec<(String, String)>) {
        match value {
            serde_json::Value::Object(map) => {
                for (key, inner) in map {
                    let name = if prefix.is_empty() {
                        key.clone()
                    } else {
                        format!("{prefix}.{key}")
                    };
                    walk(&name, inner, rows);
                }
            }
            serde_json::Value::Number(n) => {
                let text = match n.as_f64() {
                    Some(f) if n.is_f64() => format!("{f:.3}"),
                    _ => n.to_string(),
                };
                rows.push((prefix.to_string(), text));
            }
            serde_json::Value::Array(items) if items.is_empty() => {
                rows.push((prefix.to_string(), "—".to_string()));
            }
            other => rows.push((prefix.to_string(), other.to_string().replace('|', "\\|"))),
        }
    }
    let mut rows = Vec::new();
    walk("", summary, &mut rows);
    rows
}

/// The markdown table of a summary.
pub fn summary_markdown(summary: &serde_json::Value) -> String {
    let mut text = String::from("| quantity | value |\n| --- | --- |\n");
    for (key, value) in summary_rows(summary) {
        let _ = writeln!(text, "| `{key}` | {value} |");
    }
    text
}

fn axis_series(
    name: &str,
    color: (u8, u8, u8),
    points: impl Iterator<Item = (f64, f64)>,
) -> Series {
    Series {
        name: name.to_string(),
        color,
        points: points.collect(),
    }
}

/// Writes `report.md`, the per-axis tracking plot and the error histogram for a run; returns the report's path.
pub fn write_run_report(
    recording: &Path,
    title: &str,
    summary: &serde_json::Value,
    series: &RunSeries,
) -> Result<PathBuf, RecordError> {
    let dir = report_dir(recording);
    create_dir(&dir)?;
    let axes = ["x", "y", "z"];
    let panels: Vec<Panel> = axes
        .iter()
        .enumerate()
        .map(|(axis, name)| {
            let pick = |select: fn(&TickPositions) -> Option<Vector3<f64>>| {
                let ticks = &series.ticks;
                ticks
                    .iter()
                    .filter_map(move |t| select(t).and_then(|v| v.get(axis).map(|c| (t.t_s, *c))))
            };
            Panel {
                y_label: format!("{name} (mm)"),
                series: vec![
                    axis_series(
                        "human wrist, mapped",
                        TARGET_COLOR,
                        pick(|t| t.mapped_in_robot_mm),
                    ),
                    axis_series("goal (reachable)", GOAL_COLOR, pick(|t| t.goal_in_robot_mm)),
                    axis_series("twin tool", TOOL_COLOR, pick(|t| t.tool_in_robot_mm)),
                ],
            }
        })
        .collect();
    plot::stacked_lines(
        &dir.join(TRACKING_PLOT),
        &format!("{title}: human target vs effector, robot frame"),
        "time (s)",
        &panels,
        (1100, 820),
    )?;
    let errors: Vec<f64> = series.tracking_error_mm.iter().map(|(_, e)| *e).collect();
    plot::histogram(
        &dir.join(ERROR_HISTOGRAM),
        &format!(
            "{title}: tracking error distribution ({} samples)",
            errors.len()
        ),
        "tool to last move target (mm)",
        &errors,
        30,
        (900, 500),
    )?;

    let mut text = format!("# {title}\n\n");
    let _ = writeln!(
        text,
        "Recording: `{}` (open with `rerun {}`).\n",
        recording
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("?"),
        recording.display()
    );
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    if let (Some(max), false) = (sorted.last(), sorted.is_empty()) {
        let mean = sorted.iter().sum::<f64>() / sorted.len() as f64;
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        let _ = writeln!(
            text,
            "Tracking error over {} samples: mean {mean:.2} mm, median {median:.2} mm, max {max:.2} mm.\n",
            sorted.len()
        );
    }
    text.push_str("## Summary\n\n");
    text.push_str(&summary_markdown(summary));
    text.push_str("\n## Human target vs effector\n\n");
    text.push_str(
        "The performer's wrist mapped into the robot frame, the goal after projection onto the firmware's \
         reachable set, and the twin's tool point, per axis.\n\n",
    );
    let _ = writeln!(text, "![tracking]({TRACKING_PLOT})\n");
    text.push_str("## Tracking error\n\n");
    let _ = writeln!(text, "![error distribution]({ERROR_HISTOGRAM})");
    super::reach_plot::write(&dir, summary, series, &mut text)?;
    let path = dir.join(REPORT_FILE);
    write_text(&path, &text)?;
    Ok(path)
}

/// One method of a benchmark comparison and its numbers (name → value, the first one plotted).
#[derive(Debug, Clone, PartialEq)]
pub struct MethodRow {
    /// Name of the method.
    pub method: String,
    /// The method's numbers as (metric name, value), in table order.
    pub metrics: Vec<(String, f64)>,
}

/// Writes `report.md` with the method table and a bar chart of the first metric into `dir`.
pub fn write_comparison_report(
    dir: &Path,
    title: &str,
    rows: &[MethodRow],
) -> Result<PathBuf, RecordError> {
    create_dir(dir)?;
    let first_metric = rows
        .first()
        .and_then(|r| r.metrics.first())
        .map(|(name, _)| name.clone())
        .unwrap_or_default();
    let values: Vec<(String, f64)> = rows
        .iter()
        .map(|r| {
            (
                r.method.clone(),
                r.metrics.first().map(|(_, v)| *v).unwrap_or(f64::NAN),
            )
        })
        .collect();
    plot::bars(
        &dir.join(METHODS_PLOT),
        &format!("{title}: {first_metric}"),
        &first_metric,
        &values,
        (1000, 520),
    )?;
    let mut text = format!("# {title}\n\n");
    let names: Vec<&str> = rows
        .first()
        .map(|r| r.metrics.iter().map(|(n, _)| n.as_str()).collect())
        .unwrap_or_default();
    let _ = writeln!(text, "| method | {} |", names.join(" | "));
    let _ = writeln!(text, "| --- |{}", " ---: |".repeat(names.len()));
    for row in rows {
        let cells: Vec<String> = row.metrics.iter().map(|(_, v)| format!("{v:.3}")).collect();
        let _ = writeln!(text, "| {} | {} |", row.method, cells.join(" | "));
    }
    let _ = writeln!(text, "\n![method comparison]({METHODS_PLOT})");
    let path = dir.join(REPORT_FILE);
    write_text(&path, &text)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_folder_sits_next_to_the_recording() {
        assert_eq!(
            report_dir(Path::new("recordings/walk.rrd")),
            PathBuf::from("recordings/walk.report")
        );
    }

    fn font_present() -> bool {
        let present = std::env::var_os("ESFP_FONT").is_some()
            || Path::new("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf").is_file();
        if !present {
            crate::test_support::skip(
                "no DejaVu Sans (apt install fonts-dejavu-core, or scripts/setup)",
            );
        }
        present
    }

    fn inked_pixels(path: &Path) -> usize {
        let image = image::open(path).unwrap().to_rgb8();
        image
            .pixels()
            .filter(|p| p.0.iter().any(|c| *c < 200))
            .count()
    }

    #[test]
    fn a_run_report_has_its_table_and_plots() {
        if !font_present() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let recording = dir.path().join("wave.rrd");
        let ticks = (0..240)
            .map(|k| {
                let t = k as f64 / 60.0;
                let mapped = Vector3::new(200.0 + 40.0 * t.sin(), 30.0 * t.cos(), 150.0 + 10.0 * t);
                TickPositions {
                    t_s: t,
                    mapped_in_robot_mm: Some(mapped),
                    goal_in_robot_mm: Some(mapped.map(|c| c.min(220.0))),
                    tool_in_robot_mm: (k > 0).then(|| mapped - Vector3::new(2.0, 1.0, 0.5)),
                }
            })
            .collect();
        let series = RunSeries {
            ticks,
            tracking_error_mm: (0..200)
                .map(|k| (k as f64 / 60.0, (k % 17) as f64 * 0.3))
                .collect(),
        };
        let summary = serde_json::json!({"ticks": 240, "tracking_error_mm_mean": 2.4});
        let path = write_run_report(&recording, "wave", &summary, &series).unwrap();
        assert_eq!(path, dir.path().join("wave.report").join(REPORT_FILE));
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.contains("| `ticks` | 240 |") && text.contains("200 samples"),
            "{text}"
        );
        let report = dir.path().join("wave.report");
        assert!(inked_pixels(&report.join(TRACKING_PLOT)) > 5_000);
        assert!(inked_pixels(&report.join(ERROR_HISTOGRAM)) > 5_000);
    }

    #[test]
    fn a_comparison_report_lists_every_method() {
        if !font_present() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let rows = vec![
            MethodRow {
                method: "noisy".into(),
                metrics: vec![("MPJPE (mm)".into(), 41.0), ("ms/frame".into(), 0.0)],
            },
            MethodRow {
                method: "kalman-rts".into(),
                metrics: vec![("MPJPE (mm)".into(), 22.5), ("ms/frame".into(), 0.04)],
            },
        ];
        let path = write_comparison_report(dir.path(), "eval", &rows).unwrap();
        let text = std::fs::read_to_string(path).unwrap();
        assert!(text.contains("| kalman-rts | 22.500 | 0.040 |"), "{text}");
        assert!(inked_pixels(&dir.path().join(METHODS_PLOT)) > 2_000);
    }

    #[test]
    fn summaries_flatten_into_rows() {
        let summary =
            serde_json::json!({"frames": 10, "stop": {"quick_stop_sent": true}, "fps": 29.97});
        let rows = summary_rows(&summary);
        assert!(rows.contains(&("frames".to_string(), "10".to_string())));
        assert!(rows.contains(&("stop.quick_stop_sent".to_string(), "true".to_string())));
        assert!(rows.contains(&("fps".to_string(), "29.970".to_string())));
    }
}
