//! The wiring: joints → retargeter → command stream → sinks, and the run summary.
//!
//! One place for `esfp run`: offline (simulated clock, the twin as the device) and against a serial device (wall
//! clock, the twin mirroring every line). Frames are sampled at the command rate: each tick takes the newest
//! frame at or before its time, so a 30 fps file drives a 60 Hz stream without inventing motion.

pub mod input;
pub mod run;
pub mod source;
pub mod stream;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::arm::emulator::{Emulator, EmulatorConfig};
use crate::arm::kinematics::Kinematics;
use crate::arm::link::{EmulatorSink, Sink};
use crate::arm::session::{
    ArmIdentity, EndReason, Session, SessionConfig, SessionError, StopReport,
};
use crate::arm::stream::StreamEvent;
use crate::estimate::EstimatedFrame;
use crate::estimate::joints_file::{self, JointsFileError};
use crate::retarget::{ArmObservation, RetargetConfig, RetargetStats, Retargeter, Tick};
use crate::skeleton::{JOINT_COUNT, Pose};
use crate::smooth::Smoother;
use crate::twin::replay::{ReplayError, ReplayReport, ReplaySettings, read_log, replay};
use crate::twin::{Twin, TwinError};

/// The performer's frame (x forward, y left, z up) from the camera frame (x right, y down, z forward), for a
/// performer standing upright and facing the camera: forward = −z_cam, left = +x_cam, up = −y_cam.
pub fn human_from_camera() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
}

/// One frame of input, already in the human frame.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanFrame {
    pub joints_in_human: Pose,
    /// Filtered per-joint covariance, human frame, m², when a filter supplies one.
    pub covariance_in_human_m2: Option<Box<[Matrix3<f64>; JOINT_COUNT]>>,
}

impl HumanFrame {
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
    pub fps: f64,
    pub frames: Vec<Option<HumanFrame>>,
}

impl Motion {
    /// Joints in the camera frame (a joint file) → the human frame.
    pub fn from_camera_frames(fps: f64, frames: impl IntoIterator<Item = Option<Pose>>) -> Self {
        let rotation = human_from_camera();
        Motion {
            fps,
            frames: frames
                .into_iter()
                .map(|pose| {
                    pose.map(|joints_in_camera| HumanFrame {
                        joints_in_human: joints_in_camera.map(|j| rotation * j),
                        covariance_in_human_m2: None,
                    })
                })
                .collect(),
        }
    }

    /// Reads a joint file (`esfp estimate`'s output, camera frame) into a motion in the human frame.
    pub fn from_joints_file(path: &Path) -> Result<Self, PipelineError> {
        let file = joints_file::read(path)?;
        if file.frames.is_empty() {
            return Err(PipelineError::NoFrames {
                path: path.to_path_buf(),
            });
        }
        let fps = match file.meta.fps {
            Some(fps) if fps.is_finite() && fps > 0.0 => fps,
            _ => infer_fps(&file.frames).ok_or_else(|| PipelineError::NoFrameRate {
                path: path.to_path_buf(),
            })?,
        };
        Ok(Motion::from_camera_frames(
            fps,
            file.frames
                .into_iter()
                .map(|frame| frame.pose.map(|pose| pose.joints_in_camera)),
        ))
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
        let blend = |x: f64, y: f64| x + (y - x) * fraction;
        let joints_in_human =
            std::array::from_fn(|j| a.joints_in_human[j].zip_map(&b.joints_in_human[j], blend));
        let covariance_in_human_m2 = match (&a.covariance_in_human_m2, &b.covariance_in_human_m2) {
            (Some(ca), Some(cb)) => Some(Box::new(std::array::from_fn(|j| {
                ca[j].zip_map(&cb[j], blend)
            }))),
            (Some(c), None) | (None, Some(c)) => Some(c.clone()),
            (None, None) => None,
        };
        (
            index,
            Cow::Owned(Some(HumanFrame {
                joints_in_human,
                covariance_in_human_m2,
            })),
        )
    }

