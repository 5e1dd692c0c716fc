//! `esfp run --joints FILE | --video FILE [--realtime] | --images DIR | --camera N [--real PORT] [--json OUT]`:
//! one library call ([`esfp::pipeline::run::execute`]: the streaming pipeline) and the printing.
//!
//! Offline (a file without `--realtime`, no `--real`) the twin is the device and time is simulated, so a run takes
//! as long as the CPU needs and gives the same command log every time. Live (a camera, `--realtime`, `--real`) it
//! runs on the wall clock and shows a one-line status. Every run writes its command log
//! (`t=<s> <line> ; <comment>`), which `esfp twin replay` reproduces.
//!
//! Exit codes: 0 when the input was streamed to its end; non-zero when the input, a model, the camera or a device
//! failed (the message says which, and a safe stop was attempted), the source stalled past `live.stall_stop_s`,
//! or the run was interrupted with Ctrl-C (after the safe stop).

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Args, ValueEnum};
use esfp::arm::session::EndReason;
use esfp::pipeline::RunConfig;
use esfp::pipeline::input::RunInput;
use esfp::pipeline::run::{RunError, RunRequest, execute};
use esfp::pipeline::stream::LiveStatus;
use esfp::record::{RecordTarget, Recorder, RecorderSettings, SkeletonSource};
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
    #[arg(long, value_name = "PORT", value_parser = clap::builder::NonEmptyStringValueParser::new())]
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
    /// Temporal smoother before retargeting (savgol, one-euro, kalman, kalman-rts, particle, none, or the learned
    /// hpstm: `hpstm` waits 31 frames, `hpstm-kN` N + 1); overrides the configuration (default hpstm).
    #[arg(long, value_name = "NAME")]
    pub smoother: Option<String>,
    /// realtime: the arm mirrors the motion in time (lagging where the person is faster than the speed limit);
    /// fit: the whole motion is slowed down once so the arm can trace it. Overrides the configuration.
    #[arg(long, value_enum)]
    pub playback: Option<PlaybackChoice>,
    /// Write a rerun recording while the run goes (default next to the command log, .rrd) and a report folder
    /// next to it.
    #[arg(long, value_name = "FILE.rrd", num_args = 0..=1)]
    pub record: Option<Option<PathBuf>>,
    /// Stream the recording to a running rerun viewer or server while the run goes (default
    /// rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, value_name = "URL", num_args = 0..=1)]
    pub connect: Option<Option<String>>,
    /// Start a rerun viewer (the `rerun` on PATH) and stream the recording to it.
    #[arg(long)]
    pub spawn: bool,
    /// More diagnostics on standard error (-v: debug, -vv: trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count)]
    pub verbose: u8,
}

/// The Ctrl-C flag the run polls; a flag nothing sets when the handlers could not be installed (the warning
/// from [`install_interrupt_handler`] says so).
pub(crate) fn interrupted() -> &'static AtomicBool {
    static NEVER: AtomicBool = AtomicBool::new(false);
    esfp::interrupt::flag().unwrap_or(&NEVER)
}

