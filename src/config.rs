//! The one configuration file: every setting of `esfp run`, `esfp demo` and `esfp bench` in one TOML document.
//!
//! The file aggregates the stages' own configuration structs (the pipeline's [`RunConfig`] keys `smoother`,
//! `reach_tolerance_mm` and its `retarget` and `session` tables sit at the top level), so each default value lives in exactly one place: the `Default` impl of the
//! struct that uses it. Settings that had no struct yet (the estimator's camera model and threads, the twin's reach
//! check, recording, the demo) are defined here, and where a stage already has a default (BlazePose's
//! thresholds, the twin's replay settings) these take it from there instead of repeating the number.
//!
//! Every table and key is optional; an unknown key is an error that names it (`deny_unknown_fields`), so a typo
//! never silently falls back to a default. `esfp config default` prints [`default_toml`]: the defaults with one
//! comment per key.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::arm::kinematics::{EndEffector, Kinematics};
use crate::arm::session::SessionConfig;
use crate::estimate::blazepose::BlazePoseConfig;
use crate::estimate::lifting::{CameraModel, DEFAULT_HORIZONTAL_FOV_DEG, Intrinsics};
use crate::pipeline::RunConfig;
use crate::retarget::RetargetConfig;
use crate::twin::replay::ReplaySettings;

/// Every setting, one table per concern. The first four keys are the pipeline's [`RunConfig`] at the top level
/// (so a file written for `esfp run --joints` before this module existed keeps working); [`Config::run_config`]
/// gives them back as one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The temporal smoother by registry name, or `none`.
    pub smoother: String,
    /// `realtime` or `fit` (the pipeline's [`crate::pipeline::Playback`]).
    pub playback: crate::pipeline::Playback,
    /// Tracking tolerance during a run, mm.
    pub reach_tolerance_mm: f64,
    /// `[retarget]`: how the right arm maps onto the robot's workspace, speeds and the covariance gates.
    pub retarget: RetargetConfig,
    /// `[session]`: the arm session's reply timeouts, retries and safety gate.
    pub session: SessionConfig,
    /// `[estimate]`: the pose estimator (backend, camera model, threads).
    pub estimate: EstimateConfig,
    /// `[twin]`: the MuJoCo twin's model files and its replay check.
    pub twin: TwinConfig,
    /// `[record]`: where command logs, recordings and reports go.
    pub record: RecordConfig,
    /// `[demo]`: the built-in demo's motion, noise and smoother.
    pub demo: DemoConfig,
    /// Live safety: what the arm does when the source stalls or the person leaves.
    pub live: crate::pipeline::stream::LiveConfig,
}

impl Default for Config {
    fn default() -> Self {
        // Destructured in full, so a new pipeline setting cannot be forgotten here.
        let RunConfig {
            smoother,
            playback,
            retarget,
            session,
            reach_tolerance_mm,
            live,
        } = RunConfig::default();
        Config {
            smoother,
            playback,
            reach_tolerance_mm,
            retarget,
            session,
            estimate: EstimateConfig::default(),
            twin: TwinConfig::default(),
            record: RecordConfig::default(),
            demo: DemoConfig::default(),
            live,
        }
    }
}

/// How frames become poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimateConfig {
    /// Horizontal field of view of the camera, degrees; used unless `intrinsics` is given.
    pub fov_deg: f64,
    /// Calibrated intrinsics `[fx, fy, cx, cy]` in pixels; replaces `fov_deg` when present.
    pub intrinsics: Option<[f64; 4]>,
    /// Follow the person from frame to frame (video); `false` runs the person detector on every frame.
    pub tracking: bool,
    /// ONNX Runtime intra-op threads per network; 0 (the default) chooses by source ([`Self::intra_threads`]).
    pub threads: usize,
    /// FFmpeg decoder threads (decoding runs on its own thread, ahead of inference).
    pub decoder_threads: usize,
    /// Decoded frames waiting for the estimator, at most (offline; live sources keep only the newest).
    pub prefetch_frames: usize,
    /// Frame rate assumed for an image folder.
    pub images_fps: f64,
    /// Detector score threshold (MediaPipe's min_detection_confidence).
    pub min_detection_score: f32,
    /// Tracking flag below which the person is searched for again (min_tracking_confidence).
    pub min_tracking_flag: f32,
}

