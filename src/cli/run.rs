//! `esfp run --joints FILE [--real PORT] [--json OUT]`: a joint file → retargeter → the twin (and the real arm).
//!
//! Offline (no `--real`) the twin is the device and time is simulated, so a run takes as long as the CPU needs.
//! With `--real PORT` the serial device drives the flow control on the wall clock and the twin mirrors every
//! line. Every run writes its command log (`t=<s> <line> ; <comment>`), which `esfp twin replay` reproduces.
//!
//! Exit codes: 0 when the motion was streamed to the end; 1 when the input or a device failed (the message says
//! which, and a safe stop was attempted), or the run was interrupted with Ctrl-C (after the safe stop).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::{Args, ValueEnum};
use esfp::arm::link::{RecorderSink, SerialSink};
use esfp::arm::session::{Clock, EndReason, Session};
use esfp::pipeline::{
    Motion, RunConfig, TickReport, check_log_with_twin, run_motion_observed, twin_sink,
};
use esfp::record::{Recorder, RecorderSettings, SkeletonSource, default_recording_path};
use esfp::retarget::{HumanArm, RobotFromHuman};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ArmChoice {
    Right,
    Left,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CalibrationChoice {
    /// Side mounting of the reference system: robot = (h_x, h_z, −h_y).
    Side,
    /// The arm faces the performer and mirrors them: robot = (h_x, −h_y, h_z).
    Mirror,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlaybackChoice {
    /// One second of motion per second.
    Realtime,
    /// Slowed down until the arm's speed limit can follow it.
    Fit,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["joints", "video", "images", "camera"])))]
pub struct RunArgs {
    /// A joint file written by `esfp estimate` (.json or .csv).
    #[arg(long, value_name = "FILE")]
    pub joints: Option<PathBuf>,
    #[command(flatten)]
    pub frames: crate::cli::run_frames::FrameInputArgs,
    /// Also drive the real arm on this serial port (115200 baud), e.g. /dev/ttyACM0; the twin keeps mirroring.
    #[arg(long, value_name = "PORT")]
    pub real: Option<String>,
    /// Write the run summary as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// The command log to write (default: next to --json as .gcode, else recordings/<joints name>.gcode).
    #[arg(long, value_name = "FILE.gcode")]
    pub log: Option<PathBuf>,
    /// The configuration file (`esfp config default` prints one; every key optional).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Commands per second (1–60); overrides the configuration.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Which of the performer's arms drives the robot; overrides the configuration.
    #[arg(long, value_enum)]
    pub arm: Option<ArmChoice>,
    /// How the robot is mounted relative to the performer; overrides the configuration.
    #[arg(long, value_enum)]
    pub calibration: Option<CalibrationChoice>,
    /// Temporal smoother before retargeting (savgol, one-euro, kalman, kalman-rts, particle, or none);
    /// overrides the configuration (default savgol).
    #[arg(long, value_name = "NAME")]
    pub smoother: Option<String>,
    /// realtime: the arm mirrors the motion in time (lagging where the person is faster than the speed limit);
    /// fit: the whole motion is slowed down once so the arm can trace it. Overrides the configuration.
    #[arg(long, value_enum)]
    pub playback: Option<PlaybackChoice>,
    /// Write a rerun recording (default recordings/<joints name>.rrd) and a report folder next to it.
    #[arg(long, value_name = "FILE.rrd", num_args = 0..=1)]
    pub record: Option<Option<PathBuf>>,
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

pub(crate) fn interrupted() -> &'static AtomicBool {
    &INTERRUPTED
}

extern "C" fn on_sigint(_signal: libc::c_int) {
    // Only an atomic store: the one thing that is safe inside a signal handler.
    INTERRUPTED.store(true, Ordering::SeqCst);
}

pub(crate) fn install_interrupt_handler() {
    let handler: extern "C" fn(libc::c_int) = on_sigint;
    // SAFETY: the handler only performs an atomic store, which is async-signal-safe; it is installed once, before
    // any device is opened, and replaces the default action (terminate) so that the run can stop the arm.
    unsafe {
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        libc::signal(libc::SIGTERM, handler as libc::sighandler_t);
    }
}

pub(crate) fn load_config(args: &RunArgs) -> anyhow::Result<RunConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| {
                super::exit::Classified::new(
                    super::exit::Exit::Input,
                    format!("cannot read the configuration {}", path.display()),
                )
            })?;
            esfp::config::Config::from_toml(&text, path)?.run_config()
        }
        None => RunConfig::default(),
    };
    if let Some(smoother) = &args.smoother {
        config.smoother = smoother.clone();
    }
    if let Some(playback) = args.playback {
        config.playback = match playback {
            PlaybackChoice::Realtime => esfp::pipeline::Playback::Realtime,
            PlaybackChoice::Fit => esfp::pipeline::Playback::Fit,
        };
    }
    if let Some(rate) = args.rate {
        config.retarget.command_rate_hz = rate;
    }
    if let Some(arm) = args.arm {
        config.retarget.arm = match arm {
            ArmChoice::Right => HumanArm::Right,
            ArmChoice::Left => HumanArm::Left,
        };
    }
    if let Some(calibration) = args.calibration {
        config.retarget.calibration.robot_from_human = match calibration {
            CalibrationChoice::Side => RobotFromHuman::Side,
            CalibrationChoice::Mirror => RobotFromHuman::Mirror,
        };
    }
    config
        .retarget
        .validate()
        .with_context(|| match &args.config {
            Some(path) => format!("the run configuration {} is not usable", path.display()),
            None => "the run settings are not usable".to_string(),
        })?;
    config
        .build_smoother()
        .context("the smoother setting is not usable")?;
    // The safety gate must let the configured stream through; it still bounds every line at that speed.
    let (speed, tick) = (config.retarget.max_speed_mm_s, config.retarget.tick_s());
    config.session.safety.cover_stream(speed, tick);
    Ok(config)
}

