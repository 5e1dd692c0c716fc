//! The twin as the emulator's [`Plant`]: the firmware's joint setpoints become MuJoCo servo targets, its encoder
//! reads come from the simulated joints.

use mujoco_rs::prelude::*;

use super::Twin;
use crate::arm::emulator::Plant;
use crate::arm::kinematics::JointAngles;

/// The name the emulator's docs use for the twin in its role as a plant.
pub type TwinPlant = Twin;

impl Plant for Twin {
    fn command(&mut self, joints: &JointAngles, wrist_deg: f64) {
        Twin::command(self, joints, wrist_deg);
    }

    fn advance(&mut self, dt_s: f64) {
        Twin::advance(self, dt_s);
    }

    fn measured(&self) -> (JointAngles, f64) {
        Twin::measured(self)
    }

    fn tool_site_mm(&self) -> Option<nalgebra::Vector3<f64>> {
        Some(Twin::tool_mm(self))
    }

    /// Detached steppers hold nothing: MuJoCo's actuation is switched off and the arm hangs on its joint limits.
    fn set_attached(&mut self, attached: bool) {
        let flag = MjtDisableBit::mjDSBL_ACTUATION as i32;
        let option = self.data_mut().model_opt_mut();
        if attached {
            option.disableflags &= !flag;
        } else {
            option.disableflags |= flag;
        }
    }
}