impl Default for EstimateConfig {
    fn default() -> Self {
        let blazepose = BlazePoseConfig::default();
        EstimateConfig {
            fov_deg: DEFAULT_HORIZONTAL_FOV_DEG,
            intrinsics: None,
            tracking: blazepose.tracking,
            threads: 0,
            decoder_threads: 1,
            prefetch_frames: 3,
            images_fps: 30.0,
            min_detection_score: blazepose.min_detection_score,
            min_tracking_flag: blazepose.min_tracking_flag,
        }
    }
}

impl EstimateConfig {
    /// The camera model the lifting uses.
    pub fn camera_model(&self) -> CameraModel {
        match self.intrinsics {
            Some([fx, fy, cx, cy]) => CameraModel::Fixed(Intrinsics { fx, fy, cx, cy }),
            None => CameraModel::HorizontalFov {
                degrees: self.fov_deg,
            },
        }
    }

    /// The intra-op threads a network gets ([`intra_threads`] of `threads`).
    pub fn intra_threads(&self) -> usize {
        intra_threads(self.threads)
    }

    /// BlazePose's settings from these.
    pub fn blazepose(&self) -> BlazePoseConfig {
        BlazePoseConfig {
            min_detection_score: self.min_detection_score,
            min_tracking_flag: self.min_tracking_flag,
            tracking: self.tracking,
            intra_threads: self.intra_threads(),
        }
    }
}

/// The intra-op threads a network gets for a requested count: `requested` when set, else (0) two where the machine
/// has them. Measured on the 2-core development machine (tai-chi video, runs interleaved): offline 92 against 61
/// frames/s (medians of six), and with `--realtime` a frame's estimate p50 17 against 21 ms, its command latency p95
/// 334.6–337.1 against 339.1–340.0 ms; the command logs are byte-identical either way.
pub fn intra_threads(requested: usize) -> usize {
    if requested > 0 {
        return requested;
    }
    std::thread::available_parallelism().map_or(1, |n| n.get().min(2))
}

/// The twin's check of every run's command log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TwinConfig {
    /// Time after a move's nominal end before its reach is judged, s.
    pub settle_s: f64,
    /// A move whose target the tool misses by more than this is a reach violation, mm.
    pub reach_tolerance_mm: f64,
}

impl Default for TwinConfig {
    fn default() -> Self {
        let replay = ReplaySettings::default();
        TwinConfig {
            settle_s: replay.settle_s,
            reach_tolerance_mm: replay.tolerance_mm,
        }
    }
}

impl TwinConfig {
    /// Every setting in its range (the error names the key within `[twin]`).
    pub fn validate(&self) -> Result<(), OutOfRange> {
        // Past a few seconds every streamed move is superseded before it is judged, so the check judges nothing.
        OutOfRange::check("settle_s", self.settle_s, 0.0, 10.0)?;
        check_reach_tolerance("reach_tolerance_mm", self.reach_tolerance_mm)
    }

    /// The replay check's settings (settle time, reach tolerance) with the rest at their defaults.
    pub fn replay_settings(&self) -> ReplaySettings {
        ReplaySettings {
            settle_s: self.settle_s,
            tolerance_mm: self.reach_tolerance_mm,
            ..ReplaySettings::default()
        }
    }
}

/// A reach tolerance: from the G-code's coordinate resolution (a tighter one judges the rounding of the targets) to
/// well beyond any step of the arm (a looser one judges nothing).
fn check_reach_tolerance(key: &str, tolerance_mm: f64) -> Result<(), OutOfRange> {
    OutOfRange::check(
        key,
        tolerance_mm,
        crate::retarget::reach::COORDINATE_RESOLUTION_MM,
        100.0,
    )
}

/// Where outputs go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordConfig {
    /// Folder for command logs, summaries and recordings when no path is given.
    pub dir: PathBuf,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            dir: PathBuf::from("recordings"),
        }
    }
}

/// `esfp demo`: the built-in motion and how it is corrupted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemoConfig {
    /// Noise profile that stands in for a monocular estimate (`complex`, `train` or `none`).
    pub noise_profile: String,
    /// Seed of the noise, so every demo run is the same.
    pub seed: u64,
    /// Smoother by registry name, or `auto`: the best one available (see `demo::PREFERRED_SMOOTHERS`).
    pub smoother: String,
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            noise_profile: "complex".to_string(),
            seed: 7,
            smoother: "auto".to_string(),
        }
    }
}

/// A setting outside its allowed range; the stages' `validate` functions return it, naming the key relative to
/// their own table, and each table above adds its name ([`OutOfRange::within`]), so the message names the dotted
/// key as it is written in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct OutOfRange {
    /// The dotted key, relative to the table that found it.
    pub key: String,
    /// The value given.
    pub value: f64,
    /// The smallest allowed value.
    pub min: f64,
    /// The largest allowed value.
    pub max: f64,
    /// Why the range is what it is, where the bounds are not obvious.
    pub why: Option<&'static str>,
}