fn default_log_path(args: &RunArgs) -> PathBuf {
    if let Some(json) = &args.json {
        return json.with_extension("gcode");
    }
    let stem = args
        .joints
        .as_deref()
        .and_then(|p| p.file_stem())
        .and_then(|s| s.to_str())
        .unwrap_or("run");
    PathBuf::from("recordings").join(format!("{stem}.gcode"))
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let Some(joints) = args.joints.clone() else {
        return crate::cli::run_frames::run(&args);
    };
    let config = load_config(&args)?;
    let motion = Motion::from_joints_file(&joints)?;
    let log_path = args.log.clone().unwrap_or_else(|| default_log_path(&args));
    let recorder = match &args.record {
        Some(path) => {
            let stem = joints.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
            let path = path.clone().unwrap_or_else(|| default_recording_path(stem));
            let settings = RecorderSettings {
                tick_skeleton: if config.smoother == "none" {
                    SkeletonSource::Raw
                } else {
                    SkeletonSource::Smoothed
                },
                ..RecorderSettings::default()
            };
            Some(Recorder::create(&path, settings)?)
        }
        None => None,
    };
    follow_on_session(
        &motion,
        &config,
        args.real.as_deref(),
        &log_path,
        args.json.as_deref(),
        recorder,
    )
}

/// Follows a whole motion (its smoother from `config`) in the twin, or on the real arm at `real` with the twin
/// mirroring, writes the command log, the summary and the recording, and reports; the exit says how it ended.
/// `esfp run --joints` and `esfp run --video/--images --real` end here.
pub fn follow_on_session(
    motion: &Motion,
    config: &RunConfig,
    real: Option<&str>,
    log_path: &Path,
    json: Option<&Path>,
    recorder: Option<Recorder>,
) -> anyhow::Result<()> {
    if let Some(parent) = log_path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| super::exit::OutputPath(parent.to_path_buf()))?;
    }
    let command_log = RecorderSink::create(log_path)?;
    let twin = twin_sink().context("the MuJoCo twin could not be built")?;
    install_interrupt_handler();

    let mut session = match real {
        Some(port) => {
            let serial = SerialSink::open(port)?;
            eprintln!("esfp run: streaming to the arm on {port}; the twin mirrors every line");
            Session::new(
                config.session.clone(),
                Box::new(serial),
                vec![twin, Box::new(command_log)],
                Clock::wall(),
            )
        }
        None => Session::new(
            config.session.clone(),
            twin,
            vec![Box::new(command_log)],
            Clock::simulated(),
        ),
    };
    let mut hand_over = |report: TickReport| {
        if let Some(recorder) = &recorder {
            recorder.tick(report);
        }
    };
    let observer: Option<&mut dyn FnMut(TickReport)> = if recorder.is_some() {
        Some(&mut hand_over)
    } else {
        None
    };
    let mut outcome = run_motion_observed(motion, config, &mut session, &INTERRUPTED, observer);
    drop(session);
    // The reach numbers are the twin replay's own check of the log just written, so `esfp twin replay` on that
    // log reports the same.
    match check_log_with_twin(log_path) {
        Ok(report) => outcome.summary.apply_twin_check(&report),
        Err(error) => eprintln!("esfp run: warning: the twin check of the log failed: {error:#}"),
    }
    let summary = &outcome.summary;
    let text = serde_json::to_string_pretty(summary)?;
    if let Some(path) = json {
        super::exit::write_atomically(path, &format!("{text}\n"))
            .context("cannot write the summary")?;
    }
    println!("{text}");
    if let Some(recorder) = recorder {
        let recording = recorder.path().to_path_buf();
        let (_, report) =
            esfp::record::finish_run(recorder, "esfp run", &serde_json::to_value(summary)?)?;
        eprintln!(
            "esfp run: recording {}, report {}",
            recording.display(),
            report.display()
        );
    }
    eprintln!(
        "esfp run: {} frames ({} with a pose), {} commands, {} lines sent, {} clipped ticks ({:.1}%), \
         {} rejected (E22); command log {}",
        summary.frames,
        summary.frames_with_pose,
        summary.commands,
        summary.lines_sent,
        summary.clipped,
        summary.clipped_share * 100.0,
        summary.rejected_e22,
        log_path.display()
    );
    for command in &summary.rejected_commands {
        eprintln!("esfp run: refused (E22): {command}");
    }
    if summary.frames_with_pose == 0 {
        eprintln!("esfp run: no frame had a person: the arm only went home and back");
    }
    let stop = &summary.stop;
    eprintln!(
        "esfp run: stop: {} queued target(s) dropped, quick stop {}, returned home {}",
        stop.dropped_queued,
        if stop.quick_stop_sent {
            "sent"
        } else {
            "NOT sent"
        },
        if stop.returned_home { "yes" } else { "no" }
    );
    for problem in &stop.problems {
        eprintln!("esfp run: stop: {problem}");
    }
    use super::exit::{Classified, Exit, session_exit};
    let class = outcome.error.as_ref().map_or(Exit::Failure, session_exit);
    match &summary.end {
        EndReason::Finished => Ok(()),
        EndReason::Interrupted => Err(Classified::new(
            Exit::Interrupted,
            "interrupted (Ctrl-C); the arm was stopped as reported above",
        )
        .into()),
        EndReason::Error(message) => {
            Err(Classified::new(class, format!("the run ended early: {message}")).into())
        }
        other => Err(Classified::new(class, format!("the run ended early: {other:?}")).into()),
    }
}
