//! Every setting of the retargeter in one serde struct, so the project's TOML file can hold it as a table.
//!
//! Defaults follow the reference system (skeleton-to-uarm, see ../shared/design/UARM.md) where it had a number,
//! and are chosen conservatively (slow, small) where it had none.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::reach::ReachableSet;
use super::workspace::FitLimits;
use crate::skeleton::joint;

/// Which of the performer's arms drives the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum HumanArm {
    /// SMPL shoulder 17, elbow 19, wrist 21, hand 23.
    #[default]
    Right,
    /// SMPL shoulder 16, elbow 18, wrist 20, hand 22.
    Left,
}

/// SMPL indices of one arm's chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmJoints {
    /// The shoulder's SMPL index.
    pub shoulder: usize,
    /// The elbow's SMPL index.
    pub elbow: usize,
    /// The wrist's SMPL index.
    pub wrist: usize,
    /// The hand's SMPL index (the wrist servo follows wrist → hand).
    pub hand: usize,
}

impl HumanArm {
    /// The SMPL joints of this arm.
    pub fn joints(self) -> ArmJoints {
        match self {
            HumanArm::Right => ArmJoints {
                shoulder: joint::RIGHT_SHOULDER,
                elbow: joint::RIGHT_ELBOW,
                wrist: joint::RIGHT_WRIST,
                hand: joint::RIGHT_HAND,
            },
            HumanArm::Left => ArmJoints {
                shoulder: joint::LEFT_SHOULDER,
                elbow: joint::LEFT_ELBOW,
                wrist: joint::LEFT_WRIST,
                hand: joint::LEFT_HAND,
            },
        }
    }
}

/// The rotation from the human frame (x forward, y left, z up) to the robot frame (x forward from the base, z up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum RobotFromHuman {
    /// The reference system's side mounting: robot = (h_x, h_z, −h_y). The arm's horizontal plane holds the
    /// performer's sagittal plane, so raising the hand sweeps the base round and a sideways move changes height.
    Side,
    /// The arm stands in front of the performer, facing them, and moves like their mirror image:
    /// robot = (h_x, −h_y, h_z). Reaching towards the arm moves the tool towards the performer.
    /// Needs an offset that puts the performer's shoulder in front of the base (e.g. x = 200 mm), and still
    /// clips raised-arm motion heavily, since the uArm cannot reach above its own shoulder by much: on the Bandai
    /// Namco `wave-right-hand` clip 54–100% of the ticks for the offsets tried, against 19% for `side`.
    Mirror,
    /// Any other mounting, rows of the 3×3 matrix (robot = M · human). Must be finite and invertible.
    Matrix([[f64; 3]; 3]),
}

impl RobotFromHuman {
    /// The rotation robot_from_human of this mounting (robot = M · human).
    pub fn matrix(&self) -> Matrix3<f64> {
        match self {
            RobotFromHuman::Side => Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0),
            RobotFromHuman::Mirror => Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0),
            RobotFromHuman::Matrix(rows) => Matrix3::from_fn(|r, c| rows[r][c]),
        }
    }
}

/// Where the performer's shoulder sits in the robot frame and how the frames are turned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Calibration {
    /// Default: `side`, the reference system's mounting.
    pub robot_from_human: RobotFromHuman,
    /// Added after rotating and scaling, robot frame, mm. Default (0, 0, 20) as in the reference system.
    pub offset_in_robot_mm: [f64; 3],
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration {
            robot_from_human: RobotFromHuman::Side,
            offset_in_robot_mm: [0.0, 0.0, 20.0],
        }
    }
}

impl Calibration {
    /// The `affine` mapping's offset, robot frame, mm.
    pub fn offset(&self) -> Vector3<f64> {
        Vector3::from(self.offset_in_robot_mm)
    }
}

/// How the wrist servo is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum WristMode {
    /// Turn the tool with the hand's heading (wrist → hand) about the vertical axis.
    #[default]
    FollowHand,
    /// Keep the servo at `fixed_deg`, as the reference system did.
    Fixed,
}

/// How the wrist servo follows the hand (`[retarget.wrist]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WristConfig {
    /// Whether the servo follows the hand or stays fixed. Default follow_hand.
    pub mode: WristMode,
    /// Servo angle when fixed and before the first hand direction is seen (90 = centred).
    pub fixed_deg: u8,
    /// Servo speed limit, degrees per second. Default 180.
    pub max_speed_deg_s: f64,
    /// A heading change smaller than this is not sent, degrees. Default 2.
    pub deadband_deg: f64,
    /// A wrist → hand vector whose horizontal part (robot frame) is shorter than this has no usable heading, m.
    pub min_hand_length_m: f64,
}