impl OutOfRange {
    /// `Ok` when `value` lies in `[min, max]` (NaN never does).
    pub fn check(key: &str, value: f64, min: f64, max: f64) -> Result<(), OutOfRange> {
        if value >= min && value <= max {
            Ok(())
        } else {
            Err(OutOfRange {
                key: key.to_string(),
                value,
                min,
                max,
                why: None,
            })
        }
    }

    /// The same error with the reason for its bounds.
    pub fn because(mut self, why: &'static str) -> Self {
        self.why = Some(why);
        self
    }

    /// The same error with its key inside `table` (`stream` turns `max_in_flight` into `stream.max_in_flight`).
    pub fn within(mut self, table: &str) -> Self {
        self.key = format!("{table}.{}", self.key);
        self
    }
}

impl std::fmt::Display for OutOfRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} = {} is out of range: it must lie in [{}, {}]",
            self.key, self.value, self.min, self.max
        )?;
        if let Some(why) = self.why {
            write!(f, " ({why})")?;
        }
        Ok(())
    }
}

impl std::error::Error for OutOfRange {}

/// A configuration file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigFileError {
    /// The file could not be read (missing, unreadable).
    #[error("cannot read the configuration {}: {source}", path.display())]
    Read {
        /// The configuration file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key or a value of the wrong type; the message of the TOML parser names the key
    /// and the line.
    #[error("configuration {}: {message}", path.display())]
    Parse {
        /// The configuration file, or the origin given to [`Config::from_toml`].
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// Well-formed, but a setting is out of its range or contradicts another; the message names the key.
    #[error("configuration {}: {message}", path.display())]
    Invalid {
        /// The configuration file, or the origin given to [`Config::from_toml`].
        path: PathBuf,
        /// Which key is wrong and why.
        message: String,
    },
}

impl Config {
    /// Parses a configuration; `origin` names it in messages.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Config, ConfigFileError> {
        let config: Config = toml::from_str(text).map_err(|error| ConfigFileError::Parse {
            path: origin.to_path_buf(),
            message: error.to_string().trim_end().to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Reads a configuration file.
    pub fn read(path: &Path) -> Result<Config, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigFileError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Config::from_toml(&text, path)
    }

    /// Reads `path` if given, else the defaults.
    pub fn load(path: Option<&Path>) -> Result<Config, ConfigFileError> {
        path.map_or_else(|| Ok(Config::default()), Config::read)
    }

    /// The pipeline's settings.
    pub fn run_config(&self) -> RunConfig {
        RunConfig {
            smoother: self.smoother.clone(),
            playback: self.playback,
            retarget: self.retarget.clone(),
            session: self.session.clone(),
            reach_tolerance_mm: self.reach_tolerance_mm,
            live: self.live.clone(),
        }
    }

    fn validate(&self, origin: &Path) -> Result<(), ConfigFileError> {
        let invalid = |message: String| ConfigFileError::Invalid {
            path: origin.to_path_buf(),
            message,
        };
        // The run fits the workspace mapping to the firmware's reachable set in normal mode; fitting it here too
        // (the fit is cached, so the run does not pay twice) refuses settings that leave it no room before the
        // arm is touched.
        self.retarget
            .validate_for(&Kinematics::new(EndEffector::Normal))
            .map_err(|error| invalid(format!("[retarget] {error}")))?;
        self.run_config()
            .check_smoother()
            .map_err(|error| invalid(format!("smoother: {error}")))?;
        let estimate = &self.estimate;
        if !(estimate.fov_deg > 1.0 && estimate.fov_deg < 179.0) {
            return Err(invalid(format!(
                "estimate.fov_deg = {} is not a field of view in degrees (1..179)",
                estimate.fov_deg
            )));
        }
        if let Some([fx, fy, cx, cy]) = estimate.intrinsics
            && !(fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite())
        {
            return Err(invalid(format!(
                "estimate.intrinsics = [{fx}, {fy}, {cx}, {cy}]: focal lengths must be positive"
            )));
        }
        if !(estimate.images_fps.is_finite() && estimate.images_fps > 0.0) {
            return Err(invalid(format!(
                "estimate.images_fps = {} must be positive",
                estimate.images_fps
            )));
        }
        let out_of_range = |error: OutOfRange| invalid(error.to_string());
        check_reach_tolerance("reach_tolerance_mm", self.reach_tolerance_mm)
            .map_err(out_of_range)?;
        self.session
            .validate()
            .map_err(|error| out_of_range(error.within("session")))?;
        self.live
            .validate()
            .map_err(|error| out_of_range(error.within("live")))?;
        self.twin
            .validate()
            .map_err(|error| out_of_range(error.within("twin")))?;
        // The homing moves are long single moves: the safety gate passes those only when they are slow, so a
        // faster setting would leave the arm where it stopped instead of at home.
        let slow_feed_mm_min = self.session.safety.slow_feed_mm_min;
        for (key, feed_mm_min) in [
            ("session.home_feed_mm_min", self.session.home_feed_mm_min),
            (
                "session.return_feed_mm_min",
                self.session.return_feed_mm_min,
            ),
        ] {
            if !(feed_mm_min > 0.0 && feed_mm_min <= slow_feed_mm_min) {
                return Err(invalid(format!(
                    "{key} = {feed_mm_min} must be positive and at most session.safety.slow_feed_mm_min = \
                     {slow_feed_mm_min} (the safety gate refuses faster long moves)"
                )));
            }
        }
        self.demo
            .noise_profile
            .parse::<crate::noise::Profile>()
            .map_err(|message| invalid(format!("demo.noise_profile: {message}")))?;
        Ok(())
    }
}

/// One comment per table and key of [`default_toml`], by dotted path. The values are not repeated here: they come
/// from serialising `Config::default()`.
const KEY_DOCS: &[(&str, &str)] = &[
    (
        "smoother",
        "Temporal smoother by name: savgol, one-euro, kalman, kalman-rts, particle, none, or the learned hpstm \
         (`hpstm` waits 31 frames, `hpstm-kN` N + 1).",
    ),
    (
        "playback",
        "realtime: the arm mirrors the motion in time (and lags where the person is faster than \
         retarget.max_speed_mm_s); fit: the whole motion is slowed down so that the arm can trace it.",
    ),
    (
        "reach_tolerance_mm",
        "During a run, the tool within this distance of the last target counts as on target, mm.",
    ),
    ("retarget", "Human arm -> robot target."),
    (
        "retarget.arm",
        "Which arm of the performer drives the robot: right or left.",
    ),
    (
        "retarget.mapping",
        "workspace: the performer's whole reach maps per axis onto an ellipsoid inside the reachable set (no \
         clipping); affine: rotated, scaled by robot_reach_mm / arm length, offset, projected where outside.",
    ),
    (
        "retarget.boundary_margin_mm",
        "How far the workspace mapping keeps from the reachable set's boundary, mm.",
    ),
    (
        "retarget.min_tool_height_mm",
        "Lowest tool height the workspace mapping uses (the desk top is 0), mm.",
    ),
    (
        "retarget.max_axis_ratio",
        "Workspace mapping: longest over shortest semi-axis of the ellipsoid at most (1 keeps shapes in proportion).",
    ),
    (
        "retarget.amplitude",
        "Workspace mapping: motion faster than max_speed_mm_s is shrunk around its running centre.",
    ),
    (
        "retarget.amplitude.floor",
        "Smallest amplitude gain (1 = always full size, the gain off).",
    ),
    (
        "retarget.amplitude.adapt_time_s",
        "Time constant of the gain and of the speed estimate it follows, s.",
    ),
    (
        "retarget.amplitude.centre_time_s",
        "Time constant of the running centre the motion is shrunk around, s.",
    ),
    (
        "retarget.amplitude.adapt_share",
        "Per axis, the tool motion a rising gain and the centre's drift may add, as a share of the person's own.",
    ),
    (
        "retarget.robot_reach_mm",
        "Affine mapping: L_r, the robot distance a fully stretched human arm maps to, mm.",
    ),
    (
        "retarget.fallback_scale_mm_per_m",
        "Scale used until a plausible arm length has been seen, mm per m.",
    ),
    (
        "retarget.min_arm_length_m",
        "Arm lengths (upper arm + forearm) below this are implausible and ignored, m.",
    ),
    (
        "retarget.max_arm_length_m",
        "Arm lengths above this are implausible and ignored, m.",
    ),
    (
        "retarget.scale_time_constant_s",
        "Time constant of the smoothing of the arm length, s.",
    ),
    ("retarget.command_rate_hz", "Commands per second, 1-60."),
    (
        "retarget.max_speed_mm_s",
        "Tool speed limit: no step is longer than this x tick, mm/s.",
    ),
    (
        "retarget.deadband_mm",
        "A target closer than this to the last command is not sent (against dither), mm.",
    ),
    (
        "retarget.home_in_robot_mm",
        "Where the arm starts and returns to, robot frame [x, y, z], mm.",
    ),
    (
        "retarget.calibration",
        "How the robot is mounted relative to the performer.",
    ),
    (
        "retarget.calibration.robot_from_human",
        "side, mirror, or { matrix = [[..], [..], [..]] } (robot = M * human).",
    ),
    (
        "retarget.calibration.offset_in_robot_mm",
        "Affine mapping: added after rotating and scaling, robot frame, mm.",
    ),
    ("retarget.wrist", "The wrist servo."),
    (
        "retarget.wrist.mode",
        "follow_hand (turn with the hand's heading) or fixed (stay at fixed_deg).",
    ),
    (
        "retarget.wrist.fixed_deg",
        "Servo angle when fixed and before a hand direction is seen (90 = centred), degrees.",
    ),
    (
        "retarget.wrist.max_speed_deg_s",
        "Servo speed limit, degrees per second.",
    ),
    (
        "retarget.wrist.deadband_deg",
        "A heading change smaller than this is not sent, degrees.",
    ),
    (
        "retarget.wrist.min_hand_length_m",
        "A wrist -> hand vector shorter than this (horizontally) has no heading, m.",
    ),
    (
        "retarget.uncertainty",
        "Slow down, then hold, when the smoother's covariance of the arm joints is large.",
    ),
    (
        "retarget.uncertainty.slow_trace_m2",
        "At or below this covariance trace the arm moves at full speed, m^2.",
    ),
    (
        "retarget.uncertainty.hold_trace_m2",
        "At or above this trace the arm holds still, m^2.",
    ),
    (
        "session",
        "The arm session: homing, stopping and flow control.",
    ),
    (
        "session.home_feed_mm_min",
        "Feedrate of the first move home, mm/min.",
    ),
    (
        "session.return_feed_mm_min",
        "Feedrate of the slow return home after a stop, mm/min.",
    ),
    (
        "session.motion_timeout_s",
        "Longest wait for a move to finish, s.",
    ),
    (
        "session.hello_timeout_s",
        "A device silent this long after the port opens is not a uArm, s.",
    ),
    ("session.stream", "Command flow control."),
    (
        "session.stream.max_in_flight",
        "Commands sent but not yet answered, at most.",
    ),
    (
        "session.stream.reply_timeout_s",
        "A command unanswered this long is given up, s.",
    ),
    (
        "session.stream.busy_backoff_s",
        "After an E23 (firmware queue full) nothing is sent for this long, s.",
    ),
    (
        "session.stream.move_reply_timeout_s",
        "A move or wrist target unanswered this long beyond its own motion is given up, s (the firmware answers it once it is planned).",
    ),
    (
        "session.stream.max_stop_latency_s",
        "The stated quick-stop latency bound, s: no move is sent while the motion in flight would exceed it.",
    ),
    (
        "session.safety",
        "The safety gate every line passes before any device: finite, reachable, bounded step, wrist 0-180.",
    ),
    (
        "session.safety.max_speed_mm_s",
        "Fastest tool speed between consecutive moves, mm/s (widened to cover retarget.max_speed_mm_s).",
    ),
    (
        "session.safety.step_slack_mm",
        "Step allowed on top of the speed bound (rounding, a delayed reply), mm.",
    ),
    (
        "session.safety.slow_feed_mm_min",
        "Moves at or below this feedrate may be of any length (homing, the return after a stop), mm/min.",
    ),
    (
        "session.safety.max_feed_mm_min",
        "No move is faster than this, mm/min.",
    ),
    ("estimate", "Frames -> 24 SMPL joints (BlazePose GHUM)."),
    (
        "estimate.fov_deg",
        "Horizontal field of view of the camera, degrees. Or give intrinsics = [fx, fy, cx, cy] (pixels).",
    ),
    (
        "estimate.intrinsics",
        "Calibrated intrinsics [fx, fy, cx, cy], pixels; replaces fov_deg.",
    ),
    (
        "estimate.tracking",
        "Follow the person from frame to frame; false runs the detector on every frame.",
    ),
    (
        "estimate.threads",
        "ONNX Runtime intra-op threads per network; 0: two where the machine has them.",
    ),
    ("estimate.decoder_threads", "FFmpeg decoder threads."),
    (
        "estimate.prefetch_frames",
        "Decoded frames waiting for the estimator, at most (live sources keep only the newest).",
    ),
    (
        "estimate.images_fps",
        "Frame rate assumed for an image folder.",
    ),
    (
        "estimate.min_detection_score",
        "Person detector score threshold, 0-1.",
    ),
    (
        "estimate.min_tracking_flag",
        "Tracking confidence below which the person is searched for again, 0-1.",
    ),
    ("twin", "The MuJoCo twin's check of every command log."),
    (
        "twin.settle_s",
        "Time after a move's nominal end before its reach is judged, s.",
    ),
    (
        "twin.reach_tolerance_mm",
        "A target missed by more than this is a reach violation, mm.",
    ),
    (
        "live",
        "Live safety (a camera, --realtime, --real): when the source stalls or the person leaves.",
    ),
    (
        "live.stall_ms",
        "No new frame for this long holds the arm where it is, ms.",
    ),
    (
        "live.stall_stop_s",
        "A stall or a failed source longer than this ends the run: slow stop and return home, s.",
    ),
    (
        "live.lost_person_s",
        "Nobody in the picture for this long sends the arm home slowly (it follows again when someone is back), s.",
    ),
    ("record", "Outputs."),
    (
        "record.dir",
        "Folder for command logs, summaries and recordings when no path is given.",
    ),
    (
        "demo",
        "esfp demo: the built-in motion, corrupted like a monocular estimate.",
    ),
    ("demo.noise_profile", "complex, train or none."),
    (
        "demo.seed",
        "Seed of the noise (the same seed gives the same demo).",
    ),
    (
        "demo.smoother",
        "A smoother name, or auto: the best one available.",
    ),
];

/// The documentation of a dotted key, if any.
pub fn key_doc(dotted: &str) -> Option<&'static str> {
    KEY_DOCS
        .iter()
        .find(|(key, _)| *key == dotted)
        .map(|(_, doc)| *doc)
}

/// The dotted path of a line of serialised TOML (`table.key`, or the table's name for a header), given the table
/// the line is in; `None` for blank lines.
fn dotted_path(line: &str, table: &mut String) -> Option<String> {
    let line = line.trim();
    if let Some(name) = line.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
        *table = name.to_string();
        return Some(table.clone());
    }
    let (key, _) = line.split_once(" = ")?;
    Some(if table.is_empty() {
        key.to_string()
    } else {
        format!("{table}.{key}")
    })
}

