//! `esfp demo`: the built-in motion through the whole chain, with no data files and no hardware.
//!
//! The procedural clip (reach, wave, raise the right arm) is corrupted with a noise profile as a monocular
//! estimate would be and streamed through the same pipeline as `esfp run` (streaming smoother, retargeter on the
//! command tick, the twin on the simulated clock). The MPJPE of the noisy and of the smoothed skeleton against the clean one shows what smoothing did.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::Serialize;

use crate::config::Config;
use crate::metrics::evaluate;
use crate::motion::procedural::demo_clip;
use crate::noise::{Profile, corrupt};
use crate::pipeline::source::{FollowError, follow_in_twin};
use crate::pipeline::stream::{Hooks, MotionSource, StreamFrame};
use crate::pipeline::{HumanFrame, Motion, RunConfig, RunSummary, TickReport};
use crate::record::{RecordError, Recorder, RecorderSettings, SkeletonSource, finish_run};
use crate::skeleton::Pose;
use crate::smooth::{SmoothError, Smoother, by_name};

/// Smoothers `auto` tries, in order; the first one the registry can build is used (a learned one is skipped while
/// its model is not installed). The learned `hpstm` comes first because it is the project's default smoother: it
/// beats Savitzky–Golay on every evaluation the README names (other performers, other skeletons, real video; the
/// model card's `targets`), not on this clip alone.
pub const PREFERRED_SMOOTHERS: &[&str] = &["hpstm", "savgol"];

/// What the demo did.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// The procedural clip's name.
    pub clip: String,
    /// Frames of the clip that went through the chain (after `max_frames`).
    pub frames: u64,
    /// The noise profile that corrupted the clip (`demo.noise_profile`).
    pub noise_profile: String,
    /// Seed of the noise draw and of randomised smoothers.
    pub seed: u64,
    /// The smoother that ran (the one `auto` picked, if so configured).
    pub smoother: String,
    /// Mean per-joint position error of the noisy input against the clean motion, mm.
    pub mpjpe_noisy_mm: f64,
    /// Mean per-joint position error of the smoothed skeleton against the clean motion, mm.
    pub mpjpe_smoothed_mm: f64,
    /// Frames through smoothing, retargeting, the twin and its replay check, per second of wall time.
    pub pipeline_fps: f64,
    /// Wall time of the streaming run and its check, s.
    pub wall_s: f64,
    /// Where the command log was written.
    pub command_log: PathBuf,
    /// The pipeline's run summary (commands, rejections, reach, latency).
    pub run: RunSummary,
}

