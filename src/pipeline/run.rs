//! `esfp run` as one library call: open the input (models, file or camera) before the arm is touched, build the
//! session (the twin on the simulated clock offline; the twin on the wall clock for a live source; the serial arm
//! with the twin mirroring every line for `--real`), stream the input through it ([`super::run_source`]), then
//! check the command log in a fresh twin. The CLI parses arguments and prints; everything else is here.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use crate::arm::link::{RecorderSink, SerialSink, Sink, SinkError};
use crate::arm::session::{Clock, Session};
use crate::config::Config;
use crate::pipeline::input::{InputError, RunInput, open_input};
use crate::pipeline::stream::{Hooks, LiveStatus, StreamFrame};
use crate::pipeline::{
    PipelineError, RunConfig, RunOutcome, TickReport, check_log_with_twin, run_source, twin_sink,
};
use crate::record::{RecordEvent, Recorder};
use crate::twin::TwinError;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRequest {
    /// The input to follow.
    pub input: RunInput,
    /// Stream to the real arm on this serial port (the twin mirrors every line).
    pub real: Option<String>,
    /// The command log to write.
    pub log_path: PathBuf,
    /// At most this many frames of the input.
    pub max_frames: Option<u64>,
}

/// Why a run could not be set up (a run that started and failed reports in its summary instead).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The input could not be opened.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The folder for the command log could not be created.
    #[error("cannot create the folder {} for the command log: {source}", path.display())]
    LogFolder {
        /// The folder.
        path: PathBuf,
        /// Why it could not be created.
        #[source]
        source: std::io::Error,
    },
    /// The command log could not be created, or the serial port could not be opened.
    #[error(transparent)]
    Sink(#[from] SinkError),
    /// The MuJoCo twin could not be built.
    #[error("the MuJoCo twin could not be built: {0}")]
    Twin(#[source] TwinError),
    /// The twin's check of the command log could not run.
    #[error(transparent)]
    Check(#[from] PipelineError),
}

/// What a run did, and whether the twin check of its log could run.
#[derive(Debug)]
pub struct RunResult {
    /// What the run did: its summary, tracking and retargeting numbers.
    pub outcome: RunOutcome,
    /// Why the twin's replay check of the log failed, if it did (the reach numbers are then the run's own).
    pub check_problem: Option<String>,
}

/// Runs `request`: see the module documentation. `on_status` gets the one-line status of a live run a few times
/// a second; `recorder` gets every tick, every frame's skeleton and (from the estimator) the video.
pub fn execute(
    request: &RunRequest,
    config: &Config,
    run_config: &RunConfig,
    recorder: Option<&Recorder>,
    interrupted: &AtomicBool,
    on_status: Option<&mut dyn FnMut(&LiveStatus)>,
) -> Result<RunResult, RunError> {
    let mut source = open_input(&request.input, config, request.max_frames, recorder)?;
    if let Some(parent) = request
        .log_path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
    {
        std::fs::create_dir_all(parent).map_err(|source| RunError::LogFolder {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    let command_log = RecorderSink::create(&request.log_path)?;
    let twin = twin_sink().map_err(RunError::Twin)?;
    let mut session = match &request.real {
        Some(port) => {
            let serial = SerialSink::open(port)?;
            tracing::info!("streaming to the arm on {port}; the twin mirrors every line");
            Session::new(
                run_config.session.clone(),
                Box::new(serial),
                vec![twin, Box::new(command_log) as Box<dyn Sink>],
                Clock::wall(),
            )
        }
        None => Session::new(
            run_config.session.clone(),
            twin,
            vec![Box::new(command_log)],
            if request.input.is_live() {
                Clock::wall()
            } else {
                Clock::simulated()
            },
        ),
    };
    let started = Instant::now();
    let mut on_tick = move |report: TickReport| {
        if let Some(recorder) = recorder {
            recorder.tick(report);
        }
    };
    // Without a smoother the ticks carry the estimator's own skeleton already: sending it again would draw every
    // frame twice.
    let ticks_carry_raw = run_config.smoother == "none";
    let mut on_frame = move |frame: &StreamFrame| {
        if let Some(recorder) = recorder {
            record_frame(recorder, frame, !ticks_carry_raw);
        }
    };
    let wants_status = on_status.is_some();
    let mut on_status = on_status;
    let mut forward_status = |status: &LiveStatus| {
        if let Some(on_status) = on_status.as_mut() {
            on_status(status);
        }
    };
    let mut hooks = Hooks {
        on_tick: recorder
            .is_some()
            .then_some(&mut on_tick as &mut dyn FnMut(TickReport)),
        on_frame: recorder
            .is_some()
            .then_some(&mut on_frame as &mut dyn FnMut(&StreamFrame)),
        on_status: wants_status.then_some(&mut forward_status as &mut dyn FnMut(&LiveStatus)),
    };
    let mut outcome = run_source(
        source.as_mut(),
        run_config,
        &mut session,
        interrupted,
        &mut hooks,
    );
    drop(session);
    drop(source);
    // The reach numbers are the twin replay's own check of the log just written, so `esfp twin replay` on that
    // log reports the same.
    let check_problem = match check_log_with_twin_settings(&request.log_path, config) {
        Ok(report) => {
            outcome.summary.apply_twin_check(&report);
            None
        }
        Err(error) => Some(error.to_string()),
    };
    let summary = &mut outcome.summary;
    summary.total_wall_s = started.elapsed().as_secs_f64();
    summary.fps = summary.frames as f64 / summary.total_wall_s.max(1e-9);
    Ok(RunResult {
        outcome,
        check_problem,
    })
}

fn check_log_with_twin_settings(
    path: &Path,
    config: &Config,
) -> Result<crate::twin::replay::ReplayReport, PipelineError> {
    let settings = config.twin.replay_settings();
    if settings == crate::twin::replay::ReplaySettings::default() {
        return check_log_with_twin(path);
    }
    let lines = crate::twin::replay::read_log(path)?;
    let twin = crate::twin::Twin::default_arm()?;
    Ok(crate::twin::replay::replay(&lines, twin, &settings))
}

/// The estimator's own skeleton and compute time of a frame, beside the smoothed one the ticks carry.
pub(crate) fn record_frame(recorder: &Recorder, frame: &StreamFrame, with_raw: bool) {
    if let Some(raw) = frame.raw.as_ref().filter(|_| with_raw) {
        recorder.send(RecordEvent::Skeletons {
            frame_index: frame.index,
            t_s: frame.time_s,
            raw_in_human: Some(Box::new(raw.joints_in_human)),
            smoothed_in_human: None,
            covariance_in_human_m2: None,
        });
    }
    if frame.estimate_ms > 0.0 {
        recorder.send(RecordEvent::StageLatency {
            frame_index: frame.index,
            t_s: frame.time_s,
            stage: "estimate",
            latency_ms: frame.estimate_ms,
        });
    }
}
