//! [`Twin`]: the running MuJoCo simulation of the arm, spoken to in firmware units.

use std::path::Path;

use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Vector3};

use super::TwinError;
use super::joints::{self, DrivenJoints, UrdfJoints};
use super::model;
use crate::arm::kinematics::{EndEffector, JointAngles};

/// The arm in MuJoCo: firmware degrees in, encoder degrees and the tool point (mm, robot frame) out.
pub struct Twin {
    data: MjData<Box<MjModel>>,
    /// qpos address of each joint in [`joints::ALL`] order.
    qpos_address: [usize; 7],
    /// qvel address of each joint in [`joints::ALL`] order.
    dof_address: [usize; 7],
    /// Actuator id of each joint in [`joints::DRIVEN`] order.
    actuator: [usize; 4],
    tool_site: usize,
    base_body: usize,
    /// Simulated time owed to [`Self::advance`] that did not fill a whole step yet.
    pending_s: f64,
    effector: EndEffector,
}

impl std::fmt::Debug for Twin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Twin")
            .field("time_s", &self.time_s())
            .field("effector", &self.effector)
            .finish_non_exhaustive()
    }
}

impl Twin {
    /// The arm alone (base at the world origin), from the URDF at `urdf`, at home.
    pub fn arm(urdf: &Path, effector: EndEffector) -> Result<Self, TwinError> {
        Self::from_model(model::arm_model(urdf, effector)?, effector)
    }

    /// The arm on the desk of `scene`, at home.
    pub fn desk(scene: &Path, urdf: &Path, effector: EndEffector) -> Result<Self, TwinError> {
        Self::from_model(model::scene_model(scene, urdf, effector)?, effector)
    }

    /// The shipped URDF, normal (suction cup) mode, arm alone.
    pub fn default_arm() -> Result<Self, TwinError> {
        Self::arm(&model::default_urdf_path(), EndEffector::Normal)
    }