impl Default for WristConfig {
    fn default() -> Self {
        WristConfig {
            mode: WristMode::FollowHand,
            fixed_deg: 90,
            max_speed_deg_s: 180.0,
            deadband_deg: 2.0,
            min_hand_length_m: 0.02,
        }
    }
}

/// When the estimate of the arm is uncertain, the arm slows down and finally holds still.
/// The measure is the largest trace of the filtered covariance over the shoulder, elbow, wrist and hand, m².
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UncertaintyConfig {
    /// At or below this trace the arm moves at full speed. Default 0.007 m² (about 4.8 cm per axis): the round value
    /// just under 1.5 × the largest 99.9th percentile of this measure for `hpstm` with the calibrated covariance of
    /// the default model (assets/models/hpstm-bodies.json, `covariance_calibration`, with its speed bank) over every
    /// evaluation with ordinary noise — Bandai test performers, raw-CMU clip and demo skeleton, profiles `complex`
    /// and `blazepose` (training/results/hpstm-bank) — which is 5.0e-3 m² (`right_arm_trace_p999_m2` of `esfp
    /// eval`, raw-CMU clip with `blazepose` noise); the margin is for the rarer peaks of ordinary noise (the
    /// `blazepose` stream of tests/it/hpstm_uncertainty.rs reaches 1.8e-3, and 7.5e-3 on the frames next to
    /// its occluded second), while an arm the estimator guesses (its input jumping 10-20 cm) has a median of about
    /// 1.3e-2 over that second and slows at once. `hpstm-k2`, which sees two frames ahead, reaches 1.4e-2 m² on
    /// the test performers (`complex` and `blazepose`) and has a 99th percentile of 9.4e-3 on the raw-CMU clip with
    /// `blazepose` noise: with it ordinary noise slows the arm on up to a few frames in 100.
    pub slow_trace_m2: f64,
    /// At or above this trace the arm holds; in between the speed falls linearly. Default 0.0175 m² (about 7.6 cm per
    /// axis), 2.5 × the slow threshold.
    pub hold_trace_m2: f64,
}

impl Default for UncertaintyConfig {
    fn default() -> Self {
        UncertaintyConfig {
            slow_trace_m2: 0.007,
            hold_trace_m2: 0.0175,
        }
    }
}

/// How the performer's arm-relative wrist becomes a tool target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum MappingMode {
    /// The performer's whole reach (the ball of their arm's length around the shoulder, turned by the calibration)
    /// is mapped per axis onto the largest axis-aligned ellipsoid inside the firmware's reachable set (kept
    /// `boundary_margin_mm` from its boundary and above `min_tool_height_mm`): reachable by construction,
    /// monotone along every axis, and shrunk around its running centre when it is faster than the arm
    /// (`[retarget.amplitude]`). `robot_reach_mm` and the calibration's offset are not used.
    #[default]
    Workspace,
    /// The reference system's mapping: rotated, scaled by `robot_reach_mm` / arm length, offset, and projected
    /// onto the reachable set where it falls outside (the arm then stops at the boundary).
    Affine,
}

/// The amplitude gain of the `workspace` mapping: when the mapped motion is faster than `max_speed_mm_s`, it is
/// shrunk around its running centre (rather than trailed), so the tool traces the same shape in time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AmplitudeConfig {
    /// The smallest gain (1 = full size); 1 turns the gain off. Default 0.5: the motion is never shrunk below half
    /// its size; where even that is too fast, the arm trails.
    pub floor: f64,
    /// Time constant of the gain's recovery and of the speed estimate it follows, s. Default 3.
    pub adapt_time_s: f64,
    /// Time constant of the running centre the motion is shrunk around, s. Default 10.
    pub centre_time_s: f64,
    /// Along every axis, the tool motion that a rising gain and the centre's drift may add in one tick, as a share
    /// of the motion the performer's own step makes there. Default 0.1. Bounding it keeps a held pose still and
    /// the traced shape undistorted; 0 freezes the recovery and the centre while the gain is below 1.
    pub adapt_share: f64,
}

impl Default for AmplitudeConfig {
    fn default() -> Self {
        AmplitudeConfig {
            floor: 0.5,
            adapt_time_s: 3.0,
            centre_time_s: 10.0,
            adapt_share: 0.1,
        }
    }
}

