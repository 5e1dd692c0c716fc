//! A joint file through the smoothing stage alone (`esfp smooth`): the smoothed joints, and the covariance where the
//! smoother predicts one, into a joint file that `esfp run --joints` and `esfp eval --joints` read like any other.
//!
//! Contract:
//! - The smoother sees what it sees in a run: the joints in the human frame, the file's frames in file order, and a
//!   frame without a pose ends its stream (flushed, then reset), so nothing is smoothed across a gap. The result
//!   goes back to the camera frame.
//! - One output frame per input frame, with its index, time, visibility, score and picture positions; a frame
//!   without a pose stays one.
//! - The covariance is the smoother's, rotated into the camera frame; a method without one keeps the covariance
//!   the input carried, if any (as a run passes it on).
//! - A file faster than 30 fps (its `fps`, else its frame times) is smoothed on a 30 fps resampling, as a run
//!   smooths such a source ([`crate::smooth::rate`]).

use std::time::Instant;

use nalgebra::Matrix3;
use serde::Serialize;

use crate::estimate::joints_file::{JointsFile, JointsMeta};
use crate::estimate::{EstimatedFrame, PoseEstimate};
use crate::pipeline::human_from_camera;
use crate::skeleton::{JOINT_COUNT, Pose};
use crate::smooth::rate::{described_at, smooth_clip_at};
use crate::smooth::{SmoothedFrame, Smoother, WHOLE_STREAM};

/// Why a joint file could not be smoothed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SmoothFileError {
    /// No frame of the file holds a pose: there is nothing to smooth.
    #[error("no frame of the {frames} in the file holds a pose: there is nothing to smooth")]
    NoPose {
        /// Frames in the file.
        frames: usize,
    },
    /// The smoother broke its contract (one output per input, in order).
    #[error("the smoother `{method}` returned {returned} frames for a stretch of {expected}")]
    MethodOutput {
        /// The smoother's setting.
        method: String,
        /// Frames it returned.
        returned: usize,
        /// Frames it was given.
        expected: usize,
    },
}

/// What [`smooth_joints`] did, as `esfp smooth` prints it (and writes with `--json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SmoothSummary {
    /// Frames in the file.
    pub frames: usize,
    /// Frames with a pose.
    pub frames_with_pose: usize,
    /// Runs of consecutive frames with a pose, each smoothed on its own.
    pub stretches: usize,
    /// The smoother and its settings.
    pub smoother: String,
    /// Future frames it waits for; `None` for a method that needs the whole stream.
    pub lookahead_frames: Option<usize>,
    /// Frames written with a covariance.
    pub frames_with_covariance: usize,
    /// Smoothing time per frame with a pose, ms (wall clock, this machine).
    pub ms_per_frame: f64,
}

/// Smooths every stretch of posed frames of `file` with `smoother`, as a run would (see the module's contract).
pub fn smooth_joints<'a>(
    file: &JointsFile,
    smoother: &mut (dyn Smoother + 'a),
) -> Result<(JointsFile, SmoothSummary), SmoothFileError> {
    // No rate known: the frames as they come.
    let fps = crate::pipeline::motion::frame_rate(file).unwrap_or(crate::motion::TARGET_FPS);
    let human_from_camera = human_from_camera();
    let camera_from_human = human_from_camera.transpose();
    let (setting, lookahead) = described_at(smoother, fps);
    let mut frames: Vec<EstimatedFrame> = file.frames.clone();
    let mut stretches = 0;
    let mut frames_with_pose = 0;
    let mut seconds = 0.0;
    let mut start = 0;
    while start < frames.len() {
        if frames[start].pose.is_none() {
            start += 1;
            continue;
        }
        let end = (start..frames.len())
            .find(|&k| frames[k].pose.is_none())
            .unwrap_or(frames.len());
        let joints_in_human: Vec<Pose> = frames[start..end]
            .iter()
            .filter_map(|f| f.pose.as_ref())
            .map(|p| p.joints_in_camera.map(|j| human_from_camera * j))
            .collect();
        let started = Instant::now();
        let smoothed = smooth_clip_at(smoother, &joints_in_human, fps);
        seconds += started.elapsed().as_secs_f64();
        if smoothed.len() != joints_in_human.len()
            || smoothed
                .iter()
                .enumerate()
                .any(|(i, f)| f.index != i as u64)
        {
            return Err(SmoothFileError::MethodOutput {
                method: setting,
                returned: smoothed.len(),
                expected: joints_in_human.len(),
            });
        }
        for (frame, out) in frames[start..end].iter_mut().zip(&smoothed) {
            if let Some(pose) = frame.pose.as_mut() {
                put_back(pose, out, &camera_from_human);
            }
        }
        stretches += 1;
        frames_with_pose += end - start;
        start = end;
    }
    if frames_with_pose == 0 {
        return Err(SmoothFileError::NoPose {
            frames: frames.len(),
        });
    }
    let summary = SmoothSummary {
        frames: frames.len(),
        frames_with_pose,
        stretches,
        smoother: setting.clone(),
        lookahead_frames: (lookahead != WHOLE_STREAM).then_some(lookahead),
        frames_with_covariance: frames
            .iter()
            .filter(|f| {
                f.pose
                    .as_ref()
                    .is_some_and(|p| p.covariance_in_camera_m2.is_some())
            })
            .count(),
        ms_per_frame: seconds * 1e3 / frames_with_pose as f64,
    };
    let source = file.meta.source.as_deref().unwrap_or("a joint file");
    let smoothed = JointsFile {
        meta: JointsMeta {
            fps: file.meta.fps,
            source: Some(format!("{source}, smoothed by {setting}")),
        },
        frames,
    };
    Ok((smoothed, summary))
}