/// Why the demo could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DemoError {
    /// `demo.noise_profile` names no profile; the message lists the known ones.
    #[error("demo.noise_profile: {0}")]
    NoiseProfile(String),
    /// `demo.smoother` names a smoother the registry cannot build.
    #[error("demo.smoother: {0}")]
    Smoother(#[from] SmoothError),
    /// `auto` found none of [`PREFERRED_SMOOTHERS`] buildable.
    #[error("none of the smoothers {tried:?} is available")]
    NoSmoother {
        /// The registry names tried, in order.
        tried: Vec<String>,
    },
    /// The streaming run itself failed (command log, twin).
    #[error(transparent)]
    Follow(#[from] FollowError),
    /// The output folder or the JSON summary could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The folder or file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The rerun recording or its report could not be written.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// The configured smoother, or for `auto` the first of [`PREFERRED_SMOOTHERS`] that can be built.
pub fn pick_smoother(name: &str, seed: u64) -> Result<(String, Box<dyn Smoother>), DemoError> {
    if name != "auto" {
        return Ok((name.to_string(), by_name(name, seed)?));
    }
    PREFERRED_SMOOTHERS
        .iter()
        .find_map(|candidate| {
            by_name(candidate, seed)
                .ok()
                .map(|s| (candidate.to_string(), s))
        })
        .ok_or_else(|| DemoError::NoSmoother {
            tried: PREFERRED_SMOOTHERS.iter().map(|s| s.to_string()).collect(),
        })
}

/// What [`run_demo_in`] wrote.
#[derive(Debug, Clone)]
pub struct DemoOutput {
    /// What the demo did (also written as `demo.json`).
    pub report: DemoReport,
    /// The JSON summary, `<dir>/demo.json`.
    pub json_path: PathBuf,
    /// The rerun recording `<dir>/demo.rrd` and its report folder's page, when recording.
    pub recording: Option<(PathBuf, PathBuf)>,
}

/// `esfp demo`: runs the demo into `dir` (created if missing): the command log `demo.gcode`, the summary
/// `demo.json` and, when `record`, the rerun recording `demo.rrd` with its report folder.
pub fn run_demo_in(
    config: &Config,
    dir: &Path,
    max_frames: Option<usize>,
    record: bool,
) -> Result<DemoOutput, DemoError> {
    let write_error = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DemoError::Write { path, source }
    };
    std::fs::create_dir_all(dir).map_err(write_error(dir))?;
    let log_path = dir.join("demo.gcode");
    let json_path = dir.join("demo.json");
    let recorder = if record {
        let settings = RecorderSettings {
            tick_skeleton: SkeletonSource::Smoothed,
            name: "esfp demo".to_string(),
            ..RecorderSettings::default()
        };
        Some(Recorder::create(&dir.join("demo.rrd"), settings)?)
    } else {
        None
    };
    let report = run_demo(config, max_frames, &log_path, recorder.as_ref())?;
    // The report holds strings and numbers only, which JSON always encodes.
    let text = serde_json::to_string_pretty(&report).unwrap_or_default();
    crate::files::write_atomically(&json_path, format!("{text}\n").as_bytes())
        .map_err(write_error(&json_path))?;
    let recording = match recorder {
        Some(recorder) => {
            let path = recorder.path().to_path_buf();
            let summary = serde_json::to_value(&report.run).unwrap_or_default();
            let (_, report_path) = finish_run(recorder, "esfp demo", &summary)?;
            report_path.map(|report_path| (path, report_path))
        }
        None => None,
    };
    Ok(DemoOutput {
        report,
        json_path,
        recording,
    })
}

/// Runs the demo on the first `max_frames` frames of the clip (all when `None`), writing the command log to
/// `log_path`, and the noisy skeletons and every tick into `recorder` when there is one.
pub fn run_demo(
    config: &Config,
    max_frames: Option<usize>,
    log_path: &Path,
    recorder: Option<&Recorder>,
) -> Result<DemoReport, DemoError> {
    let mut clip = demo_clip();
    if let Some(count) = max_frames {
        clip.truncate(count);
    }
    let profile: Profile = config
        .demo
        .noise_profile
        .parse()
        .map_err(DemoError::NoiseProfile)?;
    let noisy = corrupt(&clip.frames, &profile.params(), config.demo.seed);
    let (smoother_name, _) = pick_smoother(&config.demo.smoother, config.demo.seed)?;

    let started = Instant::now();
    // The demo motion is generated in the body frame, which is the human frame of the mapping.
    let motion = Motion {
        fps: clip.fps,
        frames: noisy
            .iter()
            .map(|pose| {
                Some(HumanFrame {
                    joints_in_human: *pose,
                    covariance_in_human_m2: None,
                })
            })
            .collect(),
    };
    let run_config = RunConfig {
        smoother: smoother_name.clone(),
        ..config.run_config()
    };
    // The smoothed skeletons as the pipeline emits them (for the metrics), and the noisy one (what a monocular
    // estimate gives) beside the smoothed one the ticks carry in the recording.
    let mut smoothed_poses: Vec<Pose> = Vec::with_capacity(noisy.len());
    let mut on_frame = |frame: &StreamFrame| {
        if let Some(smoothed) = &frame.frame {
            smoothed_poses.push(smoothed.joints_in_human);
        }
        if let Some(recorder) = recorder {
            crate::pipeline::run::record_frame(recorder, frame, true);
        }
    };
    let mut on_tick = |report: TickReport| {
        if let Some(recorder) = recorder {
            recorder.tick(report);
        }
    };
    let mut hooks = Hooks {
        on_tick: recorder
            .is_some()
            .then_some(&mut on_tick as &mut dyn FnMut(TickReport)),
        on_frame: Some(&mut on_frame),
        on_status: None,
    };
    let outcome = follow_in_twin(
        &mut MotionSource::new(motion),
        &run_config,
        &config.twin.replay_settings(),
        log_path,
        &AtomicBool::new(false),
        &mut hooks,
    )?;
    let wall_s = started.elapsed().as_secs_f64();
    let run = outcome.summary;
    Ok(DemoReport {
        clip: clip.name,
        frames: clip.frames.len() as u64,
        noise_profile: profile.name().to_string(),
        seed: config.demo.seed,
        smoother: smoother_name,
        mpjpe_noisy_mm: evaluate(&noisy, &clip.frames).mpjpe * 1e3,
        mpjpe_smoothed_mm: evaluate(&smoothed_poses, &clip.frames).mpjpe * 1e3,
        pipeline_fps: if wall_s > 0.0 {
            clip.frames.len() as f64 / wall_s
        } else {
            0.0
        },
        wall_s,
        command_log: log_path.to_path_buf(),
        run,
    })
}
