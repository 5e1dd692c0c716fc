//! The digital twin: a MuJoCo model of the uArm Swift Pro, built at run time from our URDF
//! (`assets/uarm_swift_pro.urdf`), that executes every command the firmware emulator accepts.
//!
//! - [`joints`]: the one mapping between firmware angles (B, L, R, wrist servo) and the URDF's joints.
//! - [`model`]: URDF → validated [`mujoco_rs::wrappers::MjSpec`] with actuators, linkage constraints, tool site,
//!   sensors; the desk scene (`scenes/desk.xml`) around it; MJCF export.
//! - [`sim`]: [`Twin`], the running simulation (set poses, drive the servos, read the encoders and the tool site).
//! - [`plant`]: the twin as the firmware emulator's [`crate::arm::emulator::Plant`] ([`TwinPlant`]).
//! - [`poses`]: named tool positions (home, reach, ...) for pictures and checks.
//! - [`replay`]: runs a G-code log through the emulator and the twin and checks that the arm really got there.
//! - `render` (feature `render`): offscreen PNG frames of the desk scene.
//!
//! Frames and units: the twin's world frame is the robot frame of [`crate::arm::kinematics`] (origin on the base
//! plane under the base axis, x forward, z up) in metres inside MuJoCo; everything this module hands out is in mm
//! and degrees like the firmware.

use std::path::PathBuf;

pub mod joints;
pub mod model;
pub mod plant;
pub mod poses;
#[cfg(feature = "render")]
pub mod render;
pub mod replay;
pub mod sim;

pub use plant::TwinPlant;
pub use sim::Twin;

/// What can go wrong building or running the twin.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TwinError {
    /// A file (the URDF or the scene) could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The URDF could not be parsed.
    #[error("{path}: not a valid URDF: {message}")]
    Urdf {
        /// The URDF file.
        path: PathBuf,
        /// The parser's error, in words.
        message: String,
    },
    /// The URDF, or the model built from it, lacks a joint the twin needs.
    #[error(
        "{path}: the URDF has no joint named `{joint}` (the twin needs base_yaw, shoulder, crank, elbow, rear_rod, wrist_pitch, wrist_yaw)"
    )]
    MissingJoint {
        /// The URDF file.
        path: PathBuf,
        /// The missing joint's name.
        joint: String,
    },
    /// The model built from the URDF lacks a link the twin needs (the flange the tool site rides on).
    #[error("{path}: the URDF has no link named `{link}`")]
    MissingLink {
        /// The URDF file.
        path: PathBuf,
        /// The missing link's name.
        link: String,
    },
    /// A URDF joint is not what the joint mapping assumes (its type, links, axis, frame, limits or mimic).
    #[error("{path}: joint `{joint}` {problem}")]
    BadJoint {
        /// The URDF file.
        path: PathBuf,
        /// The joint's name.
        joint: String,
        /// What is wrong with the joint, in words.
        problem: String,
    },
    /// A dimension of the URDF differs from the firmware kinematics by more than the tolerance.
    #[error(
        "{path}: the URDF's {what} is {urdf_mm:.4} mm but the firmware kinematics say {firmware_mm:.4} mm"
    )]
    GeometryMismatch {
        /// The URDF file.
        path: PathBuf,
        /// Which dimension, in words.
        what: &'static str,
        /// The URDF's value, mm.
        urdf_mm: f64,
        /// The value the firmware kinematics call for, mm.
        firmware_mm: f64,
    },
    /// MuJoCo refused to build, compile or save the model or the scene.
    #[error("{path}: MuJoCo: {message}")]
    Mujoco {
        /// The URDF or scene file the model comes from.
        path: PathBuf,
        /// MuJoCo's error, in words.
        message: String,
    },
    /// The firmware's home position has no joint solution for the end effector, so there is no home keyframe.
    #[error("the firmware's home position is unreachable for this end effector: {message}")]
    HomeUnreachable {
        /// The inverse kinematics' error, in words.
        message: String,
    },
    /// The offscreen renderer could not start or could not draw or write a frame.
    #[error("rendering failed: {message}")]
    Render {
        /// What failed, in words.
        message: String,
    },
    /// A pose to render that [`poses`] does not name.
    #[error("unknown pose `{name}`; known poses: {known}")]
    UnknownPose {
        /// The name as given.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// A picture size outside what the scene's offscreen buffer holds.
    #[error(
        "width and height must be between 16x16 and {max_width}x{max_height} pixels (the scene's offscreen buffer), \
         got {width}x{height}"
    )]
    RenderSize {
        /// Width asked for, px.
        width: u32,
        /// Height asked for, px.
        height: u32,
        /// Largest width, px.
        max_width: u32,
        /// Largest height, px.
        max_height: u32,
    },
    /// The folder for the pictures could not be made.
    #[error("cannot create {}: {source}", path.display())]
    Output {
        /// The folder.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The compiled model lacks an element the twin looks up by name, or its home keyframe is unusable.
    #[error("the compiled model has no {kind} named `{name}`")]
    MissingElement {
        /// The kind of element (`joint`, `actuator`, `site`, `body`, `keyframe`, `usable keyframe`).
        kind: &'static str,
        /// The element's name.
        name: String,
    },
}
