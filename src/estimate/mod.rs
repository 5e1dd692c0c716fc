//! Monocular pose estimation: frames (video, camera, image folder) → 24 SMPL joints in the camera frame.
//!
//! Backends behind one [`Estimator`] trait:
//! - [`BlazePoseEstimator`] — BlazePose GHUM through ONNX Runtime ([`blazepose`]), mapped to SMPL-24 ([`smpl`]) and
//!   placed in the camera frame ([`lifting`]);
//! - [`romp::RompEstimator`] — a user-supplied ROMP ONNX model;
//! - [`joints_file::JointsFileEstimator`] — per-frame joints read back from a file written earlier.
//!
//! Every frame of the source yields exactly one [`EstimatedFrame`]; a frame without a person is an explicit
//! `pose: None`, never a repeated or zero pose.

pub mod blazepose;
pub mod joints_file;
pub mod lifting;
pub mod romp;
pub mod smpl;
pub mod source;

use nalgebra::Matrix3;

use crate::skeleton::{JOINT_COUNT, Pose};
use source::{Frame, FrameSource, SourceError};

/// A pose found in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseEstimate {
    /// The 24 SMPL joints in the camera frame (x right, y down, z forward), metres.
    pub joints_in_camera: Pose,
    /// Per-joint probability in [0, 1] that the joint is visible (interpolated joints take their sources' minimum).
    pub visibility: [f64; JOINT_COUNT],
    /// The joints projected into the picture, pixels, when the backend knows them.
    pub joints_in_image_px: Option<[[f64; 2]; JOINT_COUNT]>,
    /// Backend confidence that a person is present, in [0, 1].
    pub score: f64,
    /// Per-joint position covariance in the camera frame, m², when the joints come from a smoother that predicts
    /// one (`esfp smooth`); an estimator leaves it out.
    pub covariance_in_camera_m2: Option<Box<[Matrix3<f64>; JOINT_COUNT]>>,
}

/// The outcome for one frame of the source.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatedFrame {
    /// The source frame's index, from 0 (gaps where a source skipped frames).
    pub index: u64,
    /// The source frame's presentation time, s from the source's start.
    pub time_s: f64,
    /// `None`: no person in this frame.
    pub pose: Option<PoseEstimate>,
}

/// Counters that describe a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimatorStats {
    /// Frames estimated so far.
    pub frames: u64,
    /// Of those, the frames in which a person was found.
    pub frames_with_pose: u64,
    /// How often a person detector ran (BlazePose: only when tracking was lost).
    pub detector_calls: u64,
}

