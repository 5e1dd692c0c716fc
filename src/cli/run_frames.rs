//! `esfp run --video FILE | --images DIR | --camera N`: frames → BlazePose → smoother → retargeter → twin, through
//! the same pipeline code as `esfp run --joints` (`pipeline::source` feeds it, `pipeline::run_motion` follows).
//!
//! Offline (a file, no `--realtime`) every frame is estimated as fast as the CPU allows, with a progress bar. Live
//! (a camera, or `--realtime`, which plays a file at its own frame rate) the estimator always takes the newest
//! frame and drops the ones it could not keep up with.
//!
//! With `--real PORT` (a file or a folder, not a camera) the input is estimated completely first, then the motion
//! goes through the same session code as `esfp run --joints --real` (`run::follow_on_session`).
//!
//! Exit codes: 0 when every frame was processed (a video with nobody in it succeeds: the arm only goes home, and
//! the run says so); 1 when the input, the models or an output cannot be used, or the run ended early.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use esfp::arm::session::EndReason;
use esfp::config::Config;
use esfp::estimate::blazepose::BlazePose;
use esfp::estimate::source::Frame;
use esfp::estimate::source::{FrameSource, ImageFolderSource, Prefetch, VideoSource, open_camera};
use esfp::estimate::{
    BlazePoseModel, EstimateError, Estimator, FrameEstimator, FrameModel, PoseEstimate,
};
use esfp::pipeline::source::{
    EstimatedMotion, LatestFrame, estimate_motion, follow_in_twin, latency_percentiles_ms,
};
use esfp::pipeline::{RunConfig, RunSummary, TickReport};
use esfp::record::{RecordEvent, Recorder, RecorderSettings, SkeletonSource};
use serde::Serialize;

use crate::cli::run::{RunArgs, install_interrupt_handler, interrupted, load_config};

#[derive(Debug, Args)]
pub struct FrameInputArgs {
    /// A video file (anything FFmpeg reads).
    #[arg(long, value_name = "FILE")]
    pub video: Option<PathBuf>,
    /// A folder of .png/.jpg images, in file-name order.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// A camera index (needs a build with `--features camera`); always live.
    #[arg(long, value_name = "N")]
    pub camera: Option<u32>,
    /// Play a video at its own frame rate, dropping frames the estimator cannot keep up with (as a camera would).
    #[arg(long)]
    pub realtime: bool,
    /// Stop after this many frames (a camera runs until Ctrl-C otherwise).
    #[arg(long, value_name = "N")]
    pub max_frames: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The `--json` summary of a run from frames: the keys of issue 9 first, then what explains them.
#[derive(Debug, Clone, Serialize)]
pub struct FramesRunSummary {
    pub frames: u64,
    pub frames_with_pose: u64,
    /// End-to-end frames per second of wall time: estimation, smoothing, retargeting, the twin and its check.
    pub fps: f64,
    pub commands: u64,
    pub clipped: u64,
    pub rejected_e22: u64,
    pub reach_violations: u64,
    pub max_reach_error_mm: f64,
    /// Frame in → command out, compute only (estimate + smoothing share + retarget/encode/answer), ms.
    pub latency_ms_p50: f64,
    pub latency_ms_p95: f64,
    pub frames_dropped: u64,
    pub source_fps: f64,
    pub estimate_fps: f64,
    pub smoother: String,
    pub wall_s: f64,
    pub command_log: PathBuf,
    pub run: RunSummary,
}

fn source_name(input: &FrameInputArgs) -> String {
    if let Some(video) = &input.video {
        video.display().to_string()
    } else if let Some(images) = &input.images {
        images.display().to_string()
    } else if let Some(index) = input.camera {
        format!("camera {index}")
    } else {
        "input".to_string()
    }
}

/// Opens the input as a frame source: offline sources prefetch, live ones keep only the newest frame.
fn open_source(input: &FrameInputArgs, config: &Config) -> anyhow::Result<Box<dyn FrameSource>> {
    let estimate = &config.estimate;
    if let Some(video) = &input.video {
        let (path, threads) = (video.clone(), estimate.decoder_threads.max(1));
        if input.realtime {
            return Ok(Box::new(LatestFrame::spawn(
                move || VideoSource::open(path, threads),
                true,
            )?));
        }
        return Ok(Box::new(Prefetch::spawn(
            move || VideoSource::open(path, threads),
            estimate.prefetch_frames,
        )?));
    }
    if let Some(folder) = &input.images {
        let (path, fps) = (folder.clone(), estimate.images_fps);
        return Ok(Box::new(Prefetch::spawn(
            move || ImageFolderSource::open(path, fps),
            estimate.prefetch_frames,
        )?));
    }
    if let Some(index) = input.camera {
        return Ok(Box::new(LatestFrame::spawn(
            move || open_camera(index),
            false,
        )?));
    }
    bail!("give one of --joints, --video, --images or --camera")
}

/// A per-frame model that also hands every frame, shrunk, and the 2-D joints found in it to a recording.
///
/// Shrinking is by whole-pixel striding, here on the estimating thread: a copy of a 1280×720 frame per frame
/// would make the writer's queue grow by megabytes a frame whenever it falls behind; a 4× smaller one is cheap to
/// take and small to queue (the writer still resizes it properly to the recording's width).
struct VideoTap<'a, M> {
    inner: M,
    recorder: &'a Recorder,
    max_width_px: u32,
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

/// Estimates the whole input into a motion (progress bar unless quiet); every frame also goes to `recorder`.
pub fn estimate_input(
    input: &FrameInputArgs,
    config: &Config,
    recorder: Option<&Recorder>,
) -> anyhow::Result<EstimatedMotion> {
    let name = source_name(input);
    // Models first: a missing model is reported before any decoding starts.
    let pipeline = BlazePose::from_cache(config.estimate.blazepose())
        .context("the BlazePose models could not be loaded (run scripts/setup)")?;
    let model = BlazePoseModel::new(pipeline, config.estimate.camera_model());
    let source = open_source(input, config).with_context(|| format!("cannot open {name}"))?;
    let total = source
        .frame_count_hint()
        .map(|n| input.max_frames.map_or(n, |m| m.min(n)));
    let mut estimator: Box<dyn Estimator + '_> = match recorder {
        Some(recorder) => Box::new(FrameEstimator::new(
            source,
            VideoTap {
                inner: model,
                recorder,
                max_width_px: 2 * RecorderSettings::default().video_width_px,
            },
        )),
        None => Box::new(FrameEstimator::new(source, model)),
    };
    let progress = if input.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = match total {
            Some(n) => indicatif::ProgressBar::new(n),
            None => indicatif::ProgressBar::new_spinner(),
        };
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{spinner} {pos}/{len} frames [{elapsed_precise}, ETA {eta}] {per_sec}",
        ) {
            bar.set_style(style);
        }
        bar
    };
    let limit = input.max_frames;
    let estimated = estimate_motion(
        estimator.as_mut(),
        config.estimate.images_fps,
        &mut |_, _| progress.inc(1),
        &|done| limit.is_some_and(|m| done >= m) || interrupted().load(Ordering::SeqCst),
    )
    .with_context(|| format!("estimating poses in {name}"))?;
    progress.finish_and_clear();
    if estimated.frames_estimated == 0 {
        bail!("{name}: no frame could be decoded");
    }
    Ok(estimated)
}