/// All retargeting settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetargetConfig {
    /// Which arm drives the robot. Default right.
    pub arm: HumanArm,
    /// `workspace` (default) or `affine` (see [`MappingMode`]).
    pub mapping: MappingMode,
    /// How far the `workspace` mapping keeps from the reachable set's boundary, mm. Default 5: the firmware's
    /// float32 rounding and its straight-path check then never reject a step.
    pub boundary_margin_mm: f64,
    /// The lowest tool height the `workspace` mapping uses, robot frame, mm. Default 0: the desk top the arm
    /// stands on.
    pub min_tool_height_mm: f64,
    /// The `workspace` ellipsoid's longest semi-axis is at most this times its shortest. Default 1.5: 1 keeps the
    /// shapes the person draws in proportion but uses less of the workspace; the reachable set alone would allow
    /// about 3 (240 mm sideways against 80 mm up), which stretches sideways motion threefold and asks the arm for
    /// that much more speed.
    pub max_axis_ratio: f64,
    /// The `workspace` mapping's amplitude gain (`[retarget.amplitude]`).
    pub amplitude: AmplitudeConfig,
    /// How the performer stands relative to the arm (`[retarget.calibration]`).
    pub calibration: Calibration,
    /// L_r: the robot distance that a fully stretched human arm maps to, mm. Default 300. The reference system used
    /// 400, which puts a stretched arm beyond the firmware's reach (about 360 mm at best) in most directions; on
    /// the Bandai Namco `wave-right-hand` clip 400 clips 64% of the ticks, 300 clips 19%.
    pub robot_reach_mm: f64,
    /// λ₀ used until a plausible arm length has been seen, mm per m. Default 180 (reference system); small on
    /// purpose, since an unknown scale should move the arm little.
    pub fallback_scale_mm_per_m: f64,
    /// Arm lengths (upper arm + forearm) outside [min, max] are implausible and ignored, m. Defaults 0.1 and 1.5.
    pub min_arm_length_m: f64,
    /// See `min_arm_length_m`.
    pub max_arm_length_m: f64,
    /// Time constant of the exponential smoothing of the arm length, s. Default 1.
    pub scale_time_constant_s: f64,
    /// Commands per second, 1–60. Default 40: a frame waits for the next tick before its first command, and at
    /// 40 Hz that wait (at most 25 ms) keeps a live run's frame-to-command latency within the smoother's
    /// look-ahead + 50 ms; the firmware's serial link and planner keep up with it (60 Hz is the highest allowed).
    pub command_rate_hz: f64,
    /// Tool speed limit; no step between consecutive commands is longer than this × tick, mm/s. Default 200.
    pub max_speed_mm_s: f64,
    /// A target closer than this to the last command is not sent (against dither), mm. Default 1.
    pub deadband_mm: f64,
    /// Where the arm starts (the session homes it there first), robot frame, mm. Default (200, 0, 150).
    pub home_in_robot_mm: [f64; 3],
    /// The wrist servo (`[retarget.wrist]`).
    pub wrist: WristConfig,
    /// Slowing and holding on uncertain poses (`[retarget.uncertainty]`).
    pub uncertainty: UncertaintyConfig,
}

impl Default for RetargetConfig {
    fn default() -> Self {
        RetargetConfig {
            arm: HumanArm::Right,
            mapping: MappingMode::Workspace,
            boundary_margin_mm: 5.0,
            min_tool_height_mm: 0.0,
            max_axis_ratio: 1.5,
            amplitude: AmplitudeConfig::default(),
            calibration: Calibration::default(),
            robot_reach_mm: 300.0,
            fallback_scale_mm_per_m: 180.0,
            min_arm_length_m: 0.1,
            max_arm_length_m: 1.5,
            scale_time_constant_s: 1.0,
            command_rate_hz: 40.0,
            max_speed_mm_s: 200.0,
            deadband_mm: 1.0,
            home_in_robot_mm: [200.0, 0.0, 150.0],
            wrist: WristConfig::default(),
            uncertainty: UncertaintyConfig::default(),
        }
    }
}