    pub fn duration_s(&self) -> f64 {
        self.frames.len() as f64 / self.fps
    }
}

fn infer_fps(frames: &[EstimatedFrame]) -> Option<f64> {
    let first = frames.first()?.time_s;
    let last = frames.last()?.time_s;
    let span = last - first;
    (frames.len() > 1 && span.is_finite() && span > 0.0).then(|| (frames.len() - 1) as f64 / span)
}

/// Why a motion could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    #[error(transparent)]
    JointsFile(#[from] JointsFileError),
    #[error("{}: the joint file has no frames", path.display())]
    NoFrames { path: PathBuf },
    #[error("{}: no `fps`, and the frame times do not give one", path.display())]
    NoFrameRate { path: PathBuf },
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error(transparent)]
    Twin(#[from] TwinError),
}

/// How the motion's clock maps onto the run's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Playback {
    /// One second of motion per second of run: the arm mirrors the person in time and lags wherever they move
    /// faster than the speed limit allows.
    #[default]
    Realtime,
    /// Slowed down uniformly, once for the whole motion, until the mapped wrist needs no more than the speed limit
    /// (99th percentile of its frame-to-frame speed): the arm traces the person's reachable path instead of
    /// lagging behind it, and the run takes longer (at most [`SLOWEST_PLAYBACK`]× slower).
    Fit,
}

/// The slowest playback `fit` chooses (motion seconds per run second).
pub const SLOWEST_PLAYBACK: f64 = 0.05;

/// The longest the motion waits on its first frame for the arm to get there from home, s.
pub const LEAD_IN_MAX_S: f64 = 5.0;

/// All settings of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// The temporal smoother the joints go through first, by its `smooth::by_name` name, or `none`.
    /// Default `savgol` (Savitzky–Golay).
    pub smoother: String,
    /// `realtime` (default) or `fit` (see [`Playback`]).
    pub playback: Playback,
    pub retarget: RetargetConfig,
    pub session: SessionConfig,
    /// Tracking within this distance of the last commanded target counts as on target, mm. Default 2 (the twin's
    /// reach check).
    pub reach_tolerance_mm: f64,
    /// What a live run does when the source stalls or the person leaves.
    pub live: stream::LiveConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            smoother: "savgol".to_string(),
            playback: Playback::Realtime,
            retarget: RetargetConfig::default(),
            session: SessionConfig::default(),
            reach_tolerance_mm: 2.0,
            live: stream::LiveConfig::default(),
        }
    }
}

impl RunConfig {
    /// The configured smoother, `None` for `none`.
    pub fn build_smoother(&self) -> Result<Option<Box<dyn Smoother>>, crate::smooth::SmoothError> {
        if self.smoother == "none" {
            return Ok(None);
        }
        crate::smooth::by_name(&self.smoother, 0).map(Some)
    }

    /// Motion seconds per run second for `motion` (already smoothed): 1 for `realtime`; for `fit`, the speed
    /// limit over the 99th percentile of the frame-to-frame speed of the retargeter's goal (the mapped wrist
    /// projected onto the reachable set), from a dry pass of a fresh retargeter over every frame.
    pub fn playback_speed(&self, motion: &Motion) -> f64 {
        if self.playback == Playback::Realtime {
            return 1.0;
        }
        let Ok(mut dry_run) = Retargeter::new(
            self.retarget.full_size(),
            Kinematics::new(crate::arm::kinematics::EndEffector::Normal),
        ) else {
            return 1.0;
        };
        let mut speeds_mm_s = Vec::new();
        let mut previous_goal: Option<Vector3<f64>> = None;
        for frame in &motion.frames {
            let goal = dry_run
                .tick(frame.as_ref().map(HumanFrame::observation))
                .goal_in_robot_mm;
            if let (Some(goal), Some(previous)) = (goal, previous_goal) {
                speeds_mm_s.push((goal - previous).norm() * motion.fps);
            }
            previous_goal = goal;
        }
        speeds_mm_s.sort_by(f64::total_cmp);
        let needed_mm_s = percentile(&speeds_mm_s, 0.99);
        // The speed the commands really keep: the firmware's planner may allow less than `max_speed_mm_s`.
        let limit_mm_s = dry_run.step_speed_mm_s();
        if needed_mm_s.is_finite() && needed_mm_s > limit_mm_s {
            (limit_mm_s / needed_mm_s).max(SLOWEST_PLAYBACK)
        } else {
            1.0
        }
    }
}

