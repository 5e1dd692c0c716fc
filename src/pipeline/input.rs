//! The inputs of `esfp run` as pipeline sources: a joint file, a video (offline or paced with `--realtime`), an
//! image folder, a camera. Models are loaded and the input opened here, before the arm is touched, so that a
//! missing model, file or camera fails before any command is sent.

use std::path::PathBuf;

use crate::config::Config;
use crate::estimate::blazepose::{BlazePose, BlazePoseError};
use crate::estimate::source::{
    Frame, ImageFolderSource, Prefetch, SourceError, VideoSource, open_camera,
};
use crate::estimate::{BlazePoseModel, EstimateError, FrameModel, PoseEstimate};
use crate::pipeline::source::{EstimatingSource, Frames, LatestFrame};
use crate::pipeline::stream::{MotionSource, PoseSource};
use crate::pipeline::{Motion, PipelineError};
use crate::record::{RecordEvent, Recorder};

/// What a run follows.
#[derive(Debug, Clone, PartialEq)]
pub enum RunInput {
    /// A joint file written by `esfp estimate` (camera frame).
    Joints(PathBuf),
    /// A video file; `realtime` plays it at its own frame rate, newest frame winning (as a camera would).
    Video {
        /// The video file.
        path: PathBuf,
        /// Whether to pace the video on the wall clock at its own frame rate.
        realtime: bool,
    },
    /// A folder of images in file-name order, at the configuration's `estimate.images_fps`.
    Images(PathBuf),
    /// A camera by index (needs the `camera` feature); always live.
    Camera(u32),
}

impl RunInput {
    /// The input in words (messages, the recording's name).
    pub fn describe(&self) -> String {
        match self {
            RunInput::Joints(path) | RunInput::Images(path) | RunInput::Video { path, .. } => {
                path.display().to_string()
            }
            RunInput::Camera(index) => format!("camera {index}"),
        }
    }

    /// Whether frames arrive on the wall clock (a camera, a paced video).
    pub fn is_live(&self) -> bool {
        matches!(
            self,
            RunInput::Camera(_) | RunInput::Video { realtime: true, .. }
        )
    }

    /// A file-name stem for default outputs.
    pub fn stem(&self) -> String {
        match self {
            RunInput::Joints(path) | RunInput::Images(path) | RunInput::Video { path, .. } => path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("run")
                .to_string(),
            RunInput::Camera(index) => format!("camera{index}"),
        }
    }
}

/// Why an input could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputError {
    /// The BlazePose models could not be loaded.
    #[error("the BlazePose models could not be loaded (run scripts/setup): {0}")]
    Models(#[source] BlazePoseError),
    /// The video, image folder or camera could not be opened.
    #[error("cannot open {name}: {source}")]
    Open {
        /// The input in words (see [`RunInput::describe`]).
        name: String,
        /// Why the source failed to open.
        #[source]
        source: SourceError,
    },
    /// The joint file could not be read.
    #[error(transparent)]
    Joints(#[from] PipelineError),
}

/// A per-frame model that also hands every frame, shrunk, and the 2-D joints found in it to a recording.
///
/// Shrinking is by whole-pixel striding, here on the estimating thread: a copy of a 1280×720 frame per frame
/// would make the writer's queue grow by megabytes a frame whenever it falls behind; a 4× smaller one is cheap to
/// take and small to queue (the writer still resizes it properly to the recording's width).
pub struct VideoTap<'a, M> {
    /// The model that estimates the pose.
    pub inner: M,
    /// The recording that receives the shrunk frames and their 2-D joints.
    pub recorder: &'a Recorder,
    /// The widest a shrunk frame may be, pixels.
    pub max_width_px: u32,
}

