//! ESFP: monocular video of a person → verified trajectories for a uArm Swift Pro.
//!
//! A frame travels through the stages in this order, one module each:
//! [`estimate`] (video → 24 SMPL joints) → [`smooth`] (temporal smoothing with per-joint covariance) → [`filter`]
//! (covariance-weighted fusion) → [`retarget`] (right arm → arm target) → [`arm`] (G-code, firmware kinematics,
//! emulator, serial) → [`twin`] (MuJoCo model that executes every command) → [`record`] (timelines and reports).
//! [`pipeline`] wires them into one stream. [`skeleton`], [`motion`], [`noise`] and [`metrics`] are the shared
//! vocabulary of the benchmark and the training.
//!
//! The types a user of the library touches first are re-exported here: the smoother interface and its registry
//! ([`Smoother`], [`smooth_clip`], [`by_name`]), the arm's commands and kinematics ([`ArmCommand`], [`Kinematics`]),
//! the twin ([`Twin`]), the configuration ([`Config`]) and the pipeline's entry points ([`follow_in_twin`] for a
//! motion already in memory, [`execute`] for what `esfp run` runs: a joint file, a video, images or a camera).
//! Everything else stays reachable under its module path.

pub mod arm;
pub mod config;
pub mod demo;
pub mod estimate;
pub mod files;
pub mod filter;
pub mod interrupt;
pub mod metrics;
pub mod motion;
pub mod native;
pub mod noise;
pub mod pipeline;
pub mod progress;
pub mod record;
pub mod retarget;
pub mod skeleton;
pub mod smooth;
pub mod twin;

#[cfg(test)]
mod test_support;

/// # Example
///
/// A move encoded as the firmware reads it, and the firmware's answer parsed back:
///
/// ```
/// use esfp::ArmCommand;
/// use esfp::arm::Reply;
/// use nalgebra::Vector3;
///
/// let home = ArmCommand::MoveTo {
///     target_mm: Vector3::new(200.0, 0.0, 150.0),
///     feedrate_mm_per_min: 3000.0,
/// };
/// assert_eq!(home.to_line(Some(7))?, "#7 G0 X200 Y0 Z150 F3000\n");
/// assert!(matches!(Reply::parse("$7 ok"), Reply::Ok { id: Some(7), .. }));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[doc(inline)]
pub use arm::command::ArmCommand;

/// # Example
///
/// The firmware's inverse kinematics and back, and a target inside the base that it refuses:
///
/// ```
/// use esfp::{EndEffector, Kinematics};
/// use nalgebra::Vector3;
///
/// let kinematics = Kinematics::new(EndEffector::Normal);
/// let joints = kinematics.inverse(&Kinematics::HOME_MM)?;
/// assert!((kinematics.forward(&joints) - Kinematics::HOME_MM).norm() < 1e-6);
/// assert!(!kinematics.is_reachable(&Vector3::new(0.0, 0.0, 150.0)));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[doc(inline)]
pub use arm::kinematics::Kinematics;

#[doc(inline)]
pub use arm::kinematics::{EndEffector, JointAngles};
#[doc(inline)]
pub use config::Config;
#[doc(inline)]
pub use motion::Clip;

/// # Example
///
/// Two seconds of the built-in motion streamed through the Savitzky–Golay smoother, the retargeter and the MuJoCo
/// twin on the simulated clock, with the command log written to a temporary file:
///
/// ```
/// use std::sync::atomic::AtomicBool;
///
/// use esfp::pipeline::stream::{Hooks, MotionSource};
/// use esfp::pipeline::{HumanFrame, Motion, RunConfig};
/// use esfp::twin::replay::ReplaySettings;
///
/// let mut clip = esfp::motion::procedural::demo_clip();
/// clip.truncate(60);
/// // The demo motion is in the body frame, which is the human frame of the mapping.
/// let frames = clip.frames.iter().map(|pose| {
///     Some(HumanFrame { joints_in_human: *pose, covariance_in_human_m2: None })
/// });
/// let motion = Motion { fps: clip.fps, frames: frames.collect() };
/// let log = tempfile::NamedTempFile::new()?;
/// let outcome = esfp::follow_in_twin(
///     &mut MotionSource::new(motion),
///     &RunConfig::default(),
///     &ReplaySettings::default(),
///     log.path(),
///     &AtomicBool::new(false),
///     &mut Hooks::default(),
/// )?;
/// assert!(outcome.summary.commands > 0);
/// assert_eq!(outcome.summary.rejected_e22, 0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[doc(inline)]
pub use pipeline::source::follow_in_twin;

#[doc(inline)]
pub use pipeline::run::{RunRequest, execute};
#[doc(inline)]
pub use pipeline::{Motion, RunConfig, RunSummary};
#[doc(inline)]
pub use skeleton::Pose;
#[doc(inline)]
pub use smooth::{SmoothedFrame, Smoother, by_name, smooth_clip};
#[doc(inline)]
pub use twin::Twin;
