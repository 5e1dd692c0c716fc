//! BlazePose GHUM (MediaPipe Pose 0.10.14, "full" model) implemented from its graph: detector → ROI → landmark
//! network → ROI from the auxiliary landmarks for the next frame (BLAZEPOSE.md has every constant).
//!
//! Tracking: while the landmark network's pose flag stays ≥ 0.5 the next frame reuses the ROI built from the
//! auxiliary landmarks 33/34 (One-Euro smoothed as in MediaPipe, [`aux_filter`]) and the detector does not run. When the flag drops, the detector runs *on the same
//! frame* (MediaPipe waits for the next one, losing a frame) and the landmark network runs again on the new ROI.
//! With several people in view the detector returns all of them; re-detection then follows the person whose
//! mid-hip keypoint is nearest (in pixels) to the last tracked hip centre, so the track does not jump to whoever
//! has the highest score. Only the very first detection (nothing tracked yet) takes the highest score. The last
//! tracked position is kept across frames without a pose, so a person who steps out and back in is picked again.
//!
//! Landmarks are not smoothed here: temporal smoothing is the `smooth` stage's job (the reference fixture is made
//! with MediaPipe's smoothing switched off, so both sides compare raw network outputs).

pub mod aux_filter;
pub mod crop;
mod detector;
pub mod landmarks;

use std::path::Path;

use ort::session::Session;

pub use crop::Roi;
pub use detector::{Detection, PoseDetector};
pub use landmarks::{LandmarkModel, PoseLandmarks};

use crate::estimate::source::Frame;

/// Landmark indices used for the hip centre (left hip, right hip).
const LEFT_HIP: usize = 23;
const RIGHT_HIP: usize = 24;

