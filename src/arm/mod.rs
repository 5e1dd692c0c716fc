//! The uArm Swift Pro as the firmware (v3.2) sees it: its kinematics (the single source of truth for the arm's
//! geometry), the G-code it speaks, an emulator of it that drives any [`emulator::Plant`], and the command stream
//! that talks to the emulator or the real arm with the firmware's flow control.

pub mod command;
pub mod emulator;
pub mod kinematics;
pub mod link;
pub mod safety;
pub mod session;
pub mod soak;
pub mod stream;

pub use command::{ArmCommand, ErrorCode, Reply};
pub use emulator::{Emulator, EmulatorConfig, IdealPlant, Plant};
pub use kinematics::{EndEffector, JointAngles, Kinematics, ReachError};
