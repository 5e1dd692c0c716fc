//! ROMP as a user-supplied ONNX model (no weights ship with ESFP).
//!
//! ROMP predicts, on a 64×64 grid over its 512×512 input, a body-centre heat map and per-cell body and camera
//! parameters. Its public ONNX export emits SMPL parameters, and turning those into joints needs the SMPL body model,
//! whose licence keeps it out of this project; so ESFP expects the export with the SMPL layer folded in, i.e. with
//! per-cell joints. Expected signature (docs/joints-file.md, section "ROMP models"):
//!
//! | name | shape | meaning |
//! | --- | --- | --- |
//! | input `image` | f32 `[1,512,512,3]` | RGB, px/255, picture letterboxed into the square (centred, zero bars) |
//! | output `center_map` | f32 `[1,1,64,64]` | body-centre confidence in [0, 1] |
//! | output `joints_map` | f32 `[1,72,64,64]` | per cell: 24 SMPL joints × (x, y, z), metres, pelvis-relative, camera axes |
//! | output `cam_map` | f32 `[1,3,64,64]` | per cell: weak-perspective camera (s, tx, ty): `x_n = s·X + tx` on the [-1, 1] input square |
//!
//! Decoding: the cell with the highest centre confidence is the person (none if below [`RompConfig::min_center`]);
//! its joints are projected with its weak-perspective camera into the picture, and the root translation in the
//! camera frame is then solved with the same perspective least squares as BlazePose's lifting, using K.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ort::session::Session;

use super::blazepose::crop::{Border, TensorToImage, sample_into};
use super::lifting::{CameraModel, root_translation};
use super::source::Frame;
use super::{EstimateError, FrameModel, PoseEstimate};
use crate::skeleton::{JOINT_COUNT, Pose};

/// Side of ROMP's square input tensor, pixels (the letterboxed frame).
pub const ROMP_INPUT_SIZE: usize = 512;
/// Side of ROMP's centre and parameter maps, cells (the input downsampled 8×).
pub const ROMP_GRID: usize = 64;

