//! Joint files: per-frame SMPL-24 joints in the camera frame, as JSON or CSV (schema: docs/joints-file.md).
//!
//! `esfp estimate` writes them with [`JointsWriter`] (streaming, one frame at a time), `esfp run --joints` reads them
//! back with [`read`]. The format follows the file extension: `.json` or `.csv`.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::{EstimateError, EstimatedFrame, Estimator, EstimatorStats, PoseEstimate};
use crate::skeleton::{JOINT_COUNT, JOINT_NAMES, Pose};

/// The `format` tag of a JSON joint file.
pub const FORMAT_TAG: &str = "esfp-joints";
/// The schema version this code writes and reads.
pub const VERSION: u32 = 1;

/// Errors that name the file and the line or field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum JointsFileError {
    /// The file could not be opened, read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The joint file.
        path: PathBuf,
        /// What the operating system said.
        message: String,
    },
    /// A `.json` file that is not valid JSON or does not have the schema's shape.
    #[error("{}: line {line}, column {column}: {message}", path.display())]
    Json {
        /// The joint file.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// 1-based column of the problem.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A `.csv` row whose field is missing or not a number.
    #[error("{}: line {line}, field `{field}`: {message}", path.display())]
    Csv {
        /// The joint file.
        path: PathBuf,
        /// 1-based line of the row.
        line: usize,
        /// The column's header name.
        field: String,
        /// What is wrong with the value.
        message: String,
    },
    /// Parsed, but a value breaks the schema (version, joint count, non-finite coordinate, frame order).
    #[error("{}: field `{field}`: {message}", path.display())]
    Schema {
        /// The joint file.
        path: PathBuf,
        /// The schema field, e.g. `frames[3].joints`.
        field: String,
        /// What the schema expects instead.
        message: String,
    },
    /// The extension is neither `.json` nor `.csv`.
    #[error("{}: unknown joint-file format (use a .json or .csv extension)", path.display())]
    UnknownFormat {
        /// The file as given.
        path: PathBuf,
    },
}

/// File-level facts stored with the frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointsMeta {
    /// Nominal frame rate of the source, when known.
    pub fps: Option<f64>,
    /// Where the joints came from (file name, camera, backend).
    pub source: Option<String>,
}

/// A whole joint file in memory.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointsFile {
    /// The file-level facts (frame rate, source).
    pub meta: JointsMeta,
    /// Every frame in file order, including the ones without a person.
    pub frames: Vec<EstimatedFrame>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Json,
    Csv,
}

fn format_of(path: &Path) -> Result<Format, JointsFileError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("json") => Ok(Format::Json),
        Some("csv") => Ok(Format::Csv),
        _ => Err(JointsFileError::UnknownFormat {
            path: path.to_path_buf(),
        }),
    }
}