/// Errors of the BlazePose pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BlazePoseError {
    /// ONNX Runtime or a model file is not installed where [`crate::native`] looks.
    #[error(transparent)]
    Native(#[from] crate::native::NativeError),
    /// A model file exists but ONNX Runtime cannot load it (damaged, or not the converted BlazePose model).
    #[error("{}: cannot load the ONNX model: {message}", path.display())]
    LoadModel {
        /// The `.onnx` file.
        path: std::path::PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
    /// Inference itself failed.
    #[error("ONNX Runtime failed: {0}")]
    Runtime(#[from] ort::Error),
    /// A network's output tensor has another size than the converted model's: a different model file.
    #[error("{model}: output {output} has {found} values, expected {expected}")]
    OutputShape {
        /// `detector` or `landmarks`.
        model: &'static str,
        /// The output tensor's name.
        output: &'static str,
        /// Values the converted model gives.
        expected: usize,
        /// Values this model gave.
        found: usize,
    },
    /// A broken invariant of this module (a bug, never the input's fault).
    #[error("internal error: {0}")]
    Internal(&'static str),
}

/// Settings of the pipeline (MediaPipe's defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct BlazePoseConfig {
    /// Detector score threshold (min_detection_confidence).
    pub min_detection_score: f32,
    /// Pose flag below which the track is dropped (min_tracking_confidence).
    pub min_tracking_flag: f32,
    /// Follow the person from frame to frame (video); `false` runs the detector on every frame (unrelated photos).
    pub tracking: bool,
    /// ONNX Runtime intra-op threads per network.
    pub intra_threads: usize,
}

impl Default for BlazePoseConfig {
    fn default() -> Self {
        Self {
            min_detection_score: 0.5,
            min_tracking_flag: 0.5,
            tracking: true,
            intra_threads: 1,
        }
    }
}

/// Opens an ONNX model on the process's ONNX Runtime with `intra_threads` threads.
pub fn open_session(path: &Path, intra_threads: usize) -> Result<Session, BlazePoseError> {
    let environment = crate::native::onnxruntime()?;
    let load_error = |e: &dyn std::fmt::Display| BlazePoseError::LoadModel {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let builder = Session::builder(environment).map_err(|e| load_error(&e))?;
    let builder = builder
        .with_intra_threads(intra_threads.max(1))
        .map_err(|e| load_error(&e))?;
    // Spinning threads would burn the second core that decoding needs.
    let mut builder = match builder.with_intra_op_spinning(false) {
        Ok(b) => b,
        Err(e) => e.recover(),
    };
    builder.commit_from_file(path).map_err(|e| load_error(&e))
}

/// The tracked BlazePose pipeline.
pub struct BlazePose {
    detector: PoseDetector,
    landmarks: LandmarkModel,
    config: BlazePoseConfig,
    roi: Option<Roi>,
    /// Smooths the auxiliary landmarks 33/34 before they place the next ROI, as MediaPipe always does.
    aux_filter: aux_filter::AuxFilter<2>,
    /// Hip centre (pixels) of the last frame with a pose, for picking the same person again.
    last_hip_px: Option<[f64; 2]>,
    detector_calls: u64,
    landmark_calls: u64,
}

impl BlazePose {
    /// Loads both converted models from the cache that `scripts/setup` fills.
    pub fn from_cache(config: BlazePoseConfig) -> Result<Self, BlazePoseError> {
        let detector_path = crate::native::model_file("pose_detection.onnx")?;
        let landmark_path = crate::native::model_file("pose_landmark_full.onnx")?;
        Self::from_files(&detector_path, &landmark_path, config)
    }

    /// Loads the detector and landmark models from the given `.onnx` files (the converted
    /// `pose_detection.onnx` and `pose_landmark_full.onnx`).
    pub fn from_files(
        detector_path: &Path,
        landmark_path: &Path,
        config: BlazePoseConfig,
    ) -> Result<Self, BlazePoseError> {
        let detector = PoseDetector::new(
            open_session(detector_path, config.intra_threads)?,
            config.min_detection_score,
        );
        let landmarks = LandmarkModel::new(open_session(landmark_path, config.intra_threads)?);
        Ok(Self {
            detector,
            landmarks,
            config,
            roi: None,
            aux_filter: aux_filter::AuxFilter::default(),
            last_hip_px: None,
            detector_calls: 0,
            landmark_calls: 0,
        })
    }

    /// How often the detector ran so far.
    pub fn detector_calls(&self) -> u64 {
        self.detector_calls
    }

    /// How often the landmark network ran so far.
    pub fn landmark_calls(&self) -> u64 {
        self.landmark_calls
    }

    /// Forgets the track (the next frame runs the detector and takes the best-scoring person).
    pub fn reset(&mut self) {
        self.roi = None;
        self.aux_filter.reset();
        self.last_hip_px = None;
    }

    /// The person's landmarks in `frame`, or `None` when nobody is found.
    pub fn process(&mut self, frame: &Frame) -> Result<Option<PoseLandmarks>, BlazePoseError> {
        if frame.width == 0 || frame.height == 0 {
            return Ok(None);
        }
        if !self.config.tracking {
            self.reset();
        }
        if let Some(roi) = self.roi.take() {
            let result = self.run_landmarks(frame, &roi)?;
            if result.presence_flag >= self.config.min_tracking_flag {
                return Ok(Some(self.accept(result, frame)));
            }
        }
        self.detector_calls += 1;
        let detections = self.detector.detect(frame)?;
        // A new track starts: the ROI filter must not blend in the lost one.
        self.aux_filter.reset();
        let Some(chosen) = self.choose(&detections, frame) else {
            return Ok(None);
        };
        let roi = roi_from_detection(&chosen, frame.width, frame.height);
        let result = self.run_landmarks(frame, &roi)?;
        if result.presence_flag >= self.config.min_tracking_flag {
            Ok(Some(self.accept(result, frame)))
        } else {
            Ok(None)
        }
    }

    fn run_landmarks(&mut self, frame: &Frame, roi: &Roi) -> Result<PoseLandmarks, BlazePoseError> {
        self.landmark_calls += 1;
        self.landmarks.run(frame, roi)
    }

    fn accept(&mut self, result: PoseLandmarks, frame: &Frame) -> PoseLandmarks {
        let left = result.image_px(LEFT_HIP, frame.width, frame.height);
        let right = result.image_px(RIGHT_HIP, frame.width, frame.height);
        self.last_hip_px = Some([(left[0] + right[0]) / 2.0, (left[1] + right[1]) / 2.0]);
        if self.config.tracking {
            let aux = [
                result.image[landmarks::AUX_CENTRE],
                result.image[landmarks::AUX_SCALE],
            ];
            let [centre, scale] =
                self.aux_filter
                    .apply(aux, frame.time_s, frame.width, frame.height);
            self.roi = Some(Roi::from_alignment_points(
                [centre[0], centre[1]],
                [scale[0], scale[1]],
                frame.width,
                frame.height,
                crop::LANDMARKS_ROI_SCALE,
            ));
        }
        result
    }

    /// The detection to follow: nearest mid-hip keypoint to the last track, else the highest score.
    fn choose(&self, detections: &[Detection], frame: &Frame) -> Option<Detection> {
        let Some(last) = self.last_hip_px else {
            return detections.first().copied();
        };
        let distance = |d: &Detection| {
            let x = f64::from(d.keypoints[0][0]) * f64::from(frame.width);
            let y = f64::from(d.keypoints[0][1]) * f64::from(frame.height);
            (x - last[0]).hypot(y - last[1])
        };
        detections
            .iter()
            .min_by(|a, b| distance(a).total_cmp(&distance(b)))
            .copied()
    }
}

/// PoseDetectionToRoi: the square ROI from detection keypoints 0 (hip centre) and 1 (full-body scale point).
pub fn roi_from_detection(detection: &Detection, width: u32, height: u32) -> Roi {
    let point = |k: usize| {
        [
            f64::from(detection.keypoints[k][0]),
            f64::from(detection.keypoints[k][1]),
        ]
    };
    Roi::from_alignment_points(point(0), point(1), width, height, crop::DETECTION_ROI_SCALE)
}
