//! The set of tool positions the firmware accepts, as the retargeter sees it.
//!
//! The firmware's kinematics (limits, dead zone, IK) live only in `arm::kinematics`; this trait is the narrow
//! view the retargeter needs, so its tests can also run against simple shapes.

use nalgebra::Vector3;

use super::workspace::{FitLimits, Workspace, WorkspaceError};
use crate::arm::kinematics::Kinematics;

/// Tool positions the arm accepts, robot frame, mm.
pub trait ReachableSet {
    /// Whether the firmware would accept a move to this point.
    fn contains(&self, target_in_robot_mm: &Vector3<f64>) -> bool;
    /// The nearest point the firmware accepts (the point itself when it is reachable).
    fn project(&self, target_in_robot_mm: &Vector3<f64>) -> Vector3<f64>;
    /// The `workspace` mapping's ellipsoid inside this set (see [`Workspace::fit`]).
    fn workspace(
        &self,
        seed_in_robot_mm: &Vector3<f64>,
        limits: FitLimits,
    ) -> Result<Workspace, WorkspaceError> {
        Workspace::fit(self, seed_in_robot_mm, limits)
    }

    /// The G-code F that moves the tool from `from` to `to` at most at `tool_speed_mm_s`; a set without a joint
    /// space reads F as Cartesian mm/min.
    fn feedrate_for_tool_speed(
        &self,
        _from_in_robot_mm: &Vector3<f64>,
        _to_in_robot_mm: &Vector3<f64>,
        tool_speed_mm_s: f64,
    ) -> f64 {
        tool_speed_mm_s * 60.0
    }

    /// The fastest tool speed a stream of short moves keeps on this device, mm/s: unbounded for a set without a
    /// motion planner.
    fn streamed_tool_speed_cap_mm_s(&self) -> f64 {
        f64::INFINITY
    }
}

/// The firmware's own reachable set.
impl ReachableSet for Kinematics {
    fn contains(&self, target_in_robot_mm: &Vector3<f64>) -> bool {
        self.is_reachable(target_in_robot_mm)
    }

    fn project(&self, target_in_robot_mm: &Vector3<f64>) -> Vector3<f64> {
        self.project_to_reachable(target_in_robot_mm)
    }

    fn workspace(
        &self,
        seed_in_robot_mm: &Vector3<f64>,
        limits: FitLimits,
    ) -> Result<Workspace, WorkspaceError> {
        Workspace::for_kinematics(self, seed_in_robot_mm, limits)
    }

    /// The firmware reads F as joint-space degrees per minute: chosen from the joint-space rate along the step.
    fn feedrate_for_tool_speed(
        &self,
        from_in_robot_mm: &Vector3<f64>,
        to_in_robot_mm: &Vector3<f64>,
        tool_speed_mm_s: f64,
    ) -> f64 {
        Kinematics::feedrate_for_tool_speed(self, from_in_robot_mm, to_in_robot_mm, tool_speed_mm_s)
    }

    /// The firmware planner's look-ahead bound for the current end-effector mode
    /// ([`crate::arm::emulator::PlannerSettings::streamed_tool_speed_cap_mm_s`]).
    fn streamed_tool_speed_cap_mm_s(&self) -> f64 {
        crate::arm::emulator::PlannerSettings::for_mode(self.effector)
            .streamed_tool_speed_cap_mm_s()
    }
}

/// Resolution of the coordinates in a G-code line, mm: a point is only known to be reachable after it has been
/// rounded like the encoder rounds it.
pub const COORDINATE_RESOLUTION_MM: f64 = 0.01;
const _: () = assert!(Kinematics::GCODE_COORDINATE_DECIMALS == 2);

/// The point rounded to the G-code's coordinate resolution, as the encoder writes it.
pub fn round_to_resolution(point_in_robot_mm: &Vector3<f64>) -> Vector3<f64> {
    point_in_robot_mm.map(|c| (c / COORDINATE_RESOLUTION_MM).round() * COORDINATE_RESOLUTION_MM)
}

/// A projection lands on the boundary, where rounding can tip it out; pull it towards a known interior point
/// (the last command, which was reachable) until the rounded point is accepted.
pub fn reachable_rounded<R: ReachableSet + ?Sized>(
    reach: &R,
    point_in_robot_mm: &Vector3<f64>,
    interior_in_robot_mm: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    for pull in [0.0, 1e-4, 1e-3, 1e-2, 0.05, 0.2] {
        let candidate = round_to_resolution(
            &(point_in_robot_mm + (interior_in_robot_mm - point_in_robot_mm) * pull),
        );
        if candidate.iter().all(|c| c.is_finite()) && reach.contains(&candidate) {
            return Some(candidate);
        }
    }
    None
}

/// Spacing at which the emulator (and our check) samples a straight move for the dead zone and the limits, mm.
pub const PATH_CHECK_STEP_MM: f64 = 1.0;
/// A finer spacing on top, so that a path grazing the dead zone between those points is caught too, mm.
const FINE_PATH_STEP_MM: f64 = 0.2;

/// Whether every point of the straight move `from` → `to` is reachable: the firmware refuses a `G0` whose path
/// crosses the dead zone even when both ends are fine.
pub fn straight_path_reachable<R: ReachableSet + ?Sized>(
    reach: &R,
    from: &Vector3<f64>,
    to: &Vector3<f64>,
) -> bool {
    let distance = (to - from).norm();
    if !distance.is_finite() {
        return false;
    }
    [PATH_CHECK_STEP_MM, FINE_PATH_STEP_MM].iter().all(|step| {
        let samples = ((distance / step).ceil() as u64).max(1);
        (1..=samples).all(|k| reach.contains(&(from + (to - from) * (k as f64 / samples as f64))))
    })
}
