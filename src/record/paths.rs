//! Every entity path and timeline a recording uses, in one place: the recorder, the blueprint, the read-back
//! check and the tests all name them through these constants.
//!
//! Two 3-D spaces: `human/...` in the performer's frame (x forward, y left, z up, metres) and `robot/...` in the
//! firmware's robot frame (x forward, z up, millimetres), where the arm, the mapped wrist target and the twin's
//! tool meet. `video/...` is the input image in pixels of the downscaled frame; `series/...` are scalar plots.

/// Frame index of the input (or command tick when there is no input frame), sequence timeline.
pub const TIMELINE_FRAME: &str = "frame";
/// Pipeline time since the run started, duration timeline, seconds.
pub const TIMELINE_TIME: &str = "time";

/// The performer's 3-D space (static view coordinates).
pub const HUMAN: &str = "human";
/// The estimator's joints, before smoothing: points and bone line strips.
pub const HUMAN_RAW_JOINTS: &str = "human/raw/joints";
/// Bone line strips of the estimator's joints, before smoothing.
pub const HUMAN_RAW_BONES: &str = "human/raw/bones";
/// The smoothed joints the retargeter followed.
pub const HUMAN_SMOOTHED_JOINTS: &str = "human/smoothed/joints";
/// Bone line strips of the smoothed joints.
pub const HUMAN_SMOOTHED_BONES: &str = "human/smoothed/bones";
/// 1-σ ellipsoids of the arm joints' covariance (shoulders, elbows, wrists), when the smoother gives one.
pub const HUMAN_COVARIANCE: &str = "human/smoothed/covariance";

/// The robot's 3-D space (static view coordinates).
pub const ROBOT: &str = "robot";
/// The arm posed from the twin's joints: link line strip, joint points, base and link boxes.
pub const ROBOT_ARM_LINKS: &str = "robot/arm/links";
/// Joint points of the posed arm.
pub const ROBOT_ARM_JOINTS: &str = "robot/arm/joints";
/// Boxes of the posed arm's base: the plate and the turntable column.
pub const ROBOT_ARM_BASE: &str = "robot/arm/base";
/// The performer's wrist mapped into the robot frame (before projection onto the reachable set), and its trail.
pub const ROBOT_TARGET: &str = "robot/target";
/// The mapped wrist target's trail: its recent positions as a line strip.
pub const ROBOT_TARGET_TRAIL: &str = "robot/target_trail";
/// The goal after projection onto the firmware's reachable set (differs from the target on clipped ticks).
pub const ROBOT_GOAL: &str = "robot/goal";
/// The twin's tool point, and its trail.
pub const ROBOT_TOOL: &str = "robot/tool";
/// The twin's tool trail: its recent positions as a line strip.
pub const ROBOT_TOOL_TRAIL: &str = "robot/tool_trail";
/// The boundary of the firmware's reachable set (static line strips, logged once).
pub const ROBOT_REACHABLE: &str = "robot/reachable";

/// The downscaled input frame and the 2-D landmarks drawn on it.
pub const VIDEO: &str = "video";
/// The downscaled input frame, JPEG.
pub const VIDEO_IMAGE: &str = "video/image";
/// The 2-D joints found in the frame (points, bones under `video/landmarks/bones`), px of the downscaled frame.
pub const VIDEO_LANDMARKS: &str = "video/landmarks";

/// Scalar series.
pub const SERIES: &str = "series";
/// Distance from the twin's tool to the last move target, mm (the run's tracking error).
pub const SERIES_TRACKING_ERROR: &str = "series/tracking_error_mm";
/// 1 on a tick whose mapped wrist had to be projected onto the reachable set, else 0.
pub const SERIES_CLIPPED: &str = "series/events/clipped";
/// Number of E22 rejections among the tick's replies.
pub const SERIES_REJECTED_E22: &str = "series/events/rejected_e22";
/// Command latency: tick to the device's acknowledgement, ms.
pub const SERIES_LATENCY_COMMAND: &str = "series/latency_ms/command";
/// Wall time of the tick's retargeting, submitting and device pumping, ms.
pub const SERIES_LATENCY_TICK: &str = "series/latency_ms/tick";
/// Ticks per second of wall time, over a sliding window.
pub const SERIES_FPS: &str = "series/fps";

/// The run summary as markdown (static).
pub const SUMMARY: &str = "summary";

/// Paths that every recording of a run (`esfp run --record`) has, whatever the input.
pub const RUN_PATHS: [&str; 12] = [
    HUMAN_RAW_JOINTS,
    HUMAN_RAW_BONES,
    ROBOT_ARM_LINKS,
    ROBOT_ARM_JOINTS,
    ROBOT_ARM_BASE,
    ROBOT_TARGET,
    ROBOT_TOOL,
    SERIES_TRACKING_ERROR,
    SERIES_CLIPPED,
    SERIES_REJECTED_E22,
    SERIES_LATENCY_TICK,
    SERIES_FPS,
];