/// The run summary (`esfp run --json`). Field meanings:
/// - `commands`: lines the retargeter produced for the arm (moves and wrist), sent or superseded;
/// - `clipped`: ticks whose mapped wrist was outside the firmware's reachable set and was projected onto it;
/// - `rejected_e22`: moves the device refused as unreachable (should be 0: every target is projected first);
/// - `reach_violations`, `max_reach_error_mm`: from the twin's replay check of the command log when the caller
///   runs it ([`RunSummary::apply_twin_check`]: moves not reached within 2 mm after their nominal end plus settle
///   time, streamed moves that a newer one took over excepted); until then, the tracking samples below;
/// - `tracking_*`: the twin's tool versus the last move target, sampled during the run one tick after each move
///   was sent (its nominal duration), a sample beyond `reach_tolerance_mm` counting as a violation;
/// - `latency_ms_*`: measured per frame on the wall clock, from the moment the frame was available (grabbed,
///   its presentation time reached under `--realtime`, or read from a file) to the moment the first command
///   computed from it was written to the sink, the smoother's look-ahead wait included. On the simulated clock
///   (`clock = "simulated"`, offline) this is the compute latency of a run going as fast as the CPU allows;
/// - `fps`: frames processed per second of wall time (`frames / total_wall_s`), for every input;
/// - `wall_s`: wall time of the stream (source start to the last tick; start-up homing, the final stop and the
///   twin check excluded); `total_wall_s`: the whole run from the source's start to the summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunSummary {
    pub frames: u64,
    pub frames_with_pose: u64,
    pub fps: f64,
    pub commands: u64,
    pub clipped: u64,
    pub rejected_e22: u64,
    pub reach_violations: u64,
    pub max_reach_error_mm: f64,
    pub latency_ms_p50: f64,
    pub latency_ms_p95: f64,
    /// Command ticks, and the share of ticks with a pose that were clipped.
    pub ticks: u64,
    pub clipped_share: f64,
    /// Moves the twin's replay check judged (the others were superseded by newer targets), when it ran.
    pub reach_checked: Option<u64>,
    /// Tool-to-target distance one tick after each move, mm: mean, 95th percentile, largest; and the samples.
    pub tracking_error_mm_mean: f64,
    pub tracking_error_mm_p95: f64,
    pub tracking_error_mm_max: f64,
    pub tracking_samples: u64,
    /// Tool versus the mapped wrist (what the person asked for) one tick after each move, over the ticks whose
    /// mapped wrist was reachable, mm: mean, 95th percentile; this includes the speed limit's lag.
    pub follow_error_mm_mean: f64,
    pub follow_error_mm_p95: f64,
    pub follow_samples: u64,
    pub command_rate_hz: f64,
    /// Motion seconds per run second (1 unless `playback = "fit"` slowed the motion down).
    pub playback_speed: f64,
    /// How long the motion waited on its first frame while the arm came from home, s.
    pub lead_in_s: f64,
    pub end: EndReason,
    pub device: String,
    pub lines_sent: u64,
    /// The commands the device refused (E22), at most the first 20, as sent.
    pub rejected_commands: Vec<String>,
    /// Wall-clock ticks that were skipped because the run fell behind (always 0 offline).
    pub ticks_skipped: u64,
    pub superseded: u64,
    pub timed_out: u64,
    pub busy_e23: u64,
    pub unknown_command: u64,
    /// E22 counted by the twin when it mirrors a real arm.
    pub twin_rejected_e22: Option<u64>,
    pub stop: StopReport,
    pub identity: ArmIdentity,
    /// `clipped_fraction`, `wrist_tool_correlation` (per axis), `amplitude_gain_mean`, `visited_volume_fraction`:
    /// see `retarget::metrics`.
    #[serde(flatten)]
    pub mapping: crate::retarget::metrics::MappingSummary,
    /// `wall` (live: camera, `--realtime`, `--real`) or `simulated` (offline: as fast as the CPU allows).
    pub clock: RunClock,
    pub latency_ms_max: f64,
    /// Frames with a latency sample (those whose first command was written).
    pub latency_samples: u64,
    /// The smoother's look-ahead, frames (`None` for one that needs the whole stream), and in ms at `source_fps`.
    pub lookahead_frames: Option<u64>,
    pub lookahead_ms: f64,
    pub source_fps: f64,
    pub smoother: String,
    /// Live sources: frames a newer one replaced before the estimator got to them.
    pub frames_dropped: u64,
    /// Commands produced while the source was still delivering (before its end).
    pub commands_while_live: u64,
    pub wall_s: f64,
    pub total_wall_s: f64,
    /// Live safety: stalls (no new frame for `live.stall_ms`), seconds held in them, whether one ended the run
    /// (slow stop and home), returns home because nobody was in the picture, and the source's failure if any.
    pub source_stalls: u64,
    pub stall_held_s: f64,
    pub stall_stopped: bool,
    pub lost_person_homes: u64,
    pub source_failure: Option<String>,
    /// Moves the device refused for their path through the dead zone (E26).
    pub rejected_e26: u64,
    /// Fastest tool speed on the twin's tool site, mm/s (`Session::twin_max_tool_speed_mm_s`).
    pub max_tool_speed_mm_s: Option<f64>,
    /// Quick-stop latency measured in the twin, ms (`Session::stop_latency_ms`).
    pub stop_latency_ms: Option<f64>,
    /// The bound the flow control keeps it under, ms (`session.stream.max_stop_latency_s`).
    pub stop_latency_bound_ms: f64,
}