impl<M: FrameModel> FrameModel for VideoTap<'_, M> {
    fn estimate_frame(&mut self, frame: &Frame) -> Result<Option<PoseEstimate>, EstimateError> {
        let pose = self.inner.estimate_frame(frame)?;
        let stride = frame.width.div_ceil(self.max_width_px.max(1)).max(1);
        let (width, height) = (frame.width / stride, frame.height / stride);
        let expected = frame.width as usize * frame.height as usize * 3;
        if width > 0 && height > 0 && frame.rgb.len() >= expected {
            let mut rgb = Vec::with_capacity(width as usize * height as usize * 3);
            for row in 0..height {
                let source_row = (row * stride) as usize * frame.width as usize;
                for column in 0..width {
                    let at = (source_row + (column * stride) as usize) * 3;
                    rgb.extend_from_slice(&frame.rgb[at..at + 3]);
                }
            }
            let joints_in_image_px =
                pose.as_ref()
                    .and_then(|p| p.joints_in_image_px)
                    .map(|joints| {
                        Box::new(
                            joints.map(|[x, y]| [x / f64::from(stride), y / f64::from(stride)]),
                        )
                    });
            self.recorder.send(RecordEvent::Video {
                frame_index: frame.index,
                t_s: frame.time_s,
                width,
                height,
                rgb,
                joints_in_image_px,
            });
        }
        Ok(pose)
    }

    fn detector_calls(&self) -> u64 {
        self.inner.detector_calls()
    }
}

/// Opens `input` as a pipeline source (models first, then the input), at most `max_frames` frames of a frame
/// input; frames also go to `recorder` when there is one. Nothing is read before the pipeline starts it.
pub fn open_input<'a>(
    input: &RunInput,
    config: &Config,
    max_frames: Option<u64>,
    recorder: Option<&'a Recorder>,
) -> Result<Box<dyn PoseSource + 'a>, InputError> {
    let estimate = &config.estimate;
    if let RunInput::Joints(path) = input {
        return open_joints(path, max_frames);
    }
    // Models first: a missing model is reported before any decoding starts.
    let pipeline = BlazePose::from_cache(estimate.blazepose()).map_err(InputError::Models)?;
    let model = BlazePoseModel::new(pipeline, estimate.camera_model());
    let name = input.describe();
    let open_error = |source| InputError::Open {
        name: name.clone(),
        source,
    };
    let frames = match input {
        RunInput::Video { path, realtime } => {
            let (path, threads) = (path.clone(), estimate.decoder_threads.max(1));
            if *realtime {
                Frames::Live(
                    LatestFrame::spawn(move || VideoSource::open(path, threads), true)
                        .map_err(open_error)?,
                )
            } else {
                Frames::Buffered(Box::new(
                    Prefetch::spawn(
                        move || VideoSource::open(path, threads),
                        estimate.prefetch_frames,
                    )
                    .map_err(open_error)?,
                ))
            }
        }
        RunInput::Images(folder) => {
            let (path, fps) = (folder.clone(), estimate.images_fps);
            Frames::Buffered(Box::new(
                Prefetch::spawn(
                    move || ImageFolderSource::open(path, fps),
                    estimate.prefetch_frames,
                )
                .map_err(open_error)?,
            ))
        }
        RunInput::Camera(index) => {
            let index = *index;
            Frames::Live(LatestFrame::spawn(move || open_camera(index), false).map_err(open_error)?)
        }
        RunInput::Joints(path) => return open_joints(path, max_frames),
    };
    Ok(match recorder {
        Some(recorder) => Box::new(EstimatingSource::new(
            frames,
            VideoTap {
                inner: model,
                recorder,
                max_width_px: 2 * crate::record::RecorderSettings::default().video_width_px,
            },
            estimate.images_fps,
            max_frames,
        )),
        None => Box::new(EstimatingSource::new(
            frames,
            model,
            estimate.images_fps,
            max_frames,
        )),
    })
}

fn open_joints<'a>(
    path: &std::path::Path,
    max_frames: Option<u64>,
) -> Result<Box<dyn PoseSource + 'a>, InputError> {
    let mut motion = Motion::from_joints_file(path)?;
    if let Some(limit) = max_frames {
        motion
            .frames
            .truncate(usize::try_from(limit).unwrap_or(usize::MAX));
    }
    Ok(Box::new(MotionSource::new(motion)))
}
