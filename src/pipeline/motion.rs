//! The motion a run follows: frames of the performer's joints in the human frame (x forward, y left, z up), with
//! the filter's covariances when there are some, and the one rotation from the camera frame into it.

use std::path::Path;

use nalgebra::Matrix3;

use crate::estimate::EstimatedFrame;
use crate::estimate::joints_file::{self, JointsFile};
use crate::pipeline::PipelineError;
use crate::retarget::ArmObservation;
use crate::skeleton::{JOINT_COUNT, Pose};

/// The performer's frame (x forward, y left, z up) from the camera frame (x right, y down, z forward), for a
/// performer standing upright and facing the camera: forward = −z_cam, left = +x_cam, up = −y_cam.
pub fn human_from_camera() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
}

/// One frame of input, already in the human frame.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanFrame {
    /// The joint positions, human frame, m.
    pub joints_in_human: Pose,
    /// Filtered per-joint covariance, human frame, m², when a filter supplies one.
    pub covariance_in_human_m2: Option<Box<[Matrix3<f64>; JOINT_COUNT]>>,
}

impl HumanFrame {
    /// The linear blend of this frame and `other` at `fraction` (0 = this one), joints and covariances; a
    /// covariance only one of them has is kept as it is.
    pub fn blend(&self, other: &HumanFrame, fraction: f64) -> HumanFrame {
        let mix = |x: f64, y: f64| x + (y - x) * fraction;
        HumanFrame {
            joints_in_human: std::array::from_fn(|j| {
                self.joints_in_human[j].zip_map(&other.joints_in_human[j], mix)
            }),
            covariance_in_human_m2: match (
                &self.covariance_in_human_m2,
                &other.covariance_in_human_m2,
            ) {
                (Some(a), Some(b)) => {
                    Some(Box::new(std::array::from_fn(|j| a[j].zip_map(&b[j], mix))))
                }
                (Some(c), None) | (None, Some(c)) => Some(c.clone()),
                (None, None) => None,
            },
        }
    }

    /// What the retargeter sees of this frame.
    pub fn observation(&self) -> ArmObservation<'_> {
        ArmObservation {
            joints_in_human: &self.joints_in_human,
            covariance_in_human_m2: self.covariance_in_human_m2.as_deref(),
        }
    }
}

/// A motion to follow: frames at a fixed rate, `None` where there was no pose.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Motion {
    /// The frame rate, frames per second.
    pub fps: f64,
    /// The frames in order, `None` where no pose was found.
    pub frames: Vec<Option<HumanFrame>>,
}

impl Motion {
    /// Reads a joint file (`esfp estimate`'s or `esfp smooth`'s output, camera frame) into a motion in the human
    /// frame, with the covariances a smoothed file carries.
    pub fn from_joints_file(path: &Path) -> Result<Self, PipelineError> {
        let file = joints_file::read(path)?;
        if file.frames.is_empty() {
            return Err(PipelineError::NoFrames {
                path: path.to_path_buf(),
            });
        }
        let fps = frame_rate(&file).ok_or_else(|| PipelineError::NoFrameRate {
            path: path.to_path_buf(),
        })?;
        let rotation = human_from_camera();
        Ok(Motion {
            fps,
            frames: file
                .frames
                .into_iter()
                .map(|frame| {
                    frame.pose.map(|pose| HumanFrame {
                        joints_in_human: pose.joints_in_camera.map(|j| rotation * j),
                        // A file written by `esfp smooth` carries the smoother's covariance, which the
                        // retargeter's slow/hold gates then see even when the run smooths no more.
                        covariance_in_human_m2: pose
                            .covariance_in_camera_m2
                            .map(|c| Box::new(c.map(|c| rotation * c * rotation.transpose()))),
                    })
                })
                .collect(),
        })
    }

    /// The motion at fractional frame position `position` (frames since the start): the frame there, or between
    /// two frames with a pose their linear blend (joints and covariances), so that ticks faster than the frames
    /// (a slowed playback, a command rate above the frame rate) see a motion that moves at every tick instead of
    /// jumping once per frame. Returns the frame index the position falls in.
    pub fn at(&self, position: f64) -> (usize, std::borrow::Cow<'_, Option<HumanFrame>>) {
        use std::borrow::Cow;
        // Ticks that land on a frame (up to round-off) take it as it is.
        let position = position.max(0.0) + 1e-9;
        let index = position.floor() as usize;
        let fraction = position - index as f64;
        let here = match self.frames.get(index) {
            Some(frame) => frame,
            None => return (index, Cow::Owned(None)),
        };
        let (Some(a), Some(Some(b))) = (here, self.frames.get(index + 1)) else {
            return (index, Cow::Borrowed(here));
        };
        if fraction < 1e-6 {
            return (index, Cow::Borrowed(here));
        }
        (index, Cow::Owned(Some(a.blend(b, fraction))))
    }

    /// The motion's length at its frame rate, s.
    pub fn duration_s(&self) -> f64 {
        self.frames.len() as f64 / self.fps
    }
}

/// A joint file's frame rate: the one it states, else the one its frame times give.
pub fn frame_rate(file: &JointsFile) -> Option<f64> {
    file.meta
        .fps
        .filter(|f| f.is_finite() && *f > 0.0)
        .or_else(|| infer_fps(&file.frames))
}

/// The frame rate the frames' times give, when they give one: none above the rate a file may state, since times
/// that close together are stamps of something else, not of frames.
fn infer_fps(frames: &[EstimatedFrame]) -> Option<f64> {
    let first = frames.first()?.time_s;
    let last = frames.last()?.time_s;
    let span = last - first;
    (frames.len() > 1 && span.is_finite() && span > 0.0)
        .then(|| (frames.len() - 1) as f64 / span)
        .filter(|fps| *fps <= joints_file::MAX_FPS)
}