/// Which clock a run went on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunClock {
    #[default]
    Simulated,
    Wall,
}

impl RunSummary {
    /// Takes the reach numbers from the twin's replay check of the command log (one definition for both
    /// commands). The tracking numbers stay as measured during the run.
    pub fn apply_twin_check(&mut self, report: &ReplayReport) {
        self.reach_violations = report.reach_violations;
        self.max_reach_error_mm = report.max_reach_error_mm;
        self.reach_checked = Some(report.reach_checked);
    }
}

/// The twin as a sink: the firmware emulator driving the MuJoCo model of the arm (normal mode, at home).
pub fn twin_sink() -> Result<Box<dyn Sink>, TwinError> {
    let twin = Twin::default_arm()?;
    let config = EmulatorConfig {
        effector: twin.effector(),
        ..EmulatorConfig::default()
    };
    Ok(Box::new(EmulatorSink::new(Emulator::new(twin, config))))
}

/// Replays a command log through a fresh emulator + twin with the twin's default checks.
pub fn check_log_with_twin(path: &Path) -> Result<ReplayReport, PipelineError> {
    let lines = read_log(path)?;
    let twin = Twin::default_arm()?;
    Ok(replay(&lines, twin, &ReplaySettings::default()))
}

/// One tracking sample: where the twin's tool was one tick after a move was sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingSample {
    pub t_s: f64,
    pub target_in_robot_mm: Vector3<f64>,
    pub tool_in_robot_mm: Vector3<f64>,
    /// The mapped wrist of the tick that sent the move, when it was reachable (not clipped): what the person
    /// asked for, before the speed limit.
    pub mapped_in_robot_mm: Option<Vector3<f64>>,
}

impl TrackingSample {
    pub fn error_mm(&self) -> f64 {
        (self.tool_in_robot_mm - self.target_in_robot_mm).norm()
    }

