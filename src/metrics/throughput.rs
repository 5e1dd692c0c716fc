//! `esfp bench`: end-to-end throughput and measured latency of the streaming pipeline on a video, for a candidate
//! smoother and for the baseline ([`BASELINE_SMOOTHER`]) in the same invocation, so that the ratio between them is
//! meaningful on a loaded machine (BRIEF: compare ratios measured in one run).
//!
//! Each configuration is one full run of [`crate::pipeline::run::execute`], estimation included. Offline the runs
//! go as fast as the CPU allows on the simulated clock; `realtime` plays the video at its own frame rate (newest
//! frame wins), and the numbers are live latency and drops. The load average before and after is reported with
//! them, because a second process on the machine changes every number.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde::Serialize;

use crate::config::Config;
use crate::demo::{DemoError, pick_smoother};
use crate::pipeline::input::RunInput;
use crate::pipeline::run::{RunError, RunRequest, execute};
use crate::pipeline::{RunConfig, RunSummary};
use crate::smooth::SmoothError;

/// The baseline every bench compares against.
pub const BASELINE_SMOOTHER: &str = "savgol";

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchRequest {
    /// The video to run.
    pub video: PathBuf,
    /// Folder of the two command logs (`<stem>.candidate.gcode`, `<stem>.baseline.gcode`); created if missing.
    pub out_dir: PathBuf,
    /// File stem of the command logs.
    pub stem: String,
    /// The smoother to measure; `None`: the configured one, or for `auto` the demo's best available.
    pub smoother: Option<String>,
    /// Play the video at its own frame rate instead of as fast as possible.
    pub realtime: bool,
    /// Only the first N frames.
    pub max_frames: Option<u64>,
}

/// The report of `esfp bench` (its JSON).
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// The video.
    pub video: PathBuf,
    /// Whether it played at its own rate.
    pub realtime: bool,
    /// 1-minute load average before and after (Linux; `None` elsewhere).
    pub load_average_1m: [Option<f64>; 2],
    /// CPUs available to this process.
    pub cpus: usize,
    /// The candidate smoother's run.
    pub candidate: RunSummary,
    /// The baseline's run, same video, same settings otherwise.
    pub baseline: RunSummary,
    /// Candidate frames/s over baseline frames/s.
    pub fps_ratio: f64,
    /// Candidate p95 latency over baseline p95 latency.
    pub latency_p95_ratio: f64,
}

/// Why a bench could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// The candidate smoother's name is not usable (`auto` found nothing).
    #[error(transparent)]
    Pick(#[from] DemoError),
    /// The candidate smoother cannot be built.
    #[error("the smoother to measure is not usable: {0}")]
    Smoother(#[from] SmoothError),
    /// The folder of the command logs cannot be created.
    #[error("cannot create {}: {source}", path.display())]
    OutDir {
        /// The folder.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// One of the two runs could not start.
    #[error("the {label} run could not start: {source}")]
    Run {
        /// `candidate` or `baseline`.
        label: &'static str,
        /// Why.
        source: RunError,
    },
}

/// The 1-minute load average from `/proc/loadavg`, where there is one.
pub fn load_average_1m() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Runs the candidate and then the baseline on `request.video`; `interrupted` ends a run early (its summary says
/// so).
pub fn bench_video(
    request: &BenchRequest,
    config: &Config,
    interrupted: &AtomicBool,
) -> Result<BenchReport, BenchError> {
    let candidate_name = match &request.smoother {
        Some(name) => name.clone(),
        None if config.smoother != "auto" => config.smoother.clone(),
        None => pick_smoother("auto", 0)?.0,
    };
    let candidate_config = RunConfig {
        smoother: candidate_name,
        ..config.run_config()
    };
    candidate_config.build_smoother()?;
    let baseline_config = RunConfig {
        smoother: BASELINE_SMOOTHER.to_string(),
        ..config.run_config()
    };
    std::fs::create_dir_all(&request.out_dir).map_err(|source| BenchError::OutDir {
        path: request.out_dir.clone(),
        source,
    })?;
    let load_before = load_average_1m();
    let one = |run_config: &RunConfig, label: &'static str| -> Result<RunSummary, BenchError> {
        let mut run_config = run_config.clone();
        let (speed, tick) = (
            run_config.retarget.max_speed_mm_s,
            run_config.retarget.tick_s(),
        );
        run_config.session.safety.cover_stream(speed, tick);
        let run = RunRequest {
            input: RunInput::Video {
                path: request.video.clone(),
                realtime: request.realtime,
            },
            real: None,
            log_path: request
                .out_dir
                .join(format!("{}.{label}.gcode", request.stem)),
            max_frames: request.max_frames,
        };
        let result = execute(&run, config, &run_config, None, interrupted, None)
            .map_err(|source| BenchError::Run { label, source })?;
        Ok(result.outcome.summary)
    };
    let candidate = one(&candidate_config, "candidate")?;
    let baseline = one(&baseline_config, "baseline")?;
    Ok(BenchReport {
        video: request.video.clone(),
        realtime: request.realtime,
        load_average_1m: [load_before, load_average_1m()],
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        fps_ratio: candidate.fps / baseline.fps.max(1e-9),
        latency_p95_ratio: candidate.latency_ms_p95 / baseline.latency_ms_p95.max(1e-9),
        candidate,
        baseline,
    })
}