fn io_error(path: &Path, error: impl std::fmt::Display) -> JointsFileError {
    JointsFileError::Io {
        path: path.to_path_buf(),
        message: error.to_string(),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// JSON shapes

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonFrame {
    index: u64,
    time_s: f64,
    /// `null`: no person in this frame.
    joints: Option<[[f64; 3]; JOINT_COUNT]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    visibility: Option<[f64; JOINT_COUNT]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    score: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    image_px: Option<[[f64; 2]; JOINT_COUNT]>,
    /// Per joint the upper triangle of its covariance, m²: [xx, yy, zz, xy, xz, yz].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    covariance_m2: Option<[[f64; 6]; JOINT_COUNT]>,
}

/// A symmetric 3×3 covariance as the six numbers a JSON frame stores: [xx, yy, zz, xy, xz, yz].
fn upper_triangle(c: &Matrix3<f64>) -> [f64; 6] {
    [
        c[(0, 0)],
        c[(1, 1)],
        c[(2, 2)],
        c[(0, 1)],
        c[(0, 2)],
        c[(1, 2)],
    ]
}

fn from_upper_triangle(t: &[f64; 6]) -> Matrix3<f64> {
    Matrix3::new(t[0], t[3], t[4], t[3], t[1], t[5], t[4], t[5], t[2])
}

#[derive(Deserialize)]
struct JsonFile {
    format: String,
    version: u32,
    frame: String,
    units: String,
    joint_names: Vec<String>,
    #[serde(default)]
    fps: Option<f64>,
    #[serde(default)]
    source: Option<String>,
    frames: Vec<JsonFrame>,
}

/// `value` rounded to `decimals` decimal places (dividing by an exact power of ten keeps the printed form short).
fn round_to(value: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (value * scale).round() / scale
}

fn json_frame(frame: &EstimatedFrame) -> JsonFrame {
    let (joints, visibility, score, image_px, covariance_m2) = match &frame.pose {
        Some(pose) => (
            Some(pose.joints_in_camera.map(|j| {
                // 0.01 mm keeps files small without touching any downstream precision.
                [round_to(j.x, 5), round_to(j.y, 5), round_to(j.z, 5)]
            })),
            Some(pose.visibility.map(|v| round_to(v, 4))),
            Some(round_to(pose.score, 4)),
            pose.joints_in_image_px
                .map(|px| px.map(|p| [round_to(p[0], 3), round_to(p[1], 3)])),
            // 1e-10 m² is (10 µm)², far below any covariance a smoother reports.
            pose.covariance_in_camera_m2
                .as_ref()
                .map(|c| c.map(|c| upper_triangle(&c).map(|v| round_to(v, 10)))),
        ),
        None => (None, None, None, None, None),
    };
    JsonFrame {
        index: frame.index,
        time_s: frame.time_s,
        joints,
        visibility,
        score,
        image_px,
        covariance_m2,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Writing

/// Writes a joint file frame by frame (a long video never has to sit in memory).
pub struct JointsWriter {
    path: PathBuf,
    /// Frames go to `<path>.partial` until `finish` renames it, so a run that stops half-way never leaves a
    /// file that looks complete.
    partial_path: PathBuf,
    format: Format,
    out: BufWriter<File>,
    frames_written: u64,
    finished: bool,
}

/// `<path>.partial`, beside the final file (a rename within one directory is atomic).
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

impl Drop for JointsWriter {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_file(&self.partial_path);
        }
    }
}

impl JointsWriter {
    /// Creates `path` (format from the extension) and writes the header.
    pub fn create(path: impl AsRef<Path>, meta: &JointsMeta) -> Result<Self, JointsFileError> {
        let path = path.as_ref().to_path_buf();
        let format = format_of(&path)?;
        let partial_path = partial_path(&path);
        let file = File::create(&partial_path).map_err(|e| io_error(&path, e))?;
        let mut writer = Self {
            path,
            partial_path,
            format,
            out: BufWriter::new(file),
            frames_written: 0,
            finished: false,
        };
        writer.header(meta)?;
        Ok(writer)
    }

    fn header(&mut self, meta: &JointsMeta) -> Result<(), JointsFileError> {
        let result = match self.format {
            Format::Json => {
                let names = serde_json::to_string(&JOINT_NAMES).unwrap_or_default();
                let fps = meta
                    .fps
                    .filter(|f| f.is_finite())
                    .map_or("null".to_string(), |f| f.to_string());
                let source = serde_json::to_string(&meta.source).unwrap_or_else(|_| "null".into());
                write!(
                    self.out,
                    "{{\"format\":\"{FORMAT_TAG}\",\"version\":{VERSION},\"frame\":\"camera\",\"units\":\"m\",\
                     \"fps\":{fps},\"source\":{source},\"joint_names\":{names},\"frames\":["
                )
            }
            Format::Csv => {
                let mut header = String::from("index,time_s,score");
                for name in JOINT_NAMES {
                    header.push_str(&format!(",{name}_x,{name}_y,{name}_z,{name}_visibility"));
                }
                writeln!(
                    self.out,
                    "# {FORMAT_TAG} v{VERSION}; camera frame (x right, y down, z forward), metres"
                )
                .and_then(|()| {
                    if let Some(fps) = meta.fps.filter(|f| f.is_finite()) {
                        writeln!(self.out, "# fps {fps}")?;
                    }
                    if let Some(source) = &meta.source {
                        writeln!(self.out, "# source {}", source.replace('\n', " "))?;
                    }
                    writeln!(self.out, "{header}")
                })
            }
        };
        result.map_err(|e| io_error(&self.path, e))
    }

    /// Appends one frame.
    pub fn write_frame(&mut self, frame: &EstimatedFrame) -> Result<(), JointsFileError> {
        let result = match self.format {
            Format::Json => {
                let text = serde_json::to_string(&json_frame(frame))
                    .map_err(|e| io_error(&self.path, e))?;
                let separator = if self.frames_written == 0 {
                    "\n"
                } else {
                    ",\n"
                };
                write!(self.out, "{separator}{text}")
            }
            Format::Csv => {
                let mut line = format!("{},{}", frame.index, frame.time_s);
                match &frame.pose {
                    Some(pose) => {
                        line.push_str(&format!(",{}", round_to(pose.score, 4)));
                        for (j, v) in pose.joints_in_camera.iter().zip(pose.visibility) {
                            line.push_str(&format!(
                                ",{},{},{},{}",
                                round_to(j.x, 5),
                                round_to(j.y, 5),
                                round_to(j.z, 5),
                                round_to(v, 4)
                            ));
                        }
                    }
                    None => line.push_str(&",".repeat(1 + 4 * JOINT_COUNT)),
                }
                writeln!(self.out, "{line}")
            }
        };
        self.frames_written += 1;
        result.map_err(|e| io_error(&self.path, e))
    }

    /// Closes the document and flushes it to disk.
    pub fn finish(mut self) -> Result<(), JointsFileError> {
        if self.format == Format::Json {
            writeln!(self.out, "\n]}}").map_err(|e| io_error(&self.path, e))?;
        }
        self.out.flush().map_err(|e| io_error(&self.path, e))?;
        std::fs::rename(&self.partial_path, &self.path).map_err(|e| io_error(&self.path, e))?;
        self.finished = true;
        Ok(())
    }
}

/// Writes a whole joint file (format from the extension).
pub fn write(path: impl AsRef<Path>, file: &JointsFile) -> Result<(), JointsFileError> {
    let mut writer = JointsWriter::create(path, &file.meta)?;
    for frame in &file.frames {
        writer.write_frame(frame)?;
    }
    writer.finish()
}

// ---------------------------------------------------------------------------------------------------------------
// Reading

/// Reads a joint file (format from the extension).
pub fn read(path: impl AsRef<Path>) -> Result<JointsFile, JointsFileError> {
    let path = path.as_ref();
    let format = format_of(path)?;
    let file = File::open(path).map_err(|e| io_error(path, e))?;
    match format {
        Format::Json => read_json(path, BufReader::new(file)),
        Format::Csv => read_csv(path, BufReader::new(file)),
    }
}

/// Parses joint-file bytes already in memory (format from the extension of `path`, which only names the source
/// in errors); the fuzzer drives this.
pub fn parse_bytes(path: &Path, bytes: &[u8]) -> Result<JointsFile, JointsFileError> {
    match format_of(path)? {
        Format::Json => read_json(path, bytes),
        Format::Csv => read_csv(path, bytes),
    }
}

fn schema(path: &Path, field: impl Into<String>, message: impl Into<String>) -> JointsFileError {
    JointsFileError::Schema {
        path: path.to_path_buf(),
        field: field.into(),
        message: message.into(),
    }
}

fn check_joints(path: &Path, field: &str, joints: &Pose) -> Result<(), JointsFileError> {
    if let Some(j) = joints.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(schema(path, format!("{field}[{j}]"), "not a finite number"));
    }
    Ok(())
}

fn check_visibility(
    path: &Path,
    field: &str,
    visibility: &[f64; JOINT_COUNT],
) -> Result<(), JointsFileError> {
    if let Some(j) = visibility.iter().position(|v| !(0.0..=1.0).contains(v)) {
        return Err(schema(
            path,
            format!("{field}[{j}]"),
            "visibility must lie in [0, 1]",
        ));
    }
    Ok(())
}

/// The covariances of one frame, each checked to be one: finite, symmetric by construction, positive semi-definite
/// within the file's rounding (10 decimals move an eigenvalue by at most 1.5e-10 m², so 1e-9 m² is allowed).
fn check_covariance(
    path: &Path,
    field: &str,
    triangles: &[[f64; 6]; JOINT_COUNT],
) -> Result<[Matrix3<f64>; JOINT_COUNT], JointsFileError> {
    let mut covariances = [Matrix3::zeros(); JOINT_COUNT];
    for (j, t) in triangles.iter().enumerate() {
        if !t.iter().all(|v| v.is_finite()) {
            return Err(schema(path, format!("{field}[{j}]"), "not a finite number"));
        }
        let c = from_upper_triangle(t);
        let smallest = c.symmetric_eigenvalues().min();
        if smallest < -1e-9 {
            return Err(schema(
                path,
                format!("{field}[{j}]"),
                "not a covariance (negative variance along some direction)",
            ));
        }
        covariances[j] = c;
    }
    Ok(covariances)
}

fn read_json(path: &Path, reader: impl std::io::Read) -> Result<JointsFile, JointsFileError> {
    let parsed: JsonFile = serde_json::from_reader(reader).map_err(|e| {
        // serde's message ends with the location, which the error already states on its own.
        let full = e.to_string();
        let location = format!(" at line {} column {}", e.line(), e.column());
        JointsFileError::Json {
            path: path.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message: full.strip_suffix(&location).unwrap_or(&full).to_string(),
        }
    })?;
    if parsed.format != FORMAT_TAG {
        return Err(schema(
            path,
            "format",
            format!("is {:?}, expected {FORMAT_TAG:?}", parsed.format),
        ));
    }
    if parsed.version != VERSION {
        return Err(schema(
            path,
            "version",
            format!("is {}, this esfp reads version {VERSION}", parsed.version),
        ));
    }
    if parsed.frame != "camera" {
        return Err(schema(
            path,
            "frame",
            format!("is {:?}, expected \"camera\"", parsed.frame),
        ));
    }
    if parsed.units != "m" {
        return Err(schema(
            path,
            "units",
            format!("is {:?}, expected \"m\"", parsed.units),
        ));
    }
    if parsed.joint_names != JOINT_NAMES {
        return Err(schema(
            path,
            "joint_names",
            "must be the 24 SMPL joint names in SMPL order",
        ));
    }
    let mut frames = Vec::with_capacity(parsed.frames.len());
    for (n, raw) in parsed.frames.into_iter().enumerate() {
        let field = format!("frames[{n}]");
        if !raw.time_s.is_finite() {
            return Err(schema(
                path,
                format!("{field}.time_s"),
                "not a finite number",
            ));
        }
        let pose = match raw.joints {
            None => None,
            Some(joints) => {
                let joints_in_camera: Pose = joints.map(Vector3::from);
                check_joints(path, &format!("{field}.joints"), &joints_in_camera)?;
                let visibility = raw.visibility.unwrap_or([1.0; JOINT_COUNT]);
                check_visibility(path, &format!("{field}.visibility"), &visibility)?;
                let covariance_in_camera_m2 = match &raw.covariance_m2 {
                    Some(triangles) => Some(Box::new(check_covariance(
                        path,
                        &format!("{field}.covariance_m2"),
                        triangles,
                    )?)),
                    None => None,
                };
                Some(PoseEstimate {
                    joints_in_camera,
                    visibility,
                    joints_in_image_px: raw.image_px,
                    covariance_in_camera_m2,
                    score: raw.score.unwrap_or(1.0),
                })
            }
        };
        frames.push(EstimatedFrame {
            index: raw.index,
            time_s: raw.time_s,
            pose,
        });
    }
    Ok(JointsFile {
        meta: JointsMeta {
            fps: parsed.fps,
            source: parsed.source,
        },
        frames,
    })
}

fn read_csv(path: &Path, reader: impl BufRead) -> Result<JointsFile, JointsFileError> {
    let mut meta = JointsMeta::default();
    let mut frames = Vec::new();
    let mut header: Option<Vec<String>> = None;
    for (n, line) in reader.lines().enumerate() {
        let line_number = n + 1;
        let line = line.map_err(|e| io_error(path, format!("line {line_number}: {e}")))?;
        let line = line.trim_end_matches('\r');
        let csv_error = |field: &str, message: String| JointsFileError::Csv {
            path: path.to_path_buf(),
            line: line_number,
            field: field.to_string(),
            message,
        };
        if let Some(comment) = line.strip_prefix('#') {
            if let Some(fps) = comment.trim().strip_prefix("fps ") {
                meta.fps = Some(
                    fps.trim()
                        .parse()
                        .map_err(|_| csv_error("fps", format!("{fps:?} is not a number")))?,
                );
            } else if let Some(source) = comment.trim().strip_prefix("source ") {
                meta.source = Some(source.to_string());
            }
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let Some(columns) = &header else {
            let expected = 3 + 4 * JOINT_COUNT;
            if cells.len() != expected || cells[0] != "index" || cells[1] != "time_s" {
                return Err(csv_error(
                    "header",
                    format!(
                        "expected `index,time_s,score,pelvis_x,...` with {expected} columns, found {} columns",
                        cells.len()
                    ),
                ));
            }
            for (j, name) in JOINT_NAMES.iter().enumerate() {
                for (k, suffix) in ["x", "y", "z", "visibility"].iter().enumerate() {
                    let want = format!("{name}_{suffix}");
                    if cells[3 + 4 * j + k] != want {
                        return Err(csv_error(
                            "header",
                            format!(
                                "column {} is `{}`, expected `{want}`",
                                4 + 4 * j + k,
                                cells[3 + 4 * j + k]
                            ),
                        ));
                    }
                }
            }
            header = Some(cells.iter().map(|c| c.to_string()).collect());
            continue;
        };
        if cells.len() != columns.len() {
            return Err(csv_error(
                "row",
                format!("{} cells, the header has {}", cells.len(), columns.len()),
            ));
        }
        let number = |k: usize| -> Result<f64, JointsFileError> {
            cells[k]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    csv_error(
                        &columns[k],
                        format!("{:?} is not a finite number", cells[k]),
                    )
                })
        };
        let index = cells[0]
            .parse::<u64>()
            .map_err(|_| csv_error("index", format!("{:?} is not a frame index", cells[0])))?;
        let time_s = number(1)?;
        let pose = if cells[2..].iter().all(|c| c.is_empty()) {
            None
        } else {
            let score = number(2)?;
            let mut joints_in_camera: Pose = [Vector3::zeros(); JOINT_COUNT];
            let mut visibility = [0.0; JOINT_COUNT];
            for j in 0..JOINT_COUNT {
                let base = 3 + 4 * j;
                joints_in_camera[j] =
                    Vector3::new(number(base)?, number(base + 1)?, number(base + 2)?);
                visibility[j] = number(base + 3)?;
                if !(0.0..=1.0).contains(&visibility[j]) {
                    return Err(csv_error(
                        &columns[base + 3],
                        "visibility must lie in [0, 1]".into(),
                    ));
                }
            }
            Some(PoseEstimate {
                joints_in_camera,
                visibility,
                joints_in_image_px: None,
                covariance_in_camera_m2: None,
                score,
            })
        };
        frames.push(EstimatedFrame {
            index,
            time_s,
            pose,
        });
    }
    if header.is_none() {
        return Err(schema(path, "header", "the file has no header row"));
    }
    Ok(JointsFile { meta, frames })
}

