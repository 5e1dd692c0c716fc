//! The pipeline: a frame from its source to the arm, as one stream. Read it in this order:
//!
//! - [`source`] and [`input`]: what a run reads (a camera, a video, images, a joint file) as a
//!   [`stream::PoseSource`] of frames in the human frame ([`motion`]: [`HumanFrame`], [`Motion`]);
//! - [`stream`]: the graph (an upstream thread estimating and smoothing, the command loop on the session's clock
//!   retargeting every tick into the session and its sink, the live safety);
//! - [`run_source`] here: one run from the session's start to its safe stop, and the summary ([`summary`]);
//! - [`run`]: `esfp run` end to end (the input, the device, the twin's check, the recording);
//! - [`smooth_file`]: a joint file through the smoothing stage alone (`esfp smooth`).
//!
//! Offline the clock is simulated and the result deterministic; live it is the wall clock and the latency of
//! every frame is measured.

pub mod input;
pub mod motion;
pub mod run;
pub mod smooth_file;
pub mod source;
pub mod stream;
pub mod summary;
mod tick;

pub use motion::{HumanFrame, Motion, human_from_camera};
pub(crate) use summary::percentile;
pub use summary::{
    RunClock, RunOutcome, RunSummary, SUMMARY_KEYS, Spread, TickReport, TrackingSample,
};

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::arm::emulator::{Emulator, EmulatorConfig};
use crate::arm::kinematics::Kinematics;
use crate::arm::link::{EmulatorSink, Sink};
use crate::arm::session::{EndReason, Session, SessionConfig};
use crate::arm::stream::StreamEvent;
use crate::estimate::joints_file::JointsFileError;
use crate::retarget::{RetargetConfig, RetargetStats, Retargeter};
use crate::smooth::Smoother;
use crate::twin::replay::{ReplayError, ReplayReport, ReplaySettings, read_log, replay};
use crate::twin::{Twin, TwinError};

/// Why a motion could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The joint file could not be read.
    #[error(transparent)]
    JointsFile(#[from] JointsFileError),
    /// The joint file holds no frames.
    #[error("{}: the joint file has no frames", path.display())]
    NoFrames {
        /// The joint file.
        path: PathBuf,
    },
    /// The joint file gives no frame rate, and its frame times do not give one either.
    #[error("{}: no `fps`, and the frame times do not give one", path.display())]
    NoFrameRate {
        /// The joint file.
        path: PathBuf,
    },
    /// The command log could not be read back for the twin's check.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The twin could not be built.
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
    /// Default `hpstm` (the learned smoother with its card's stream steps, full look-ahead: 31 frames, about 1 s at
    /// 30 fps); `savgol` (Savitzky–Golay, 7 frames) where the arm must follow with less delay.
    pub smoother: String,
    /// `realtime` (default) or `fit` (see [`Playback`]).
    pub playback: Playback,
    /// The retargeting settings: how the person's wrist is mapped into the arm's workspace.
    pub retarget: RetargetConfig,
    /// The session's settings (streaming, homing, timeouts, the safety gate).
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
            smoother: "hpstm".to_string(),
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

    /// Whether the registry knows the configured smoother's name (`none` included), without building it: a
    /// learned smoother loads its model, which takes a while, so a configuration is checked by name and the run
    /// builds the smoother once, before the arm moves.
    pub fn check_smoother(&self) -> Result<(), crate::smooth::SmoothError> {
        if self.smoother == "none" {
            return Ok(());
        }
        crate::smooth::check_name(&self.smoother)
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
    let unusable = Retargeter::new(
        config.retarget.clone(),
        Kinematics::new(crate::arm::kinematics::EndEffector::Normal),
    )
    .map(drop)
    .map_err(|error| error.to_string())
    .and_then(|()| {
        config
            .build_smoother()
            .map(drop)
            .map_err(|error| error.to_string())
    });
    if let Err(message) = unusable {
        summary.end = EndReason::Error(message);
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
    summary.uncertain_slowed = retarget.slowed;
    summary.uncertain_held = retarget.held_uncertain;
    summary.clipped_share = if retarget.ticks_with_pose > 0 {
        retarget.clipped as f64 / retarget.ticks_with_pose as f64
    } else {
        0.0
    };
    summary.add_tracking(&tracking, config.reach_tolerance_mm);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{JOINT_COUNT, Pose};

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
}