/// Smooths an estimated motion and follows it in the twin with `run_config`; the log goes to `log_path`.
pub fn follow_estimated(
    estimated: &EstimatedMotion,
    run_config: &RunConfig,
    config: &Config,
    log_path: &Path,
    recorder: Option<&Recorder>,
) -> anyhow::Result<FramesRunSummary> {
    let started = Instant::now();
    let smoothed = match run_config.build_smoother()? {
        Some(mut smoother) => estimated.motion.smoothed(smoother.as_mut()),
        None => estimated.motion.clone(),
    };
    let smoothing_s = started.elapsed().as_secs_f64();
    // Smoothed above so that its cost is measured on its own; the run follows the smoothed motion as it is.
    let follow_config = RunConfig {
        smoother: "none".to_string(),
        ..run_config.clone()
    };
    let mut hand_over = |report: TickReport| {
        if let Some(recorder) = recorder {
            recorder.tick(report);
        }
    };
    let observer: Option<&mut dyn FnMut(TickReport)> = match recorder {
        Some(recorder) => {
            record_estimates(recorder, estimated);
            Some(&mut hand_over)
        }
        None => None,
    };
    let outcome = follow_in_twin(
        &smoothed,
        &follow_config,
        &config.twin.replay_settings(),
        log_path,
        interrupted(),
        observer,
    )?;
    let downstream_s = started.elapsed().as_secs_f64();
    let run = outcome.summary;
    let frames = estimated.frames_estimated;
    let smoothing_ms_per_frame = smoothing_s * 1e3 / frames.max(1) as f64;
    let (latency_ms_p50, latency_ms_p95) = latency_percentiles_ms(
        &estimated.estimate_ms,
        smoothing_ms_per_frame,
        run.latency_ms_p50,
        run.latency_ms_p95,
    );
    let wall_s = estimated.wall_s + downstream_s;
    Ok(FramesRunSummary {
        frames,
        frames_with_pose: estimated.frames_with_pose,
        fps: frames as f64 / wall_s.max(1e-9),
        commands: run.commands,
        clipped: run.clipped,
        rejected_e22: run.rejected_e22,
        reach_violations: run.reach_violations,
        max_reach_error_mm: run.max_reach_error_mm,
        latency_ms_p50,
        latency_ms_p95,
        frames_dropped: estimated.frames_dropped,
        source_fps: estimated.motion.fps,
        estimate_fps: frames as f64 / estimated.wall_s.max(1e-9),
        smoother: run_config.smoother.clone(),
        wall_s,
        command_log: log_path.to_path_buf(),
        run,
    })
}