// ---------------------------------------------------------------------------------------------------------------
// As an estimator backend

/// Replays a joint file as an [`Estimator`].
pub struct JointsFileEstimator {
    fps: Option<f64>,
    total: u64,
    frames: std::vec::IntoIter<EstimatedFrame>,
    stats: EstimatorStats,
}

impl JointsFileEstimator {
    /// Reads the whole joint file; the frames are then replayed one per call, as if estimated.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, JointsFileError> {
        let file = read(path)?;
        Ok(Self {
            fps: file.meta.fps,
            total: file.frames.len() as u64,
            frames: file.frames.into_iter(),
            stats: EstimatorStats::default(),
        })
    }
}

impl Estimator for JointsFileEstimator {
    fn next_estimate(&mut self) -> Result<Option<EstimatedFrame>, EstimateError> {
        let next = self.frames.next();
        if let Some(frame) = &next {
            self.stats.frames += 1;
            self.stats.frames_with_pose += u64::from(frame.pose.is_some());
        }
        Ok(next)
    }

    fn stats(&self) -> EstimatorStats {
        self.stats
    }

    fn frame_count_hint(&self) -> Option<u64> {
        Some(self.total)
    }

    fn fps_hint(&self) -> Option<f64> {
        self.fps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> JointsFile {
        let pose = PoseEstimate {
            joints_in_camera: std::array::from_fn(|j| {
                Vector3::new(j as f64 * 0.01, -0.5 + j as f64 * 0.02, 3.0)
            }),
            visibility: std::array::from_fn(|j| j as f64 / 24.0),
            joints_in_image_px: Some(std::array::from_fn(|j| [j as f64, 2.0 * j as f64])),
            covariance_in_camera_m2: None,
            score: 0.97,
        };
        JointsFile {
            meta: JointsMeta {
                fps: Some(25.0),
                source: Some("clip.mp4".into()),
            },
            frames: vec![
                EstimatedFrame {
                    index: 0,
                    time_s: 0.0,
                    pose: Some(pose.clone()),
                },
                EstimatedFrame {
                    index: 1,
                    time_s: 0.04,
                    pose: None,
                },
                EstimatedFrame {
                    index: 2,
                    time_s: 0.08,
                    pose: Some(pose),
                },
            ],
        }
    }

    #[test]
    fn json_and_csv_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let original = sample();
        for name in ["j.json", "j.csv"] {
            let path = dir.path().join(name);
            write(&path, &original).unwrap();
            let back = read(&path).unwrap();
            assert_eq!(back.meta, original.meta, "{name}");
            assert_eq!(back.frames.len(), 3);
            assert!(
                back.frames[1].pose.is_none(),
                "{name}: no-pose frame stays explicit"
            );
            let (a, b) = (
                original.frames[2].pose.as_ref().unwrap(),
                back.frames[2].pose.as_ref().unwrap(),
            );
            for j in 0..JOINT_COUNT {
                assert!(
                    (a.joints_in_camera[j] - b.joints_in_camera[j]).norm() < 1e-5,
                    "{name}"
                );
                assert!((a.visibility[j] - b.visibility[j]).abs() < 1e-4);
            }
            assert_eq!(back.frames[2].time_s, 0.08);
        }
    }