/// Errors of the ROMP backend.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RompError {
    /// The file is missing or ONNX Runtime cannot load it.
    #[error("{}: cannot load the ROMP model: {message}", path.display())]
    Load {
        /// The `.onnx` file given with `--romp-model`.
        path: PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
    /// The model loads but lacks an input or output the ROMP export has.
    #[error("{}: the ROMP model lacks {what} (see docs/joints-file.md, section \"ROMP models\")", path.display())]
    Signature {
        /// The `.onnx` file.
        path: PathBuf,
        /// The missing tensor, by name.
        what: String,
    },
    /// Inference itself failed.
    #[error("ROMP inference failed: {0}")]
    Runtime(#[from] ort::Error),
    /// An output tensor has another size than the ROMP export's.
    #[error("ROMP output {output} has {found} values, expected {expected}")]
    OutputShape {
        /// The output tensor's name.
        output: &'static str,
        /// Values the ROMP export gives.
        expected: usize,
        /// Values this model gave.
        found: usize,
    },
}

/// Settings of the ROMP backend.
#[derive(Debug, Clone, PartialEq)]
pub struct RompConfig {
    /// Minimum centre-map confidence for a person.
    pub min_center: f32,
    /// ONNX Runtime intra-op threads for the network.
    pub intra_threads: usize,
}

impl Default for RompConfig {
    fn default() -> Self {
        Self {
            min_center: 0.25,
            intra_threads: 1,
        }
    }
}

/// The ROMP network with a reused input buffer.
pub struct RompModel {
    session: Session,
    input: ndarray::Array4<f32>,
    config: RompConfig,
    camera: CameraModel,
    calls: u64,
}

impl RompModel {
    /// Loads `path` and checks that its inputs and outputs carry the expected names.
    pub fn open(
        path: &Path,
        config: RompConfig,
        camera: CameraModel,
    ) -> Result<Self, EstimateError> {
        let environment =
            crate::native::onnxruntime().map_err(super::blazepose::BlazePoseError::from)?;
        let load = |message: String| RompError::Load {
            path: path.to_path_buf(),
            message,
        };
        if !path.is_file() {
            return Err(load("no such file".into()).into());
        }
        let builder = Session::builder(environment).map_err(|e| load(e.to_string()))?;
        let mut builder = builder
            .with_intra_threads(config.intra_threads.max(1))
            .map_err(|e| load(e.to_string()))?;
        let session = builder
            .commit_from_file(path)
            .map_err(|e| load(e.to_string()))?;
        let has_input = session.inputs().iter().any(|i| i.name() == "image");
        if !has_input {
            return Err(RompError::Signature {
                path: path.to_path_buf(),
                what: "an input named `image`".into(),
            }
            .into());
        }
        for name in ["center_map", "joints_map", "cam_map"] {
            if !session.outputs().iter().any(|o| o.name() == name) {
                return Err(RompError::Signature {
                    path: path.to_path_buf(),
                    what: format!("an output named `{name}`"),
                }
                .into());
            }
        }
        Ok(Self {
            session,
            input: ndarray::Array4::zeros((1, ROMP_INPUT_SIZE, ROMP_INPUT_SIZE, 3)),
            config,
            camera,
            calls: 0,
        })
    }
}

/// Decodes the three output maps for a `width`×`height` picture; `None` when no cell is confident enough.
pub fn decode(
    center_map: &[f32],
    joints_map: &[f32],
    cam_map: &[f32],
    min_center: f32,
    width: u32,
    height: u32,
    k: &super::lifting::Intrinsics,
) -> Option<PoseEstimate> {
    let cells = ROMP_GRID * ROMP_GRID;
    if center_map.len() != cells
        || joints_map.len() != 3 * JOINT_COUNT * cells
        || cam_map.len() != 3 * cells
    {
        return None;
    }
    let (best, &confidence) = center_map
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    if confidence
        .partial_cmp(&min_center)
        .is_none_or(Ordering::is_lt)
    {
        return None;
    }
    let at = |channel: usize| f64::from(joints_map[channel * cells + best]);
    let joints_in_body: Pose =
        std::array::from_fn(|j| Vector3::new(at(3 * j), at(3 * j + 1), at(3 * j + 2)));
    let camera = |c: usize| f64::from(cam_map[c * cells + best]);
    let (s, tx, ty) = (camera(0), camera(1), camera(2));
    if s.is_nan() || s <= 0.0 {
        return None;
    }
    // Input square → picture: the square spans the long side, centred.
    let side = f64::from(width.max(height));
    let to_px = |n: f64, centre: f64| centre + n * side / 2.0;
    let image_px: Vec<[f64; 2]> = joints_in_body
        .iter()
        .map(|p| {
            [
                to_px(s * p.x + tx, f64::from(width) / 2.0),
                to_px(s * p.y + ty, f64::from(height) / 2.0),
            ]
        })
        .collect();
    let weights = [1.0; JOINT_COUNT];
    let root = root_translation(&joints_in_body, &image_px, &weights, k)?;
    let joints_in_image_px: [[f64; 2]; JOINT_COUNT] = std::array::from_fn(|j| image_px[j]);
    Some(PoseEstimate {
        joints_in_camera: joints_in_body.map(|p| p + root),
        visibility: [f64::from(confidence.clamp(0.0, 1.0)); JOINT_COUNT],
        joints_in_image_px: Some(joints_in_image_px),
        covariance_in_camera_m2: None,
        score: f64::from(confidence.clamp(0.0, 1.0)),
    })
}

impl FrameModel for RompModel {
    fn estimate_frame(&mut self, frame: &Frame) -> Result<Option<PoseEstimate>, EstimateError> {
        if frame.width == 0 || frame.height == 0 {
            return Ok(None);
        }
        self.calls += 1;
        let (w, h) = (f64::from(frame.width), f64::from(frame.height));
        let side = w.max(h);
        let map = TensorToImage::rotated([w / 2.0, h / 2.0], side, side, 0.0, ROMP_INPUT_SIZE);
        if let Some(input) = self.input.as_slice_mut() {
            sample_into(
                frame,
                &map,
                ROMP_INPUT_SIZE,
                Border::Zero,
                1.0 / 255.0,
                0.0,
                input,
            );
        }
        let tensor =
            ort::value::TensorRef::from_array_view(&self.input).map_err(RompError::from)?;
        let outputs = self
            .session
            .run(ort::inputs!["image" => tensor])
            .map_err(RompError::from)?;
        let extract = |name: &'static str, expected: usize| -> Result<Vec<f32>, RompError> {
            let (_, values) = outputs[name].try_extract_tensor::<f32>()?;
            if values.len() != expected {
                return Err(RompError::OutputShape {
                    output: name,
                    expected,
                    found: values.len(),
                });
            }
            Ok(values.to_vec())
        };
        let cells = ROMP_GRID * ROMP_GRID;
        let center = extract("center_map", cells)?;
        let joints = extract("joints_map", 3 * JOINT_COUNT * cells)?;
        let cam = extract("cam_map", 3 * cells)?;
        let k = self.camera.intrinsics_for(frame.width, frame.height);
        Ok(decode(
            &center,
            &joints,
            &cam,
            self.config.min_center,
            frame.width,
            frame.height,
            &k,
        ))
    }

    /// ROMP has no separate detector: every frame is one full pass.
    fn detector_calls(&self) -> u64 {
        self.calls
    }
}

/// The ROMP backend over any frame source.
pub type RompEstimator<S> = super::FrameEstimator<S, RompModel>;