#[cfg(test)]
fn dotted_keys(plain: &str) -> Vec<String> {
    let mut table = String::new();
    plain
        .lines()
        .filter_map(|line| dotted_path(line, &mut table))
        .collect()
}

/// The default configuration as TOML, every table and key preceded by its comment.
pub fn default_toml() -> String {
    let plain = match toml::to_string(&Config::default()) {
        Ok(text) => text,
        // Serialising plain structs of numbers and strings cannot fail; say so in the output rather than panic.
        Err(error) => {
            return format!("# the default configuration could not be written: {error}\n");
        }
    };
    let mut out = String::from(
        "# ESFP configuration (esfp config default). Every table and key is optional; a missing one takes the\n\
         # default shown here, an unknown one is an error. Use with: esfp run --config FILE, esfp demo --config FILE\n",
    );
    let mut table = String::new();
    for line in plain.lines() {
        if let Some(dotted) = dotted_path(line, &mut table) {
            if line.trim_start().starts_with('[') && !out.ends_with("\n\n") {
                out.push('\n');
            }
            if let Some(doc) = key_doc(&dotted) {
                out.push_str(&format!("# {doc}\n"));
            }
            out.push_str(line);
            out.push('\n');
            // An optional key has no default to print; show its form commented out.
            if dotted == "estimate.fov_deg" {
                out.push_str("# intrinsics = [1000.0, 1000.0, 640.0, 360.0]\n");
            }
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_default_parses_back_to_the_default() {
        let text = default_toml();
        let parsed = Config::from_toml(&text, Path::new("default.toml")).unwrap();
        assert_eq!(parsed, Config::default());
    }

    #[test]
    fn every_printed_table_and_key_is_documented() {
        let plain = toml::to_string(&Config::default()).unwrap();
        let keys = dotted_keys(&plain);
        assert!(keys.len() > 40, "{keys:?}");
        for dotted in keys {
            assert!(key_doc(&dotted).is_some(), "no comment for `{dotted}`");
        }
        assert!(key_doc("estimate.intrinsics").is_some());
    }
}