/// Installs the Ctrl-C handling before any device is opened, so that an interrupt ends in the safe stop.
pub(crate) fn install_interrupt_handler() {
    if let Err(error) = esfp::interrupt::flag() {
        tracing::warn!("{error}: Ctrl-C will end the program without the safe stop");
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

fn log_path_for(args: &RunArgs, input: &RunInput, config: &esfp::config::Config) -> PathBuf {
    if let Some(log) = &args.log {
        return log.clone();
    }
    if let Some(json) = &args.json {
        return json.with_extension("gcode");
    }
    config.record.dir.join(format!("{}.gcode", input.stem()))
}

fn input_of(args: &RunArgs) -> anyhow::Result<RunInput> {
    let frames = &args.frames;
    let source = &frames.source;
    if let Some(path) = &args.joints {
        return Ok(RunInput::Joints(path.clone()));
    }
    if let Some(path) = &source.video {
        return Ok(RunInput::Video {
            path: path.clone(),
            realtime: frames.pacing.realtime,
        });
    }
    if let Some(path) = &source.images {
        return Ok(RunInput::Images(path.clone()));
    }
    if let Some(index) = source.camera {
        return Ok(RunInput::Camera(index));
    }
    anyhow::bail!("give one of --joints, --video, --images or --camera")
}

/// Diagnostics through `tracing`: warnings by default, `-v` debug, `-vv` trace, `RUST_LOG` over both.
pub(crate) fn init_tracing(verbose: u8) {
    let default = match verbose {
        0 => "esfp=info",
        1 => "esfp=debug",
        _ => "esfp=trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .without_time()
        .try_init();
}

/// The one-line live status, refreshed in place on a terminal.
fn print_status(status: &LiveStatus) {
    use std::io::Write;
    let mut err = std::io::stderr();
    let _ = write!(
        err,
        "\r\x1b[2K{:6.1} s  {:5.1} frames/s  latency p95 {:6.1} ms  dropped {:5}  clipped {:5}  arm {}",
        status.elapsed_s,
        status.fps,
        status.latency_ms_p95,
        status.frames_dropped,
        status.clipped,
        status.arm
    );
    let _ = err.flush();
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    init_tracing(args.verbose);
    let input = input_of(&args)?;
    let config = esfp::config::Config::load(args.config.as_deref())?;
    let run_config = load_config(&args)?;
    let log_path = log_path_for(&args, &input, &config);
    install_interrupt_handler();
    let target = RecordTarget {
        file: args.record.as_ref().map(|path| {
            path.clone()
                .unwrap_or_else(|| log_path.with_extension("rrd"))
        }),
        connect: args.connect.as_ref().map(|url| {
            url.clone()
                .unwrap_or_else(|| RecordTarget::DEFAULT_URL.to_string())
        }),
        spawn: args.spawn,
    };
    let input_path = match &input {
        RunInput::Joints(path) => Some(("--joints", path.as_path())),
        RunInput::Video { path, .. } => Some(("--video", path.as_path())),
        RunInput::Images(path) => Some(("--images", path.as_path())),
        _ => None,
    };
    let mut outputs = vec![("--log", log_path.as_path())];
    outputs.extend(args.json.as_deref().map(|json| ("--json", json)));
    outputs.extend(target.file.as_deref().map(|file| ("--record", file)));
    super::exit::distinct_outputs(input_path.as_slice(), &outputs)?;
    // The summary is written after the run: a place it cannot go is found before the arm moves.
    if let Some(json) = &args.json {
        super::exit::check_writable(json)?;
    }
    let recorder = if target.is_empty() {
        None
    } else {
        let settings = RecorderSettings {
            tick_skeleton: if run_config.smoother == "none" {
                SkeletonSource::Raw
            } else {
                SkeletonSource::Smoothed
            },
            name: format!("esfp run {}", input.describe()),
            ..RecorderSettings::default()
        };
        Some(
            Recorder::open(&target, settings)
                .with_context(|| format!("cannot record to {}", target.describe()))?,
        )
    };
    let request = RunRequest {
        input: input.clone(),
        real: args.real.clone(),
        log_path: log_path.clone(),
        max_frames: args.frames.pacing.max_frames,
    };
    let live = input.is_live() || args.real.is_some();
    let show_status =
        live && !args.frames.pacing.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut status = |s: &LiveStatus| print_status(s);
    let on_status: Option<&mut dyn FnMut(&LiveStatus)> =
        if show_status { Some(&mut status) } else { None };
    if live {
        tracing::info!(
            "{} live: the arm follows while the source plays; Ctrl-C stops it safely",
            input.describe()
        );
    }
    let result = execute(
        &request,
        &config,
        &run_config,
        recorder.as_ref(),
        interrupted(),
        on_status,
    )
    .map_err(run_error)?;
    if show_status {
        eprintln!();
    }
    if let Some(problem) = &result.check_problem {
        tracing::warn!("the twin check of the log failed: {problem}");
    }
    let outcome = result.outcome;
    let summary = &outcome.summary;
    let text = serde_json::to_string_pretty(summary)?;
    if let Some(path) = &args.json {
        super::exit::write_atomically(path, &format!("{text}\n"))
            .context("cannot write the summary")?;
    }
    println!("{text}");
    if let Some(recorder) = recorder {
        let (_, report) =
            esfp::record::finish_run(recorder, "esfp run", &serde_json::to_value(summary)?)?;
        tracing::info!(
            "recording {}{}",
            target.describe(),
            report.map_or(String::new(), |r| format!(", report {}", r.display()))
        );
    }
    tracing::info!(
        "{} frames ({} with a pose, {} dropped), {:.1} frames/s, latency p50 {:.1} / p95 {:.1} / max {:.1} ms \
         ({} clock, look-ahead {:.0} ms); {} commands ({} while the source was live), {} lines sent, {} clipped \
         ticks ({:.1}%), {} rejected (E22), {} reach violations; command log {}",
        summary.frames,
        summary.frames_with_pose,
        summary.frames_dropped,
        summary.fps,
        summary.latency_ms_p50,
        summary.latency_ms_p95,
        summary.latency_ms_max,
        if summary.clock == esfp::pipeline::RunClock::Wall {
            "wall"
        } else {
            "simulated"
        },
        summary.lookahead_ms,
        summary.commands,
        summary.commands_while_live,
        summary.lines_sent,
        summary.clipped,
        summary.clipped_share * 100.0,
        summary.rejected_e22,
        summary.reach_violations,
        log_path.display()
    );
    for command in &summary.rejected_commands {
        tracing::warn!("refused (E22): {command}");
    }
    if summary.uncertain_slowed + summary.uncertain_held > 0 {
        tracing::info!(
            "the smoother's covariance slowed the arm on {} tick(s) and held it on {} ({:.1}% of {} ticks)",
            summary.uncertain_slowed,
            summary.uncertain_held,
            (summary.uncertain_slowed + summary.uncertain_held) as f64 * 100.0
                / summary.ticks.max(1) as f64,
            summary.ticks
        );
    }
    if summary.source_stalls > 0 || summary.lost_person_homes > 0 {
        tracing::warn!(
            "the source stalled {} time(s) ({:.1} s held{}); the arm went home {} time(s) with nobody in view",
            summary.source_stalls,
            summary.stall_held_s,
            if summary.stall_stopped {
                ", then stopped and went home"
            } else {
                ""
            },
            summary.lost_person_homes
        );
    }
    let stop = &summary.stop;
    if let Some(why) = &stop.skipped {
        tracing::info!("stop: {why}");
    } else {
        tracing::info!(
            "stop: {} queued target(s) dropped, quick stop {}, returned home {}",
            stop.dropped_queued,
            if stop.quick_stop_sent {
                "sent"
            } else {
                "NOT sent"
            },
            if stop.returned_home { "yes" } else { "no" }
        );
    }
    for problem in &stop.problems {
        tracing::warn!("stop: {problem}");
    }
    use super::exit::{Classified, Exit, session_exit};
    let class = match (&outcome.error, &summary.source_failure) {
        (Some(error), _) => session_exit(error),
        // A source that failed mid-run: an unplugged camera is the device's, a damaged file the input's.
        (None, Some(_)) if matches!(input, RunInput::Camera(_)) => Exit::Device,
        (None, Some(_)) => Exit::Input,
        (None, None) => Exit::Failure,
    };
    match &summary.end {
        // Nobody in the whole input is the user's mistake (the wrong video, the camera pointing elsewhere), not a
        // run to report as done; it was still safe, so the summary and the log above are complete.
        EndReason::Finished if summary.frames_with_pose == 0 => Err(Classified::new(
            Exit::Input,
            format!(
                "no person was found in any of the {} frames of {}: the arm only went home and back",
                summary.frames,
                input.describe()
            ),
        )
        .into()),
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

/// The library's set-up errors with their own types on top, so the exit code follows the cause.
fn run_error(error: RunError) -> anyhow::Error {
    use super::exit::{Classified, Exit};
    match error {
        RunError::Input(esfp::pipeline::input::InputError::Joints(inner)) => inner.into(),
        RunError::Input(esfp::pipeline::input::InputError::Open { name, source }) => {
            use esfp::estimate::source::SourceError;
            if matches!(source, SourceError::Camera { .. }) || name.starts_with("camera") {
                // A camera that is not there is a device problem, named in the message; nothing was sent.
                anyhow::Error::new(Classified::new(
                    Exit::Device,
                    format!("cannot open {name}: {source}; nothing was sent to the arm"),
                ))
            } else {
                // The source's own message names the file or folder.
                anyhow::Error::new(source)
            }
        }
        RunError::Input(inner) => anyhow::Error::new(inner),
        RunError::Sink(inner) => inner.into(),
        RunError::Twin(inner) => {
            anyhow::Error::new(inner).context("the MuJoCo twin could not be built")
        }
        RunError::LogFolder { path, source } => {
            anyhow::Error::new(source).context(super::exit::OutputPath(path))
        }
        other => anyhow::Error::new(other),
    }
}