    #[test]
    fn errors_name_the_file_and_the_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json");
        write(&path, &sample()).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        // Drop one joint from the first frame → wrong array length, reported with a line number.
        let broken = text.replacen("[[0.0,-0.5,3.0],", "[", 1);
        std::fs::write(&path, broken).unwrap();
        let message = read(&path).unwrap_err().to_string();
        assert!(
            message.contains("bad.json") && message.contains("line 2"),
            "{message}"
        );

        let csv = dir.path().join("bad.csv");
        write(&csv, &sample()).unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        std::fs::write(&csv, text.replacen(",3,", ",x,", 1)).unwrap();
        let message = read(&csv).unwrap_err().to_string();
        assert!(
            message.contains("bad.csv")
                && message.contains("line 5")
                && message.contains("pelvis_z"),
            "{message}"
        );

        let other = dir.path().join("joints.txt");
        assert!(matches!(
            read(&other),
            Err(JointsFileError::UnknownFormat { .. })
        ));
        std::fs::write(&path, "{\"format\":\"x\",\"version\":1,\"frame\":\"camera\",\"units\":\"m\",\"joint_names\":[],\"frames\":[]}").unwrap();
        assert!(read(&path).unwrap_err().to_string().contains("`format`"));
    }
    #[test]
    fn a_covariance_survives_json_and_a_negative_variance_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut file = sample();
        let c = Matrix3::new(4e-4, 1e-4, -2e-5, 1e-4, 9e-4, 3e-5, -2e-5, 3e-5, 2.5e-3);
        if let Some(pose) = file.frames[0].pose.as_mut() {
            pose.covariance_in_camera_m2 = Some(Box::new([c; JOINT_COUNT]));
        }
        let path = dir.path().join("c.json");
        write(&path, &file).unwrap();
        let back = read(&path).unwrap();
        let read_back = back.frames[0].pose.as_ref().unwrap();
        let covariances = read_back.covariance_in_camera_m2.as_ref().unwrap();
        assert!(covariances.iter().all(|b| (b - c).abs().max() < 1e-12));
        assert!(
            back.frames[2]
                .pose
                .as_ref()
                .unwrap()
                .covariance_in_camera_m2
                .is_none()
        );

        // xx negative: no covariance at all.
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(
            &path,
            text.replacen(
                "\"covariance_m2\":[[0.0004,",
                "\"covariance_m2\":[[-0.0004,",
                1,
            ),
        )
        .unwrap();
        let message = read(&path).unwrap_err().to_string();
        assert!(
            message.contains("frames[0].covariance_m2[0]") && message.contains("not a covariance"),
            "{message}"
        );
    }
}