    /// Distance from the tool to the reachable mapped wrist, mm (includes the lag the speed limit causes).
    pub fn follow_error_mm(&self) -> Option<f64> {
        self.mapped_in_robot_mm
            .map(|mapped| (self.tool_in_robot_mm - mapped).norm())
    }
}

/// What one command tick saw and did, handed to an observer (a recording) when one is attached; built only then.
#[derive(Debug, Clone)]
pub struct TickReport {
    pub tick: u64,
    /// Pipeline time of the tick since the run started, s.
    pub t_s: f64,
    /// The motion frame this tick took, and that frame when it had a pose.
    pub frame_index: usize,
    pub frame: Option<HumanFrame>,
    pub retarget: Tick,
    /// The move target sent this tick, robot frame, mm.
    pub move_in_robot_mm: Option<Vector3<f64>>,
    /// The twin's tool at the start of the tick, robot frame, mm.
    pub tool_in_robot_mm: Option<Vector3<f64>>,
    /// The tracking sample taken at the start of this tick (the previous tick's move versus the tool), if any.
    pub tracking: Option<TrackingSample>,
    /// Moves the device refused as unreachable (E22) among this tick's replies.
    pub rejected_e22: u32,
    /// Command latencies acknowledged during this tick, ms.
    pub latencies_ms: Vec<f64>,
    /// Wall time the tick spent retargeting, submitting and pumping the device, s.
    pub work_s: f64,
}

/// The keys every run summary (`--json`) has, for every input kind.
pub const SUMMARY_KEYS: [&str; 17] = [
    "frames",
    "frames_with_pose",
    "fps",
    "commands",
    "clipped",
    "rejected_e22",
    "reach_violations",
    "max_reach_error_mm",
    "latency_ms_p50",
    "latency_ms_p95",
    "latency_ms_max",
    "lookahead_frames",
    "frames_dropped",
    "commands_while_live",
    "wall_s",
    "clock",
    "smoother",
];

/// Everything a run produced.
#[derive(Debug)]
pub struct RunOutcome {
    pub summary: RunSummary,
    pub tracking: Vec<TrackingSample>,
    pub retarget: RetargetStats,
    /// The error that ended the run early, if one did (the summary's `end` says it in words).
    pub error: Option<SessionError>,
}

/// Runs a motion through the configured smoother and the retargeter into a session (started here), as a stream
/// ([`stream::MotionSource`]). Never panics on a device failure: the failure ends the run, the safe stop is
/// attempted, and the outcome says what happened.
pub fn run_motion(
    motion: &Motion,
    config: &RunConfig,
    session: &mut Session,
    interrupted: &AtomicBool,
) -> RunOutcome {
    run_motion_observed(motion, config, session, interrupted, None)
}

/// [`run_motion`], handing a [`TickReport`] of every tick to `observer` (which must return quickly: it runs on
/// the command loop).
pub fn run_motion_observed(
    motion: &Motion,
    config: &RunConfig,
    session: &mut Session,
    interrupted: &AtomicBool,
    observer: Option<&mut dyn FnMut(TickReport)>,
) -> RunOutcome {
    let mut source = stream::MotionSource::new(motion.clone());
    let mut hooks = stream::Hooks {
        on_tick: observer,
        ..stream::Hooks::default()
    };
    run_source(&mut source, config, session, interrupted, &mut hooks)
}

