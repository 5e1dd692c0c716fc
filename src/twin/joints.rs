//! The one place where firmware angles meet the twin's joint positions.
//!
//! The firmware speaks B, L, R in degrees ([`JointAngles`]) and a wrist servo angle in integer degrees 0–180 with
//! 90 centred. `assets/uarm_swift_pro.urdf` has seven revolute joints, in radians, all zero in the pose where the
//! lower arm stands vertical and the upper arm is horizontal. With the rotation about +y tilting +z towards +x:
//!
//! | URDF joint    | driven by           | position                |
//! | ------------- | ------------------- | ----------------------- |
//! | `base_yaw`    | base stepper        | B − 90°                 |
//! | `shoulder`    | lower-arm stepper   | 90° − L                 |
//! | `crank`       | upper-arm stepper   | R                       |
//! | `elbow`       | passive (loop)      | L + R − 90°             |
//! | `rear_rod`    | passive (loop)      | 90° − L − R             |
//! | `wrist_pitch` | passive (level)     | −R                      |
//! | `wrist_yaw`   | wrist servo         | servo − 90°             |
//!
//! The passive rows are what the linkage enforces: `elbow = crank − shoulder` and `rear_rod = shoulder − crank`
//! close the rear parallelogram, `wrist_pitch = −crank` keeps the flange level. The encoders the emulator reads
//! (`@3` reports, `P2200`) are the driven joints mapped back.

use crate::arm::kinematics::JointAngles;

/// Joint names in the URDF, in the order of the table above.
pub const BASE_YAW: &str = "base_yaw";
/// The lower arm's joint, driven by the lower-arm stepper.
pub const SHOULDER: &str = "shoulder";
/// The crank's joint, driven by the upper-arm stepper.
pub const CRANK: &str = "crank";
/// The passive elbow of the rear parallelogram.
pub const ELBOW: &str = "elbow";
/// The passive rear rod of the rear parallelogram.
pub const REAR_ROD: &str = "rear_rod";
/// The passive wrist pitch that keeps the flange level.
pub const WRIST_PITCH: &str = "wrist_pitch";
/// The wrist's turn, driven by the wrist servo.
pub const WRIST_YAW: &str = "wrist_yaw";

/// The joints a motor drives, in actuator order.
pub const DRIVEN: [&str; 4] = [BASE_YAW, SHOULDER, CRANK, WRIST_YAW];
/// Every joint the URDF must have.
pub const ALL: [&str; 7] = [
    BASE_YAW,
    SHOULDER,
    CRANK,
    ELBOW,
    REAR_ROD,
    WRIST_PITCH,
    WRIST_YAW,
];

/// The wrist servo's centre, degrees.
pub const WRIST_CENTRE_DEG: f64 = 90.0;

/// Positions of all seven URDF joints, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrdfJoints {
    /// Base yaw: B − 90°, radians.
    pub base_yaw: f64,
    /// Shoulder: 90° − L, radians.
    pub shoulder: f64,
    /// Crank: R, radians.
    pub crank: f64,
    /// Elbow (passive): crank − shoulder, radians.
    pub elbow: f64,
    /// Rear rod (passive): shoulder − crank, radians.
    pub rear_rod: f64,
    /// Wrist pitch (passive): −crank, radians.
    pub wrist_pitch: f64,
    /// Wrist yaw: servo − 90°, radians.
    pub wrist_yaw: f64,
}

impl UrdfJoints {
    /// Where every joint sits when the steppers stand at `firmware` and the servo at `wrist_servo_deg`.
    pub fn from_firmware(firmware: &JointAngles, wrist_servo_deg: f64) -> Self {
        let driven = DrivenJoints::from_firmware(firmware, wrist_servo_deg);
        Self {
            base_yaw: driven.base_yaw,
            shoulder: driven.shoulder,
            crank: driven.crank,
            elbow: driven.crank - driven.shoulder,
            rear_rod: driven.shoulder - driven.crank,
            wrist_pitch: -driven.crank,
            wrist_yaw: driven.wrist_yaw,
        }
    }

    /// `(name, position)` pairs, for writing into a simulation by name.
    pub fn named(&self) -> [(&'static str, f64); 7] {
        [
            (BASE_YAW, self.base_yaw),
            (SHOULDER, self.shoulder),
            (CRANK, self.crank),
            (ELBOW, self.elbow),
            (REAR_ROD, self.rear_rod),
            (WRIST_PITCH, self.wrist_pitch),
            (WRIST_YAW, self.wrist_yaw),
        ]
    }
}

/// Positions of the four motor-driven URDF joints, radians, in [`DRIVEN`] order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivenJoints {
    /// Base yaw: B − 90°, radians.
    pub base_yaw: f64,
    /// Shoulder: 90° − L, radians.
    pub shoulder: f64,
    /// Crank: R, radians.
    pub crank: f64,
    /// Wrist yaw: servo − 90°, radians.
    pub wrist_yaw: f64,
}

impl DrivenJoints {
    /// Where the driven joints sit when the steppers stand at `firmware` and the servo at `wrist_servo_deg`.
    pub fn from_firmware(firmware: &JointAngles, wrist_servo_deg: f64) -> Self {
        Self {
            base_yaw: (firmware.base_deg - 90.0).to_radians(),
            shoulder: (90.0 - firmware.lower_deg).to_radians(),
            crank: firmware.upper_deg.to_radians(),
            wrist_yaw: (wrist_servo_deg - WRIST_CENTRE_DEG).to_radians(),
        }
    }

    /// What the encoders read: firmware B, L, R and the wrist servo angle, degrees.
    pub fn to_firmware(&self) -> (JointAngles, f64) {
        (
            JointAngles::new(
                self.base_yaw.to_degrees() + 90.0,
                90.0 - self.shoulder.to_degrees(),
                self.crank.to_degrees(),
            ),
            self.wrist_yaw.to_degrees() + WRIST_CENTRE_DEG,
        )
    }

    /// The positions as an array, radians, in [`DRIVEN`] order.
    pub fn as_array(&self) -> [f64; 4] {
        [self.base_yaw, self.shoulder, self.crank, self.wrist_yaw]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn driven_joints_round_trip_to_firmware_angles() {
        let firmware = JointAngles::new(37.5, 101.04, 7.78);
        let (back, wrist) = DrivenJoints::from_firmware(&firmware, 132.0).to_firmware();
        assert!((back.base_deg - 37.5).abs() < 1e-12);
        assert!((back.lower_deg - 101.04).abs() < 1e-12);
        assert!((back.upper_deg - 7.78).abs() < 1e-12);
        assert!((wrist - 132.0).abs() < 1e-12);
    }

    #[test]
    fn passive_joints_close_the_loops() {
        let joints = UrdfJoints::from_firmware(&JointAngles::new(90.0, 120.0, 30.0), 90.0);
        // The upper arm's absolute pitch (shoulder + elbow) is set by the crank alone: the parallelogram.
        assert!((joints.shoulder + joints.elbow - joints.crank).abs() < 1e-12);
        // The flange's absolute pitch is zero: level.
        assert!((joints.shoulder + joints.elbow + joints.wrist_pitch).abs() < 1e-12);
        // The rear rod stays parallel to the lower arm.
        assert!((joints.crank + joints.rear_rod - joints.shoulder).abs() < 1e-12);
        // L + R − 90° is the elbow: 150° − 90°.
        assert!((joints.elbow - 60f64.to_radians()).abs() < 1e-12);
    }
}