/// A setting that cannot work, named by its key in the `[retarget]` table.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    /// A setting lies outside its allowed range.
    #[error("retarget.{key} = {value} is out of range: it must lie in [{min}, {max}]")]
    OutOfRange {
        /// The setting's key in the `[retarget]` table.
        key: &'static str,
        /// The value given.
        value: f64,
        /// The smallest allowed value.
        min: f64,
        /// The largest allowed value.
        max: f64,
    },
    /// The calibration matrix `calibration.robot_from_human` has a non-finite entry or is singular.
    #[error("retarget.calibration.robot_from_human matrix is not usable: {reason}")]
    BadMatrix {
        /// What is wrong with the matrix, in words.
        reason: &'static str,
    },
    /// The uncertainty's hold threshold is not above its slow threshold.
    #[error(
        "retarget.uncertainty.hold_trace_m2 ({hold}) must be larger than slow_trace_m2 ({slow})"
    )]
    UncertaintyOrder {
        /// The configured `uncertainty.slow_trace_m2`, m².
        slow: f64,
        /// The configured `uncertainty.hold_trace_m2`, m².
        hold: f64,
    },
    /// No workspace ellipsoid fits the reachable set with these settings.
    #[error(transparent)]
    Workspace(#[from] super::workspace::WorkspaceError),
}

/// Highest command rate the arm's serial link and planner keep up with (the reference system's 60 Hz).
pub const MAX_COMMAND_RATE_HZ: f64 = 60.0;

/// Largest magnitude of an entry of `calibration.robot_from_human`'s matrix.
const MAX_MATRIX_ENTRY: f64 = 10.0;

fn check_range(key: &'static str, value: f64, min: f64, max: f64) -> Result<(), ConfigError> {
    // Written so that NaN fails too.
    if value >= min && value <= max {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key,
            value,
            min,
            max,
        })
    }
}

