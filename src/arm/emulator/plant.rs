//! What the emulated firmware drives: the [`Plant`] trait (the MuJoCo twin implements it) and [`IdealPlant`], a
//! plant that follows its setpoint instantly or as a first-order lag, for tests and `esfp emulate`.

use crate::arm::kinematics::{JointAngles, Kinematics};

/// The physical arm the firmware drives: the MuJoCo twin, or [`IdealPlant`] in tests.
pub trait Plant {
    /// Joint setpoint (firmware degrees) and wrist servo angle (degrees).
    fn command(&mut self, joints: &JointAngles, wrist_deg: f64);
    /// Simulates `dt_s` seconds.
    fn advance(&mut self, dt_s: f64);
    /// What the encoders read: joints (firmware degrees) and wrist (degrees).
    fn measured(&self) -> (JointAngles, f64);
    /// Motors powered (`M17`) or free (`M2019`). Plants that cannot go limp ignore it.
    fn set_attached(&mut self, _attached: bool) {}
    /// Where the tool really is (a simulated tool site), robot frame, mm; `None` for plants that only know their
    /// joints (the tool is then their forward kinematics).
    fn tool_site_mm(&self) -> Option<nalgebra::Vector3<f64>> {
        None
    }
}

impl<P: Plant + ?Sized> Plant for Box<P> {
    fn command(&mut self, joints: &JointAngles, wrist_deg: f64) {
        (**self).command(joints, wrist_deg);
    }
    fn advance(&mut self, dt_s: f64) {
        (**self).advance(dt_s);
    }
    fn measured(&self) -> (JointAngles, f64) {
        (**self).measured()
    }
    fn set_attached(&mut self, attached: bool) {
        (**self).set_attached(attached);
    }
    fn tool_site_mm(&self) -> Option<nalgebra::Vector3<f64>> {
        (**self).tool_site_mm()
    }
}

/// A plant that follows its setpoint instantly (`time_constant_s == 0`) or as a first-order lag.
#[derive(Debug, Clone, PartialEq)]
pub struct IdealPlant {
    /// Time constant of the first-order lag, s; 0 follows the setpoint instantly.
    pub time_constant_s: f64,
    joints: JointAngles,
    wrist_deg: f64,
    setpoint: JointAngles,
    setpoint_wrist_deg: f64,
    attached: bool,
}

impl IdealPlant {
    /// At `joints` and `wrist_deg`, holding them as its setpoint, attached, lagging by `time_constant_s`.
    pub fn new(joints: JointAngles, wrist_deg: f64, time_constant_s: f64) -> Self {
        Self {
            time_constant_s,
            joints,
            wrist_deg,
            setpoint: joints,
            setpoint_wrist_deg: wrist_deg,
            attached: true,
        }
    }

    /// At the home pose (normal mode), wrist centred, following instantly.
    pub fn at_home() -> Self {
        let joints = Kinematics::default()
            .inverse(&Kinematics::HOME_MM)
            .unwrap_or(JointAngles::new(90.0, 101.04, 7.78));
        Self::new(joints, 90.0, 0.0)
    }
}

impl Plant for IdealPlant {
    fn command(&mut self, joints: &JointAngles, wrist_deg: f64) {
        self.setpoint = *joints;
        self.setpoint_wrist_deg = wrist_deg;
    }

    fn advance(&mut self, dt_s: f64) {
        if !self.attached || dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let follow = if self.time_constant_s > 0.0 {
            1.0 - (-dt_s / self.time_constant_s).exp()
        } else {
            1.0
        };
        let toward = |now: f64, goal: f64| now + follow * (goal - now);
        self.joints = JointAngles::new(
            toward(self.joints.base_deg, self.setpoint.base_deg),
            toward(self.joints.lower_deg, self.setpoint.lower_deg),
            toward(self.joints.upper_deg, self.setpoint.upper_deg),
        );
        self.wrist_deg = toward(self.wrist_deg, self.setpoint_wrist_deg);
    }

    fn measured(&self) -> (JointAngles, f64) {
        (self.joints, self.wrist_deg)
    }

    fn set_attached(&mut self, attached: bool) {
        self.attached = attached;
    }
}
