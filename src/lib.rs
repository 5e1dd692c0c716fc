//! ESFP: monocular video of a person → verified trajectories for a uArm Swift Pro.
//!
//! A frame travels through the stages in this order, one module each:
//! `estimate` (video → 24 SMPL joints) → `smooth` (temporal smoothing with per-joint covariance) → `filter`
//! (covariance-weighted fusion) → `retarget` (right arm → arm target) → `arm` (G-code, firmware kinematics,
//! emulator, serial) → `twin` (MuJoCo model that executes every command) → `record` (timelines and reports).
//! `skeleton`, `motion`, `noise` and `metrics` are the shared vocabulary of the benchmark and the training.

pub mod arm;
pub mod config;
pub mod demo;
pub mod estimate;
pub mod files;
pub mod filter;
pub mod fuzz;
pub mod interrupt;
pub mod metrics;
pub mod motion;
pub mod native;
pub mod noise;
pub mod pipeline;
pub mod record;
pub mod retarget;
pub mod skeleton;
pub mod smooth;
pub mod twin;