impl RetargetConfig {
    /// Every setting in its range (the error names the key).
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range(
            "command_rate_hz",
            self.command_rate_hz,
            1.0,
            MAX_COMMAND_RATE_HZ,
        )?;
        check_range("robot_reach_mm", self.robot_reach_mm, 1.0, 2000.0)?;
        check_range(
            "fallback_scale_mm_per_m",
            self.fallback_scale_mm_per_m,
            1.0,
            5000.0,
        )?;
        check_range("min_arm_length_m", self.min_arm_length_m, 0.01, 10.0)?;
        check_range(
            "max_arm_length_m",
            self.max_arm_length_m,
            self.min_arm_length_m,
            10.0,
        )?;
        check_range(
            "scale_time_constant_s",
            self.scale_time_constant_s,
            0.0,
            60.0,
        )?;
        check_range("max_speed_mm_s", self.max_speed_mm_s, 1.0, 2000.0)?;
        check_range("deadband_mm", self.deadband_mm, 0.0, 50.0)?;
        check_range("boundary_margin_mm", self.boundary_margin_mm, 0.0, 50.0)?;
        check_range(
            "min_tool_height_mm",
            self.min_tool_height_mm,
            -1000.0,
            1000.0,
        )?;
        check_range("max_axis_ratio", self.max_axis_ratio, 1.0, 10.0)?;
        check_range("amplitude.floor", self.amplitude.floor, 0.05, 1.0)?;
        check_range(
            "amplitude.adapt_time_s",
            self.amplitude.adapt_time_s,
            0.05,
            60.0,
        )?;
        check_range(
            "amplitude.centre_time_s",
            self.amplitude.centre_time_s,
            0.05,
            600.0,
        )?;
        check_range(
            "amplitude.adapt_share",
            self.amplitude.adapt_share,
            0.0,
            1.0,
        )?;
        for (key, value) in [
            ("home_in_robot_mm", &self.home_in_robot_mm),
            (
                "calibration.offset_in_robot_mm",
                &self.calibration.offset_in_robot_mm,
            ),
        ] {
            for component in value {
                check_range(key, *component, -1000.0, 1000.0)?;
            }
        }
        check_range(
            "wrist.fixed_deg",
            f64::from(self.wrist.fixed_deg),
            0.0,
            180.0,
        )?;
        check_range(
            "wrist.max_speed_deg_s",
            self.wrist.max_speed_deg_s,
            1.0,
            3600.0,
        )?;
        check_range("wrist.deadband_deg", self.wrist.deadband_deg, 0.0, 90.0)?;
        check_range(
            "wrist.min_hand_length_m",
            self.wrist.min_hand_length_m,
            0.0,
            1.0,
        )?;
        check_range(
            "uncertainty.slow_trace_m2",
            self.uncertainty.slow_trace_m2,
            0.0,
            100.0,
        )?;
        check_range(
            "uncertainty.hold_trace_m2",
            self.uncertainty.hold_trace_m2,
            0.0,
            100.0,
        )?;
        if self.uncertainty.hold_trace_m2 <= self.uncertainty.slow_trace_m2 {
            return Err(ConfigError::UncertaintyOrder {
                slow: self.uncertainty.slow_trace_m2,
                hold: self.uncertainty.hold_trace_m2,
            });
        }
        let matrix = self.calibration.robot_from_human.matrix();
        if matrix.iter().any(|value| !value.is_finite()) {
            return Err(ConfigError::BadMatrix {
                reason: "it has a non-finite entry",
            });
        }
        // A rotation's entries lie in [-1, 1]; the bound leaves room for a scaled mounting, while an entry far
        // beyond it would throw the mapped wrist out of any workspace.
        if matrix.iter().any(|value| value.abs() > MAX_MATRIX_ENTRY) {
            return Err(ConfigError::BadMatrix {
                reason: "it has an entry outside [-10, 10] (a rotation's entries lie in [-1, 1])",
            });
        }
        if matrix.determinant().abs() < 1e-6 {
            return Err(ConfigError::BadMatrix {
                reason: "it is singular (determinant near 0)",
            });
        }
        Ok(())
    }

    /// [`Self::validate`], and for the `workspace` mapping the fit of its ellipsoid inside `reach` (what
    /// [`super::Retargeter::new`] fits), so that settings which leave the mapping no room, such as a tool height
    /// floor above the arm's reach, are refused with the other settings.
    pub fn validate_for<R: ReachableSet + ?Sized>(&self, reach: &R) -> Result<(), ConfigError> {
        self.validate()?;
        if self.mapping == MappingMode::Workspace {
            reach.workspace(&Vector3::from(self.home_in_robot_mm), self.fit_limits())?;
        }
        Ok(())
    }

    /// What the `workspace` mapping's fit must keep.
    pub fn fit_limits(&self) -> FitLimits {
        FitLimits {
            margin_mm: self.boundary_margin_mm,
            floor_mm: self.min_tool_height_mm,
            max_axis_ratio: self.max_axis_ratio,
        }
    }

    /// Seconds between commands.
    pub fn tick_s(&self) -> f64 {
        1.0 / self.command_rate_hz
    }

    /// The same settings with the amplitude gain off (full size), for `playback = "fit"`, which slows the motion
    /// down instead of shrinking it.
    pub fn full_size(&self) -> RetargetConfig {
        RetargetConfig {
            amplitude: AmplitudeConfig {
                floor: 1.0,
                ..self.amplitude.clone()
            },
            ..self.clone()
        }
    }

    /// The longest step between two consecutive commands, mm.
    pub fn max_step_mm(&self) -> f64 {
        self.max_speed_mm_s * self.tick_s()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let config = RetargetConfig::default();
        config.validate().unwrap();
        let text = toml::to_string(&config).unwrap();
        let back: RetargetConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn presets_and_matrices_parse_from_toml() {
        let mirror: RetargetConfig =
            toml::from_str("[calibration]\nrobot_from_human = \"mirror\"\n").unwrap();
        assert_eq!(
            mirror.calibration.robot_from_human.matrix() * Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(1.0, -2.0, 3.0)
        );
        let side = RetargetConfig::default();
        assert_eq!(
            side.calibration.robot_from_human.matrix() * Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(1.0, 3.0, -2.0)
        );
        let explicit: RetargetConfig = toml::from_str(
            "[calibration]\nrobot_from_human = { matrix = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]] }\n",
        )
        .unwrap();
        assert_eq!(
            explicit.calibration.robot_from_human.matrix() * Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(2.0, -1.0, 3.0)
        );
        explicit.validate().unwrap();
    }

    #[test]
    fn bad_settings_name_their_key() {
        let config = RetargetConfig {
            command_rate_hz: 120.0,
            ..RetargetConfig::default()
        };
        let message = config.validate().unwrap_err().to_string();
        assert!(message.contains("retarget.command_rate_hz"), "{message}");
        let singular = RetargetConfig {
            calibration: Calibration {
                robot_from_human: RobotFromHuman::Matrix([[1.0, 0.0, 0.0]; 3]),
                ..Calibration::default()
            },
            ..RetargetConfig::default()
        };
        assert!(matches!(
            singular.validate(),
            Err(ConfigError::BadMatrix { .. })
        ));
        let unknown = toml::from_str::<RetargetConfig>("max_sped_mm_s = 3\n");
        assert!(unknown.is_err());
    }
}