/// The one run: starts the session, streams `source` through it ([`stream::stream`]), ends with the safe stop
/// and fills the summary.
pub fn run_source(
    source: &mut dyn stream::PoseSource,
    config: &RunConfig,
    session: &mut Session,
    interrupted: &AtomicBool,
    hooks: &mut stream::Hooks<'_>,
) -> RunOutcome {
    let mut summary = RunSummary {
        command_rate_hz: config.retarget.command_rate_hz,
        device: session.device(),
        end: EndReason::Finished,
        smoother: config.smoother.clone(),
        clock: if session.clock().is_simulated() {
            RunClock::Simulated
        } else {
            RunClock::Wall
        },
        playback_speed: 1.0,
        ..RunSummary::default()
    };
    let started = Instant::now();
    let mut tracking = Vec::new();
    let mut retarget = RetargetStats::default();
    // A setting that cannot be used ends the run before the arm is touched.
    if let Err(error) = Retargeter::new(
        config.retarget.clone(),
        Kinematics::new(crate::arm::kinematics::EndEffector::Normal),
    ) {
        summary.end = EndReason::Error(error.to_string());
        return RunOutcome {
            summary,
            tracking,
            retarget,
            error: None,
        };
    }
    if let Err(error) = config.build_smoother() {
        summary.end = EndReason::Error(error.to_string());
        return RunOutcome {
            summary,
            tracking,
            retarget,
            error: None,
        };
    }
    let error = match session.start() {
        Ok(identity) => {
            summary.identity = identity;
            let outcome = stream::stream(source, config, session, interrupted, &mut summary, hooks);
            tracking = outcome.tracking;
            retarget = outcome.retarget;
            outcome.error
        }
        Err(error) => Some(error),
    };
    if let Some(error) = &error {
        summary.end = EndReason::Error(error.to_string());
    } else if interrupted.load(Ordering::SeqCst) && summary.end == EndReason::Finished {
        summary.end = EndReason::Interrupted;
    }
    summary.stop = session.stop();
    summary.stop.problems.extend(session.finish());

    let stats = session.stats();
    summary.rejected_commands = session
        .events()
        .iter()
        .filter_map(|(_, event)| match event {
            StreamEvent::Rejected { command, .. } => Some(command.clone()),
            _ => None,
        })
        .take(20)
        .collect();
    summary.rejected_e22 = stats.rejected_e22;
    summary.rejected_e26 = stats.rejected_e26;
    summary.max_tool_speed_mm_s = session.twin_max_tool_speed_mm_s();
    summary.stop_latency_ms = session.stop_latency_ms();
    summary.stop_latency_bound_ms = session.stop_latency_bound_ms();
    summary.lines_sent = stats.sent;
    summary.superseded = stats.superseded;
    summary.timed_out = stats.timed_out;
    summary.busy_e23 = stats.busy_e23;
    summary.unknown_command = stats.unknown_command;
    summary.twin_rejected_e22 = session
        .mirror_stats()
        .into_iter()
        .find(|(name, _)| name == "twin")
        .map(|(_, s)| s.rejected_e22);
    summary.ticks = retarget.ticks;
    summary.clipped = retarget.clipped;
    summary.clipped_share = if retarget.ticks_with_pose > 0 {
        retarget.clipped as f64 / retarget.ticks_with_pose as f64
    } else {
        0.0
    };
    let mut errors: Vec<f64> = tracking.iter().map(|s| s.error_mm()).collect();
    errors.sort_by(f64::total_cmp);
    summary.tracking_samples = errors.len() as u64;
    summary.tracking_error_mm_max = errors.last().copied().unwrap_or(0.0);
    summary.tracking_error_mm_p95 = percentile(&errors, 0.95);
    summary.tracking_error_mm_mean = if errors.is_empty() {
        0.0
    } else {
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let mut follow: Vec<f64> = tracking
        .iter()
        .filter_map(|s| s.follow_error_mm())
        .collect();
    follow.sort_by(f64::total_cmp);
    summary.follow_samples = follow.len() as u64;
    summary.follow_error_mm_p95 = percentile(&follow, 0.95);
    summary.follow_error_mm_mean = if follow.is_empty() {
        0.0
    } else {
        follow.iter().sum::<f64>() / follow.len() as f64
    };
    summary.reach_violations = errors
        .iter()
        .filter(|e| **e > config.reach_tolerance_mm)
        .count() as u64;
    summary.max_reach_error_mm = summary.tracking_error_mm_max;
    summary.lookahead_ms = summary.lookahead_frames.map_or(0.0, |frames| {
        frames as f64 * 1e3 / summary.source_fps.max(1e-9)
    });
    summary.total_wall_s = started.elapsed().as_secs_f64();
    summary.fps = summary.frames as f64 / summary.total_wall_s.max(1e-9);
    RunOutcome {
        summary,
        tracking,
        retarget,
        error,
    }
}

/// Nearest-rank percentile of sorted values (0 when empty).
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len());
    sorted.get(rank - 1).copied().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_to_human_is_a_rotation_with_the_documented_axes() {
        let r = human_from_camera();
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        // Towards the camera (−z_cam) is the performer's forward; image right is their left; image up is up.
        assert_eq!(
            r * Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0)
        );
        assert_eq!(r * Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0));
        assert_eq!(
            r * Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0)
        );
    }

    fn standing_with_wrist_at(offset_m: f64) -> HumanFrame {
        let mut joints_in_human: Pose = [Vector3::zeros(); JOINT_COUNT];
        let arm = crate::retarget::HumanArm::Right.joints();
        joints_in_human[arm.shoulder] = Vector3::new(0.0, -0.2, 1.4);
        joints_in_human[arm.elbow] = Vector3::new(0.25, -0.2, 1.4);
        joints_in_human[arm.wrist] = Vector3::new(0.5, -0.2 + offset_m, 1.4);
        HumanFrame {
            joints_in_human,
            covariance_in_human_m2: None,
        }
    }

    #[test]
    fn sampling_between_frames_blends_them_and_holds_across_gaps() {
        let motion = Motion {
            fps: 30.0,
            frames: vec![
                Some(standing_with_wrist_at(0.0)),
                Some(standing_with_wrist_at(0.1)),
                None,
            ],
        };
        let wrist = crate::retarget::HumanArm::Right.joints().wrist;
        let y = |position: f64| {
            let (_, frame) = motion.at(position);
            (*frame).as_ref().map(|f| f.joints_in_human[wrist].y)
        };
        assert_eq!(motion.at(0.25).0, 0);
        assert!((y(0.25).unwrap() - (-0.2 + 0.025)).abs() < 1e-9);
        // On a frame (up to round-off) the frame itself.
        assert_eq!(y(1.0 - 1e-12), Some(-0.2 + 0.1));
        // Next frame without a pose: hold this one; past the end: nothing.
        assert_eq!(y(1.5), Some(-0.2 + 0.1));
        assert_eq!(y(2.5), None);
        assert_eq!(y(9.0), None);
    }

    #[test]
    fn fit_playback_slows_a_fast_motion_down_to_the_speed_limit_only() {
        // The wrist swings 0.3 m sideways every frame: far beyond any speed limit.
        let fast = Motion {
            fps: 30.0,
            frames: (0..60)
                .map(|i| Some(standing_with_wrist_at(if i % 2 == 0 { 0.0 } else { 0.3 })))
                .collect(),
        };
        let still = Motion {
            fps: 30.0,
            frames: (0..60).map(|_| Some(standing_with_wrist_at(0.0))).collect(),
        };
        let realtime = RunConfig::default();
        let fit = RunConfig {
            playback: Playback::Fit,
            ..RunConfig::default()
        };
        assert_eq!(realtime.playback_speed(&fast), 1.0);
        assert_eq!(fit.playback_speed(&still), 1.0);
        let speed = fit.playback_speed(&fast);
        assert!((SLOWEST_PLAYBACK..1.0).contains(&speed), "{speed}");
    }

    #[test]
    fn unknown_smoothers_are_refused() {
        assert!(
            RunConfig {
                smoother: "nonsense".into(),
                ..RunConfig::default()
            }
            .build_smoother()
            .is_err()
        );
    }

    #[test]
    fn percentiles_use_nearest_rank() {
        assert_eq!(percentile(&[], 0.5), 0.0);
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.0);
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.95), 4.0);
    }
}
