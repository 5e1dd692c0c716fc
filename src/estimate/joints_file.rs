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
use crate::files::PartialFile;
#[cfg(test)]
use crate::files::partial_path;
use crate::skeleton::{JOINT_COUNT, JOINT_NAMES, Pose};

/// The `format` tag of a JSON joint file.
pub const FORMAT_TAG: &str = "esfp-joints";
/// The schema version this code writes and reads.
pub const VERSION: u32 = 1;
/// The highest `fps` a file may state: well above any camera or video that tracks a person, low enough that a
/// typo (a sample rate, a time base) is caught instead of played back in a blink.
pub const MAX_FPS: f64 = 1000.0;
/// The largest `time_s` magnitude accepted, s (about 115 days): beyond it a time is a unit mix-up (ms, µs,
/// a timestamp since 1970), not a presentation time.
const MAX_TIME_S: f64 = 1e7;
/// The largest covariance entry accepted, m²: a 1 km standard deviation, far beyond anything a smoother reports
/// for a person in front of a camera, and small enough that the frame changes cannot overflow it.
const MAX_COVARIANCE_M2: f64 = 1e6;

/// Whether `fps` is a frame rate a joint file may state.
fn valid_fps(fps: f64) -> bool {
    fps > 0.0 && fps <= MAX_FPS
}

/// The UTF-8 byte-order mark some editors put at the start of a text file.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// Skips a byte-order mark at the start of `reader`. A reader whose first fill holds fewer than three bytes is
/// left as it is: files and in-memory bytes deliver the whole start at once.
fn skip_bom(path: &Path, reader: &mut impl BufRead) -> Result<(), JointsFileError> {
    if reader
        .fill_buf()
        .map_err(|e| io_error(path, e))?
        .starts_with(BOM)
    {
        reader.consume(BOM.len());
    }
    Ok(())
}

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

/// The CSV header's column names, in order.
fn csv_columns() -> Vec<String> {
    let mut columns: Vec<String> = ["index", "time_s", "score"].map(String::from).into();
    for name in JOINT_NAMES {
        for suffix in ["x", "y", "z", "visibility"] {
            columns.push(format!("{name}_{suffix}"));
        }
    }
    columns
}

// ---------------------------------------------------------------------------------------------------------------
// Writing

/// Writes a joint file frame by frame (a long video never has to sit in memory).
pub struct JointsWriter {
    path: PathBuf,
    /// Frames go to `<path>.partial` until `finish` renames it, so a run that stops half-way never leaves a
    /// file that looks complete (a link followed, a device written in place: `crate::files::PartialFile`).
    partial: PartialFile,
    format: Format,
    out: BufWriter<File>,
    frames_written: u64,
}

impl JointsWriter {
    /// Creates `path` (format from the extension) and writes the header.
    pub fn create(path: impl AsRef<Path>, meta: &JointsMeta) -> Result<Self, JointsFileError> {
        let path = path.as_ref().to_path_buf();
        let format = format_of(&path)?;
        let (partial, file) = PartialFile::create(&path).map_err(|e| io_error(&path, e))?;
        let mut writer = Self {
            path,
            partial,
            format,
            out: BufWriter::new(file),
            frames_written: 0,
        };
        writer.header(meta)?;
        Ok(writer)
    }