/// Puts one smoothed frame (human frame) back into its estimate (camera frame).
fn put_back(pose: &mut PoseEstimate, smoothed: &SmoothedFrame, camera_from_human: &Matrix3<f64>) {
    pose.joints_in_camera = smoothed.pose.map(|j| camera_from_human * j);
    if let Some(covariance) = &smoothed.covariance {
        let in_camera: [Matrix3<f64>; JOINT_COUNT] =
            covariance.map(|c| camera_from_human * c * camera_from_human.transpose());
        pose.covariance_in_camera_m2 = Some(Box::new(in_camera));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn file(poses: &[Option<f64>]) -> JointsFile {
        JointsFile {
            meta: JointsMeta {
                fps: Some(30.0),
                source: Some("clip.mp4".into()),
            },
            frames: poses
                .iter()
                .enumerate()
                .map(|(i, x)| EstimatedFrame {
                    index: i as u64,
                    time_s: i as f64 / 30.0,
                    pose: x.map(|x| PoseEstimate {
                        joints_in_camera: [Vector3::new(x, 0.1, 3.0); JOINT_COUNT],
                        visibility: [0.5; JOINT_COUNT],
                        joints_in_image_px: None,
                        score: 0.8,
                        covariance_in_camera_m2: None,
                    }),
                })
                .collect(),
        }
    }

    #[test]
    fn a_gap_splits_the_stream_and_frames_keep_their_place() {
        // Jitter of ±1 cm around x = 0 before the gap and x = 1 after it: smoothed together they would pull
        // towards each other.
        let poses: Vec<Option<f64>> = (0..40)
            .map(|i| match i {
                20 => None,
                i if i < 20 => Some(if i % 2 == 0 { 0.01 } else { -0.01 }),
                i => Some(1.0 + if i % 2 == 0 { 0.01 } else { -0.01 }),
            })
            .collect();
        let input = file(&poses);
        let mut smoother = crate::smooth::by_name("savgol", 0).unwrap();
        let (out, summary) = smooth_joints(&input, smoother.as_mut()).unwrap();
        assert_eq!(summary.frames, 40);
        assert_eq!(summary.frames_with_pose, 39);
        assert_eq!(summary.stretches, 2);
        assert_eq!(summary.frames_with_covariance, 0);
        assert!(out.frames[20].pose.is_none());
        for (k, frame) in out.frames.iter().enumerate() {
            assert_eq!(frame.index, k as u64);
            let Some(pose) = &frame.pose else { continue };
            let expected = if k < 20 { 0.0 } else { 1.0 };
            let x = pose.joints_in_camera[0].x;
            // Smoothed: closer to the centre than the ±1 cm input, and never pulled across the gap.
            assert!((x - expected).abs() < 0.01, "frame {k}: x = {x}");
            assert!((pose.joints_in_camera[0].z - 3.0).abs() < 1e-9);
            assert_eq!(pose.visibility, [0.5; JOINT_COUNT]);
            assert_eq!(pose.score, 0.8);
        }
        assert_eq!(
            out.meta.source.as_deref(),
            Some("clip.mp4, smoothed by savgol(15, 3)")
        );
    }

    #[test]
    fn a_file_without_a_pose_is_refused() {
        let mut smoother = crate::smooth::by_name("savgol", 0).unwrap();
        let error = smooth_joints(&file(&[None, None]), smoother.as_mut()).unwrap_err();
        assert!(matches!(error, SmoothFileError::NoPose { frames: 2 }));
    }
}