    /// Wraps a compiled model that contains the arm (as built by [`model`]); starts at its `home` keyframe.
    pub fn from_model(compiled: MjModel, effector: EndEffector) -> Result<Self, TwinError> {
        let find = |kind: &'static str, object: MjtObjBase, name: &str| {
            compiled
                .name_to_id(object, name)
                .ok_or_else(|| TwinError::MissingElement {
                    kind,
                    name: name.to_string(),
                })
        };
        let mut qpos_address = [0; 7];
        let mut dof_address = [0; 7];
        for (slot, name) in joints::ALL.iter().enumerate() {
            let id = find("joint", MjtObjBase::mjOBJ_JOINT, name)?;
            qpos_address[slot] = compiled.jnt_qposadr()[id] as usize;
            dof_address[slot] = compiled.jnt_dofadr()[id] as usize;
        }
        let mut actuator = [0; 4];
        for (slot, name) in joints::DRIVEN.iter().enumerate() {
            actuator[slot] = find("actuator", MjtObjBase::mjOBJ_ACTUATOR, name)?;
        }
        let tool_site = find("site", MjtObjBase::mjOBJ_SITE, model::TOOL_SITE)?;
        let base_body = find("body", MjtObjBase::mjOBJ_BODY, model::BASE_BODY)?;
        let home = find("keyframe", MjtObjBase::mjOBJ_KEY, model::HOME_KEY)?;
        let mut data = MjData::new(Box::new(compiled));
        data.reset_keyframe(home)
            .map_err(|error| TwinError::MissingElement {
                kind: "usable keyframe",
                name: format!("{} ({error})", model::HOME_KEY),
            })?;
        data.forward();
        Ok(Self {
            data,
            qpos_address,
            dof_address,
            actuator,
            tool_site,
            base_body,
            pending_s: 0.0,
            effector,
        })
    }

    /// The compiled MuJoCo model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The raw MuJoCo state, for rendering and for tests that poke at it.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The raw MuJoCo state, mutable, e.g. for the renderer to sync from.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// The end effector the tool site was placed for.
    pub fn effector(&self) -> EndEffector {
        self.effector
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.data.time()
    }

    /// The model's physics step, s.
    pub fn timestep_s(&self) -> f64 {
        self.data.model().opt().timestep
    }

    /// Puts the arm at `firmware` / `wrist_servo_deg` at rest, with the servos holding there (no dynamics).
    pub fn set_pose(&mut self, firmware: &JointAngles, wrist_servo_deg: f64) {
        let positions = UrdfJoints::from_firmware(firmware, wrist_servo_deg).named();
        let qpos = self.data.qpos_mut();
        for (slot, (_, position)) in positions.iter().enumerate() {
            qpos[self.qpos_address[slot]] = *position;
        }
        let qvel = self.data.qvel_mut();
        for address in self.dof_address {
            qvel[address] = 0.0;
        }
        self.command(firmware, wrist_servo_deg);
        self.data.forward();
    }

    /// Sets the servo targets; MuJoCo clamps them to each actuator's control range.
    pub fn command(&mut self, firmware: &JointAngles, wrist_servo_deg: f64) {
        let targets = DrivenJoints::from_firmware(firmware, wrist_servo_deg).as_array();
        let ctrl = self.data.ctrl_mut();
        for (slot, target) in targets.iter().enumerate() {
            ctrl[self.actuator[slot]] = *target;
        }
    }

    /// Simulates `dt_s` seconds (in whole physics steps; a remainder carries over to the next call).
    pub fn advance(&mut self, dt_s: f64) {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return;
        }
        let timestep = self.timestep_s();
        self.pending_s += dt_s;
        // The epsilon keeps 0.1 s from becoming 49 steps of 2 ms through rounding.
        let steps = ((self.pending_s + 1e-9) / timestep).floor();
        self.pending_s -= steps * timestep;
        for _ in 0..steps as u64 {
            self.data.step();
        }
    }

    /// What the encoders read: firmware B, L, R and the wrist servo, degrees.
    pub fn measured(&self) -> (JointAngles, f64) {
        let qpos = self.data.qpos();
        let at = |name: &str| {
            joints::ALL
                .iter()
                .position(|joint| *joint == name)
                .map(|slot| qpos[self.qpos_address[slot]])
                .unwrap_or(0.0)
        };
        DrivenJoints {
            base_yaw: at(joints::BASE_YAW),
            shoulder: at(joints::SHOULDER),
            crank: at(joints::CRANK),
            wrist_yaw: at(joints::WRIST_YAW),
        }
        .to_firmware()
    }

    /// The tool site in the robot (base) frame, mm, as of the last step or [`Self::set_pose`].
    pub fn tool_mm(&self) -> Vector3<f64> {
        let site = Vector3::from(self.data.site_xpos()[self.tool_site]);
        let base = Vector3::from(self.data.xpos()[self.base_body]);
        // xmat is row-major; its transpose takes world vectors into the base frame.
        let base_rotation = Matrix3::from_row_slice(&self.data.xmat()[self.base_body]);
        base_rotation.transpose() * (site - base) * 1000.0
    }

    /// How many times each kind of MuJoCo warning fired since the last reset.
    pub fn warning_counts(&self) -> Vec<(MjtWarning, i32)> {
        const KINDS: [MjtWarning; 7] = [
            MjtWarning::mjWARN_INERTIA,
            MjtWarning::mjWARN_CONTACTFULL,
            MjtWarning::mjWARN_CNSTRFULL,
            MjtWarning::mjWARN_BADQPOS,
            MjtWarning::mjWARN_BADQVEL,
            MjtWarning::mjWARN_BADQACC,
            MjtWarning::mjWARN_BADCTRL,
        ];
        let warnings = self.data.warning();
        KINDS
            .iter()
            .map(|kind| (*kind, warnings[*kind as usize].number))
            .collect()
    }

    /// How many MuJoCo warnings of the kinds in [`Self::warning_counts`] fired since the last reset.
    pub fn total_warnings(&self) -> i32 {
        self.warning_counts().iter().map(|(_, count)| count).sum()
    }

    /// Whether any joint sits on a limit (MuJoCo created a limit constraint in the last step).
    pub fn at_joint_limit(&self) -> bool {
        self.data.ffi().nl > 0
    }

    /// Control ranges of the driven joints, radians, in [`joints::DRIVEN`] order.
    pub fn ctrl_ranges(&self) -> [[f64; 2]; 4] {
        let ranges = self.data.model().actuator_ctrlrange();
        self.actuator.map(|id| ranges[id])
    }

    /// Writes raw actuator controls (radians), e.g. for a random-control model test.
    pub fn set_ctrl_raw(&mut self, ctrl: [f64; 4]) {
        let data_ctrl = self.data.ctrl_mut();
        for (slot, value) in ctrl.iter().enumerate() {
            data_ctrl[self.actuator[slot]] = *value;
        }
    }

    /// Positions of all seven URDF joints, radians, in [`joints::ALL`] order.
    pub fn joint_positions(&self) -> [f64; 7] {
        let qpos = self.data.qpos();
        self.qpos_address.map(|address| qpos[address])
    }
}