/// Errors of any estimator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EstimateError {
    /// The frames could not be read (video, image folder, camera).
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The BlazePose models could not be loaded or run.
    #[error(transparent)]
    BlazePose(#[from] blazepose::BlazePoseError),
    /// The ROMP model could not be loaded or run.
    #[error(transparent)]
    Romp(#[from] romp::RompError),
    /// A joint file used as the estimate could not be read.
    #[error(transparent)]
    JointsFile(#[from] joints_file::JointsFileError),
}

/// A stream of per-frame estimates.
pub trait Estimator {
    /// The next frame's estimate, `None` at the end.
    fn next_estimate(&mut self) -> Result<Option<EstimatedFrame>, EstimateError>;
    /// Counters so far.
    fn stats(&self) -> EstimatorStats;
    /// Number of frames, when the source knows it.
    fn frame_count_hint(&self) -> Option<u64> {
        None
    }
    /// Nominal frame rate, when known.
    fn fps_hint(&self) -> Option<f64> {
        None
    }
}

/// A per-frame model: one picture in, at most one person out.
pub trait FrameModel {
    /// The person in `frame`, camera frame in metres, or `None` when nobody is in view; an error only when the
    /// model itself fails.
    fn estimate_frame(&mut self, frame: &Frame) -> Result<Option<PoseEstimate>, EstimateError>;
    /// How often the model's person detector ran so far.
    fn detector_calls(&self) -> u64;
}

impl<M: FrameModel + ?Sized> FrameModel for Box<M> {
    fn estimate_frame(&mut self, frame: &Frame) -> Result<Option<PoseEstimate>, EstimateError> {
        (**self).estimate_frame(frame)
    }
    fn detector_calls(&self) -> u64 {
        (**self).detector_calls()
    }
}

/// A frame source driven through a per-frame model.
pub struct FrameEstimator<S, M> {
    source: S,
    model: M,
    frame: Frame,
    stats: EstimatorStats,
}

impl<S: FrameSource, M: FrameModel> FrameEstimator<S, M> {
    /// Estimates every frame `source` yields with `model`, in order.
    pub fn new(source: S, model: M) -> Self {
        Self {
            source,
            model,
            frame: Frame::default(),
            stats: EstimatorStats::default(),
        }
    }

    /// The per-frame model (for its diagnostics).
    pub fn model(&self) -> &M {
        &self.model
    }
}

impl<S: FrameSource, M: FrameModel> Estimator for FrameEstimator<S, M> {
    fn next_estimate(&mut self) -> Result<Option<EstimatedFrame>, EstimateError> {
        if !self.source.next_frame(&mut self.frame)? {
            return Ok(None);
        }
        let pose = self.model.estimate_frame(&self.frame)?;
        self.stats.frames += 1;
        self.stats.frames_with_pose += u64::from(pose.is_some());
        self.stats.detector_calls = self.model.detector_calls();
        Ok(Some(EstimatedFrame {
            index: self.frame.index,
            time_s: self.frame.time_s,
            pose,
        }))
    }

    fn stats(&self) -> EstimatorStats {
        self.stats
    }

    fn frame_count_hint(&self) -> Option<u64> {
        self.source.frame_count_hint()
    }

    fn fps_hint(&self) -> Option<f64> {
        self.source.fps_hint()
    }
}

/// What [`write_estimates`] did (the `--json` summary of `esfp estimate`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EstimateSummary {
    /// Frames estimated.
    pub frames: u64,
    /// Of those, the frames with a person.
    pub frames_with_pose: u64,
    /// Frames processed per second of wall time (decoding included).
    pub fps: f64,
    /// How often the person detector ran.
    pub detector_calls: u64,
}

/// Estimates every frame of `estimator` (at most `max_frames`) into `writer`, one line per frame (frames without a
/// person as explicit no-pose frames), advancing `progress` per frame; finishes the file. Frames counted are the
/// estimator's own, so a source that ends early yields what it decoded.
pub fn write_estimates(
    estimator: &mut dyn Estimator,
    mut writer: joints_file::JointsWriter,
    max_frames: Option<u64>,
    progress: &indicatif::ProgressBar,
) -> Result<EstimateSummary, EstimateError> {
    let start = std::time::Instant::now();
    while max_frames.is_none_or(|m| estimator.stats().frames < m) {
        let Some(frame) = estimator.next_estimate()? else {
            break;
        };
        writer.write_frame(&frame)?;
        progress.inc(1);
    }
    let elapsed_s = start.elapsed().as_secs_f64();
    progress.finish_and_clear();
    writer.finish()?;
    let stats = estimator.stats();
    Ok(EstimateSummary {
        frames: stats.frames,
        frames_with_pose: stats.frames_with_pose,
        fps: if elapsed_s > 0.0 {
            stats.frames as f64 / elapsed_s
        } else {
            0.0
        },
        detector_calls: stats.detector_calls,
    })
}

/// BlazePose → SMPL-24 → camera frame, as one per-frame model.
pub struct BlazePoseModel {
    /// Detector + landmarks with their ROI tracking state.
    pub pipeline: blazepose::BlazePose,
    /// How the intrinsics are chosen for the lifting into the camera frame.
    pub camera: lifting::CameraModel,
    /// The last frame's raw landmarks (for diagnostics and reference checks).
    pub last_landmarks: Option<blazepose::PoseLandmarks>,
}

impl BlazePoseModel {
    /// The model that lifts `pipeline`'s landmarks with `camera`'s intrinsics.
    pub fn new(pipeline: blazepose::BlazePose, camera: lifting::CameraModel) -> Self {
        Self {
            pipeline,
            camera,
            last_landmarks: None,
        }
    }
}

impl FrameModel for BlazePoseModel {
    fn estimate_frame(&mut self, frame: &Frame) -> Result<Option<PoseEstimate>, EstimateError> {
        let landmarks = self.pipeline.process(frame)?;
        let pose = landmarks.as_ref().and_then(|landmarks| {
            let intrinsics = self.camera.intrinsics_for(frame.width, frame.height);
            lifting::pose_from_landmarks(landmarks, frame.width, frame.height, &intrinsics)
        });
        self.last_landmarks = landmarks;
        Ok(pose)
    }

    fn detector_calls(&self) -> u64 {
        self.pipeline.detector_calls()
    }
}

/// The BlazePose backend over any frame source.
pub type BlazePoseEstimator<S> = FrameEstimator<S, BlazePoseModel>;