    fn header(&mut self, meta: &JointsMeta) -> Result<(), JointsFileError> {
        let result = match self.format {
            Format::Json => {
                let names = serde_json::to_string(&JOINT_NAMES).unwrap_or_default();
                // A rate the reader would refuse is left out, so the frame times give it instead.
                let fps = meta
                    .fps
                    .filter(|f| valid_fps(*f))
                    .map_or("null".to_string(), |f| f.to_string());
                let source = serde_json::to_string(&meta.source).unwrap_or_else(|_| "null".into());
                write!(
                    self.out,
                    "{{\"format\":\"{FORMAT_TAG}\",\"version\":{VERSION},\"frame\":\"camera\",\"units\":\"m\",\
                     \"fps\":{fps},\"source\":{source},\"joint_names\":{names},\"frames\":["
                )
            }
            Format::Csv => {
                let header = csv_columns().join(",");
                writeln!(
                    self.out,
                    "# {FORMAT_TAG} v{VERSION}; camera frame (x right, y down, z forward), metres"
                )
                .and_then(|()| {
                    if let Some(fps) = meta.fps.filter(|f| valid_fps(*f)) {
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
    ///
    /// A non-finite number (or an overflowing covariance) is refused with a `Schema` error instead of being
    /// written: JSON would store it as `null` and CSV as `NaN`, either way a file that does not read back. It can
    /// only come from a bug upstream, and failing here names the frame while no half-valid file is left behind
    /// (the partial file is removed); dropping the frame or its covariance would hide the bug and lose data the
    /// retargeter's gates rely on.
    pub fn write_frame(&mut self, frame: &EstimatedFrame) -> Result<(), JointsFileError> {
        self.check_finite(frame)?;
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

    fn check_finite(&self, frame: &EstimatedFrame) -> Result<(), JointsFileError> {
        let field = format!("frames[{}]", self.frames_written);
        let refuse = |name: String, message: &str| Err(schema(&self.path, name, message));
        if !frame.time_s.is_finite() {
            return refuse(
                format!("{field}.time_s"),
                "not a finite number, not written",
            );
        }
        let Some(pose) = &frame.pose else {
            return Ok(());
        };
        if let Some(j) = pose
            .joints_in_camera
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return refuse(
                format!("{field}.joints[{j}]"),
                "not a finite number, not written",
            );
        }
        if let Some(j) = pose.visibility.iter().position(|v| !v.is_finite()) {
            return refuse(
                format!("{field}.visibility[{j}]"),
                "not a finite number, not written",
            );
        }
        if !pose.score.is_finite() {
            return refuse(format!("{field}.score"), "not a finite number, not written");
        }
        // Picture positions and covariances are JSON-only.
        if self.format == Format::Json {
            if let Some(j) = pose
                .joints_in_image_px
                .iter()
                .flatten()
                .position(|p| !p.iter().all(|v| v.is_finite()))
            {
                return refuse(
                    format!("{field}.image_px[{j}]"),
                    "not a finite number, not written",
                );
            }
            if let Some(j) = pose
                .covariance_in_camera_m2
                .iter()
                .flat_map(|c| c.iter())
                .position(|c| {
                    !c.iter()
                        .all(|v| v.is_finite() && v.abs() <= MAX_COVARIANCE_M2)
                })
            {
                return refuse(
                    format!("{field}.covariance_m2[{j}]"),
                    "not a finite number up to 1e6 m², not written",
                );
            }
        }
        Ok(())
    }

    /// Closes the document and flushes it to disk.
    pub fn finish(mut self) -> Result<(), JointsFileError> {
        if self.format == Format::Json {
            writeln!(self.out, "\n]}}").map_err(|e| io_error(&self.path, e))?;
        }
        self.out.flush().map_err(|e| io_error(&self.path, e))?;
        self.partial.finish().map_err(|e| io_error(&self.path, e))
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
    // A folder opens like a file on Unix and only fails on the first read, with no hint of what was given.
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(io_error(path, "is a folder, not a joint file"));
    }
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

/// Why `score` is not a confidence, if it is not one.
fn score_problem(score: f64) -> Option<&'static str> {
    (!(0.0..=1.0).contains(&score)).then_some("score must lie in [0, 1]")
}

/// Why `time_s` is not a presentation time, if it is not one.
fn time_problem(time_s: f64) -> Option<&'static str> {
    if !time_s.is_finite() {
        Some("not a finite number")
    } else if time_s.abs() > MAX_TIME_S {
        Some("beyond 1e7 s (115 days); is it in seconds?")
    } else {
        None
    }
}

/// Why `fps` is not a frame rate a joint file may state, if it is not one.
fn fps_problem(fps: f64) -> Option<String> {
    (!valid_fps(fps)).then(|| format!("{fps} is not a frame rate in (0, {MAX_FPS}] fps"))
}

/// The frames' order: which field of a frame (`index`, `time_s`) breaks it, and how, if one does. Indices strictly
/// increase; times may repeat (a source that stamps two frames alike) but never go back.
fn order_problem(
    previous: Option<(u64, f64)>,
    index: u64,
    time_s: f64,
) -> Option<(&'static str, String)> {
    let (previous_index, previous_time_s) = previous?;
    if index <= previous_index {
        Some((
            "index",
            format!("is {index}, must be larger than the previous frame's ({previous_index})"),
        ))
    } else if time_s < previous_time_s {
        Some((
            "time_s",
            format!(
                "is {time_s}, must not be smaller than the previous frame's ({previous_time_s})"
            ),
        ))
    } else {
        None
    }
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
        if t.iter().any(|v| v.abs() > MAX_COVARIANCE_M2) {
            return Err(schema(
                path,
                format!("{field}[{j}]"),
                "not a covariance (an entry beyond 1e6 m², a 1 km standard deviation)",
            ));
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

fn read_json(path: &Path, mut reader: impl BufRead) -> Result<JointsFile, JointsFileError> {
    skip_bom(path, &mut reader)?;
    let parsed: JsonFile = serde_json::from_reader(reader).map_err(|e| {
        if e.is_io() {
            // A read that failed has no place in the text.
            return io_error(path, e);
        }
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
    if let Some(message) = parsed.fps.and_then(fps_problem) {
        return Err(schema(path, "fps", message));
    }
    let mut frames = Vec::with_capacity(parsed.frames.len());
    let mut previous = None;
    for (n, raw) in parsed.frames.into_iter().enumerate() {
        let field = format!("frames[{n}]");
        if let Some(message) = time_problem(raw.time_s) {
            return Err(schema(path, format!("{field}.time_s"), message));
        }
        if let Some((name, message)) = order_problem(previous, raw.index, raw.time_s) {
            return Err(schema(path, format!("{field}.{name}"), message));
        }
        previous = Some((raw.index, raw.time_s));
        let pose = match raw.joints {
            None => None,
            Some(joints) => {
                let joints_in_camera: Pose = joints.map(Vector3::from);
                check_joints(path, &format!("{field}.joints"), &joints_in_camera)?;
                let visibility = raw.visibility.unwrap_or([1.0; JOINT_COUNT]);
                check_visibility(path, &format!("{field}.visibility"), &visibility)?;
                let score = raw.score.unwrap_or(1.0);
                if let Some(message) = score_problem(score) {
                    return Err(schema(path, format!("{field}.score"), message));
                }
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
                    score,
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

fn read_csv(path: &Path, mut reader: impl BufRead) -> Result<JointsFile, JointsFileError> {
    skip_bom(path, &mut reader)?;
    let mut meta = JointsMeta::default();
    let mut frames = Vec::new();
    let mut header: Option<Vec<String>> = None;
    let mut previous = None;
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
                let value: f64 = fps
                    .trim()
                    .parse()
                    .map_err(|_| csv_error("fps", format!("{fps:?} is not a number")))?;
                if let Some(message) = fps_problem(value) {
                    return Err(csv_error("fps", message));
                }
                meta.fps = Some(value);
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
            let wanted = csv_columns();
            // A frame row where the header belongs: the header row was left out.
            if cells[0].parse::<f64>().is_ok() {
                return Err(csv_error(
                    "header",
                    "the first row is a frame, not the header `index,time_s,score,pelvis_x,...`"
                        .into(),
                ));
            }
            if cells.len() != wanted.len() {
                return Err(csv_error(
                    "header",
                    format!(
                        "expected `index,time_s,score,pelvis_x,...` with {} columns, found {} columns",
                        wanted.len(),
                        cells.len()
                    ),
                ));
            }
            if let Some((k, (found, want))) = cells
                .iter()
                .zip(&wanted)
                .enumerate()
                .find(|(_, (found, want))| *found != want)
            {
                return Err(csv_error(
                    "header",
                    format!("column {} is `{found}`, expected `{want}`", k + 1),
                ));
            }
            header = Some(wanted);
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
        if let Some(message) = time_problem(time_s) {
            return Err(csv_error("time_s", message.into()));
        }
        if let Some((name, message)) = order_problem(previous, index, time_s) {
            return Err(csv_error(name, message));
        }
        previous = Some((index, time_s));
        let pose = if cells[2..].iter().all(|c| c.is_empty()) {
            None
        } else {
            let score = number(2)?;
            if let Some(message) = score_problem(score) {
                return Err(csv_error("score", message.into()));
            }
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

    /// `sample()` written as `name`, its path and its text, for tests that break the text.
    fn written(dir: &tempfile::TempDir, name: &str) -> (PathBuf, String) {
        let path = dir.path().join(name);
        write(&path, &sample()).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        (path, text)
    }

    /// The error `text` gives when read as `path`.
    fn error_of(path: &Path, text: &str) -> JointsFileError {
        std::fs::write(path, text).unwrap();
        read(path).unwrap_err()
    }

    fn schema_field(error: &JointsFileError) -> &str {
        match error {
            JointsFileError::Schema { field, .. } => field,
            other => panic!("not a schema error: {other}"),
        }
    }

    fn csv_field(error: &JointsFileError) -> &str {
        match error {
            JointsFileError::Csv { field, .. } => field,
            other => panic!("not a CSV error: {other}"),
        }
    }

    #[test]
    fn an_fps_outside_the_bound_is_refused_and_null_leaves_it_to_the_times() {
        let dir = tempfile::tempdir().unwrap();
        let (path, text) = written(&dir, "f.json");
        assert!(text.contains("\"fps\":25,"), "{text}");
        for bad in ["0", "-10", "1e9", "1000.5"] {
            let error = error_of(
                &path,
                &text.replacen("\"fps\":25,", &format!("\"fps\":{bad},"), 1),
            );
            assert_eq!(schema_field(&error), "fps", "{bad}: {error}");
        }
        for (good, fps) in [
            ("\"fps\":null,", None),
            ("", None),
            ("\"fps\":1000,", Some(1000.0)),
        ] {
            std::fs::write(&path, text.replacen("\"fps\":25,", good, 1)).unwrap();
            assert_eq!(read(&path).unwrap().meta.fps, fps, "{good}");
        }

        let (csv, text) = written(&dir, "f.csv");
        assert!(text.contains("# fps 25\n"), "{text}");
        for bad in ["NaN", "inf", "0", "-5", "1e9", "abc"] {
            let error = error_of(
                &csv,
                &text.replacen("# fps 25\n", &format!("# fps {bad}\n"), 1),
            );
            assert_eq!(csv_field(&error), "fps", "{bad}: {error}");
        }
    }

    #[test]
    fn the_writer_leaves_out_an_fps_the_reader_would_refuse() {
        let dir = tempfile::tempdir().unwrap();
        let mut file = sample();
        file.meta.fps = Some(1e9);
        for name in ["w.json", "w.csv"] {
            let path = dir.path().join(name);
            write(&path, &file).unwrap();
            assert_eq!(read(&path).unwrap().meta.fps, None, "{name}");
        }
    }

    #[test]
    fn indices_must_increase_and_times_must_not_go_back() {
        let dir = tempfile::tempdir().unwrap();
        let (path, text) = written(&dir, "o.json");
        let third = "\"index\":2,\"time_s\":0.08,";
        assert!(text.contains(third), "{text}");
        let error = error_of(
            &path,
            &text.replacen(third, "\"index\":1,\"time_s\":0.08,", 1),
        );
        assert_eq!(schema_field(&error), "frames[2].index", "{error}");
        assert!(
            error
                .to_string()
                .contains("larger than the previous frame's (1)"),
            "{error}"
        );
        let all_zero = text.replacen("\"index\":1,", "\"index\":0,", 1).replacen(
            "\"index\":2,",
            "\"index\":0,",
            1,
        );
        assert_eq!(schema_field(&error_of(&path, &all_zero)), "frames[1].index");
        let error = error_of(
            &path,
            &text.replacen(third, "\"index\":2,\"time_s\":0.02,", 1),
        );
        assert_eq!(schema_field(&error), "frames[2].time_s", "{error}");
        // Two frames stamped alike are kept.
        std::fs::write(
            &path,
            text.replacen(third, "\"index\":2,\"time_s\":0.04,", 1),
        )
        .unwrap();
        assert_eq!(read(&path).unwrap().frames.len(), 3);
        let error = error_of(
            &path,
            &text.replacen(third, "\"index\":2,\"time_s\":2e7,", 1),
        );
        assert_eq!(schema_field(&error), "frames[2].time_s", "{error}");

        let (csv, text) = written(&dir, "o.csv");
        assert!(text.contains("\n2,0.08,"), "{text}");
        let error = error_of(&csv, &text.replacen("\n2,0.08,", "\n0,0.08,", 1));
        assert_eq!(csv_field(&error), "index", "{error}");
        assert!(error.to_string().contains("line 7"), "{error}");
        let error = error_of(&csv, &text.replacen("\n2,0.08,", "\n2,0.02,", 1));
        assert_eq!(csv_field(&error), "time_s", "{error}");
        std::fs::write(&csv, text.replacen("\n2,0.08,", "\n2,0.04,", 1)).unwrap();
        assert_eq!(read(&csv).unwrap().frames.len(), 3);
    }

    #[test]
    fn a_score_outside_0_1_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (path, text) = written(&dir, "s.json");
        assert!(text.contains("\"score\":0.97"), "{text}");
        for bad in ["1.5", "-0.1"] {
            let error = error_of(
                &path,
                &text.replacen("\"score\":0.97", &format!("\"score\":{bad}"), 1),
            );
            assert_eq!(schema_field(&error), "frames[0].score", "{bad}: {error}");
        }
        let (csv, text) = written(&dir, "s.csv");
        assert!(text.contains("\n0,0,0.97,"), "{text}");
        let error = error_of(&csv, &text.replacen("\n0,0,0.97,", "\n0,0,1.5,", 1));
        assert_eq!(csv_field(&error), "score", "{error}");
    }

    #[test]
    fn a_byte_order_mark_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["b.json", "b.csv"] {
            let (path, text) = written(&dir, name);
            let with_bom = format!("\u{feff}{text}");
            std::fs::write(&path, &with_bom).unwrap();
            let back = read(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(back.frames.len(), 3, "{name}");
            assert_eq!(back.meta, sample().meta, "{name}");
            assert_eq!(
                parse_bytes(&path, with_bom.as_bytes()).unwrap(),
                back,
                "{name}"
            );
        }
    }

    #[test]
    fn a_wrong_csv_header_names_the_column_that_differs() {
        let dir = tempfile::tempdir().unwrap();
        let (csv, text) = written(&dir, "h.csv");
        let header = text.lines().find(|l| l.starts_with("index,")).unwrap();
        let message = error_of(&csv, &text.replacen(header, &header.to_uppercase(), 1)).to_string();
        assert!(
            message.contains("column 1 is `INDEX`, expected `index`"),
            "{message}"
        );
        let message = error_of(&csv, &text.replacen("pelvis_x", "PELVIS_X", 1)).to_string();
        assert!(
            message.contains("column 4 is `PELVIS_X`, expected `pelvis_x`"),
            "{message}"
        );
        // Without its header row the first frame row stands where the header belongs.
        let message = error_of(&csv, &text.replacen(&format!("{header}\n"), "", 1)).to_string();
        assert!(message.contains("the first row is a frame"), "{message}");
        let message = error_of(&csv, "index,time_s\n").to_string();
        assert!(message.contains("99 columns, found 2 columns"), "{message}");
    }

    #[test]
    fn a_folder_is_not_a_joint_file() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["folder.json", "folder.csv"] {
            let path = dir.path().join(name);
            std::fs::create_dir(&path).unwrap();
            let error = read(&path).unwrap_err();
            assert!(matches!(error, JointsFileError::Io { .. }), "{error}");
            let message = error.to_string();
            assert!(
                message.contains("is a folder, not a joint file") && !message.contains("line"),
                "{message}"
            );
        }
    }

    #[test]
    fn an_absurd_covariance_is_refused_and_never_written_as_null() {
        let dir = tempfile::tempdir().unwrap();
        let mut file = sample();
        let c = Matrix3::from_diagonal_element(1e-4);
        if let Some(pose) = file.frames[2].pose.as_mut() {
            pose.covariance_in_camera_m2 = Some(Box::new([c; JOINT_COUNT]));
        }
        let path = dir.path().join("big.json");
        write(&path, &file).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("\"covariance_m2\":[[0.0001,"), "{text}");
        let error = error_of(
            &path,
            &text.replacen(
                "\"covariance_m2\":[[0.0001,",
                "\"covariance_m2\":[[1e308,",
                1,
            ),
        );
        assert_eq!(
            schema_field(&error),
            "frames[2].covariance_m2[0]",
            "{error}"
        );
        assert!(error.to_string().contains("not a covariance"), "{error}");

        // Writing: an overflowing or non-finite covariance, or a non-finite joint, stops the file.
        let out = dir.path().join("out.json");
        for (what, field) in [
            ("huge", "frames[2].covariance_m2[3]"),
            ("nan", "frames[2].covariance_m2[3]"),
            ("joint", "frames[2].joints[5]"),
        ] {
            let mut broken = file.clone();
            if let Some(pose) = broken.frames[2].pose.as_mut() {
                match what {
                    "joint" => pose.joints_in_camera[5].y = f64::NAN,
                    _ => {
                        let v = if what == "nan" { f64::NAN } else { 1e308 };
                        if let Some(c) = pose.covariance_in_camera_m2.as_mut() {
                            c[3] = Matrix3::from_diagonal_element(v);
                        }
                    }
                }
            }
            let error = write(&out, &broken).unwrap_err();
            assert_eq!(schema_field(&error), field, "{what}: {error}");
            assert!(!out.exists() && !partial_path(&out).exists(), "{what}");
        }
        let mut broken = file.clone();
        if let Some(pose) = broken.frames[0].pose.as_mut() {
            pose.joints_in_camera[0].x = f64::INFINITY;
        }
        let csv = dir.path().join("out.csv");
        assert_eq!(
            schema_field(&write(&csv, &broken).unwrap_err()),
            "frames[0].joints[0]"
        );
    }
}