/// The estimator's own skeletons and per-frame compute time, beside the smoothed ones the ticks carry.
fn record_estimates(recorder: &Recorder, estimated: &EstimatedMotion) {
    let fps = estimated.motion.fps.max(1e-9);
    for (index, frame) in estimated.motion.frames.iter().enumerate() {
        let t_s = index as f64 / fps;
        if let Some(frame) = frame {
            recorder.send(RecordEvent::Skeletons {
                frame_index: index as u64,
                t_s,
                raw_in_human: Some(Box::new(frame.joints_in_human)),
                smoothed_in_human: None,
                covariance_in_human_m2: None,
            });
        }
        if let Some(&latency_ms) = estimated.estimate_ms.get(index) {
            recorder.send(RecordEvent::StageLatency {
                frame_index: index as u64,
                t_s,
                stage: "estimate",
                latency_ms,
            });
        }
    }
}

fn log_path_for(args: &RunArgs, config: &Config) -> PathBuf {
    if let Some(log) = &args.log {
        return log.clone();
    }
    if let Some(json) = &args.json {
        return json.with_extension("gcode");
    }
    let input = &args.frames;
    let stem = input
        .video
        .as_deref()
        .or(input.images.as_deref())
        .and_then(|p| p.file_stem())
        .and_then(|s| s.to_str())
        .map_or_else(|| "camera".to_string(), str::to_string);
    config.record.dir.join(format!("{stem}.gcode"))
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    if args.real.is_some() && args.frames.camera.is_some() {
        bail!(
            "--real with --camera is not supported: the real arm only follows a motion that was estimated \
             completely first. Record a video, then: esfp run --video FILE --real PORT"
        );
    }
    if args.real.is_some() && args.frames.realtime {
        bail!(
            "--real with --realtime is not supported: with --real the arm's own flow control sets the pace"
        );
    }
    let config = Config::load(args.config.as_deref())?;
    let run_config = load_config(args)?;
    let log_path = log_path_for(args, &config);
    if let Some(parent) = log_path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    install_interrupt_handler();
    let recorder = match &args.record {
        Some(path) => {
            let path = path
                .clone()
                .unwrap_or_else(|| log_path.with_extension("rrd"));
            let settings = RecorderSettings {
                tick_skeleton: if run_config.smoother == "none" {
                    SkeletonSource::Raw
                } else {
                    SkeletonSource::Smoothed
                },
                name: format!("esfp run {}", source_name(&args.frames)),
                ..RecorderSettings::default()
            };
            Some(Recorder::create(&path, settings)?)
        }
        None => None,
    };
    let estimated = estimate_input(&args.frames, &config, recorder.as_ref())?;
    if let Some(port) = args.real.as_deref() {
        // The whole input is estimated before the arm moves, so an estimator stall or a bad frame late in the
        // video can never leave the arm half-way through a stream; from here on it is the `--joints` path.
        if let Some(recorder) = &recorder {
            record_estimates(recorder, &estimated);
        }
        eprintln!(
            "esfp run: estimated {} frames ({} with a pose) at {:.1} frames/s; now following them on {port}",
            estimated.frames_estimated,
            estimated.frames_with_pose,
            estimated.frames_estimated as f64 / estimated.wall_s.max(1e-9)
        );
        if estimated.frames_with_pose == 0 {
            eprintln!(
                "esfp run: no person was found in any frame: the arm only goes home and back"
            );
        }
        return crate::cli::run::follow_on_session(
            &estimated.motion,
            &run_config,
            Some(port),
            &log_path,
            args.json.as_deref(),
            recorder,
        );
    }
    let summary = follow_estimated(
        &estimated,
        &run_config,
        &config,
        &log_path,
        recorder.as_ref(),
    )?;
    if let Some(recorder) = recorder {
        let recording = recorder.path().to_path_buf();
        let (_, report) =
            esfp::record::finish_run(recorder, "esfp run", &serde_json::to_value(&summary)?)?;
        eprintln!(
            "esfp run: recording {}, report {}",
            recording.display(),
            report.display()
        );
    }
    let text = serde_json::to_string_pretty(&summary)?;
    if let Some(path) = &args.json {
        std::fs::write(path, format!("{text}\n"))
            .with_context(|| format!("cannot write the summary {}", path.display()))?;
    }
    println!("{text}");
    if summary.frames_with_pose == 0 {
        eprintln!(
            "esfp run: no person was found in any of the {} frames: the arm only went home and back",
            summary.frames
        );
    }
    eprintln!(
        "esfp run: {} frames ({} with a pose, {} dropped), {:.1} frames/s end to end, latency p50 {:.1} ms / p95 \
         {:.1} ms; {} commands, {} clipped ticks, {} rejected (E22), {} reach violations; command log {}",
        summary.frames,
        summary.frames_with_pose,
        summary.frames_dropped,
        summary.fps,
        summary.latency_ms_p50,
        summary.latency_ms_p95,
        summary.commands,
        summary.clipped,
        summary.rejected_e22,
        summary.reach_violations,
        log_path.display()
    );
    match &summary.run.end {
        EndReason::Finished => Ok(()),
        EndReason::Interrupted => bail!("interrupted (Ctrl-C)"),
        EndReason::Error(message) => bail!("the run ended early: {message}"),
        other => bail!("the run ended early: {other:?}"),
    }
}
