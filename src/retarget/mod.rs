//! Pose mapping: one arm of the performer → a uArm tool target, once per command tick.
//!
//! v = wrist − shoulder (human frame, m) is turned into the robot frame by the calibration's rotation and then,
//! by the configured [`MappingMode`]:
//! - `workspace` (default): divided by the arm length (upper arm + forearm, estimated online, smoothed, with a
//!   fallback), so the performer's whole reach is the unit ball, which [`workspace::Workspace`] maps per axis
//!   onto an ellipsoid inside the reachable set; when that motion is faster than the speed limit,
//!   [`amplitude::AmplitudeGain`] shrinks it around its running centre first;
//! - `affine`: scaled by λ = L_r / arm length, shifted by the offset, and projected onto the set of points the
//!   firmware accepts.
//!
//! The command then moves from the last command towards that goal by at most the speed limit × tick (less when
//! the estimate is uncertain), and not at all when the change is inside the deadband. The wrist servo follows the
//! hand's heading about the vertical axis.

pub mod amplitude;
pub mod config;
pub mod metrics;
pub mod reach;
pub mod workspace;

use nalgebra::{Matrix3, Vector3};

pub use config::{
    AmplitudeConfig, ArmJoints, Calibration, ConfigError, HumanArm, MappingMode, RetargetConfig,
    RobotFromHuman, UncertaintyConfig, WristConfig, WristMode,
};
pub use reach::ReachableSet;
pub use workspace::{FitLimits, Workspace};

use crate::arm::command::ArmCommand;
use crate::skeleton::{JOINT_COUNT, Pose};

/// Points further than this from the robot origin are shortened (direction kept) before projecting, so that huge
/// inputs cannot overflow the kinematics; nothing this far is reachable anyway, mm.
const FAR_LIMIT_MM: f64 = 10_000.0;
/// The slowest commanded feedrate, so a tiny step still finishes in reasonable time, mm/s.
const MIN_FEED_MM_S: f64 = 10.0;
/// How much faster than its target's own speed a step is asked to go: the firmware's planner needs the headroom to
/// finish a step within its tick (it accelerates and brakes within its look-ahead), else the arm falls a little
/// further behind with every step.
const CATCH_UP: f64 = 1.25;

/// What the estimator knows about one frame.
#[derive(Debug, Clone, Copy)]
pub struct ArmObservation<'a> {
    /// The joint positions, human frame, m.
    pub joints_in_human: &'a Pose,
    /// Filtered per-joint covariance, human frame, m²; `None` when the source has none (then the arm is trusted).
    pub covariance_in_human_m2: Option<&'a [Matrix3<f64>; JOINT_COUNT]>,
}

/// One command for the arm: where the tool goes and how the wrist servo stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmTarget {
    /// Where the tool goes, robot frame, mm.
    pub position_in_robot_mm: Vector3<f64>,
    /// Feedrate for the move: the step length over one tick, mm/min.
    pub feedrate_mm_min: f64,
    /// Whether the position changed since the last command (a G0 is needed).
    pub move_position: bool,
    /// Wrist servo, integer degrees 0–180.
    pub wrist_deg: u8,
    /// Whether the servo angle changed since the last command.
    pub move_wrist: bool,
}

impl ArmTarget {
    /// The firmware commands for this target: a move when the position changed, a servo command when the wrist
    /// did.
    pub fn commands(&self) -> Vec<ArmCommand> {
        let mut commands = Vec::with_capacity(2);
        if self.move_position {
            commands.push(ArmCommand::MoveTo {
                target_mm: self.position_in_robot_mm,
                feedrate_mm_per_min: self.feedrate_mm_min,
            });
        }
        if self.move_wrist {
            commands.push(ArmCommand::Wrist {
                angle_deg: f64::from(self.wrist_deg),
            });
        }
        commands
    }
}

/// What a tick did: moved towards the goal, or why it held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TickState {
    /// A command moves towards the goal (possibly slowed by uncertainty).
    Tracking,
    /// The goal is within the deadband of the last command: nothing to send.
    Deadband,
    /// The frame had no pose: hold.
    NoPose,
    /// The pose had non-finite or degenerate arm joints: hold.
    InvalidPose,
    /// The arm joints' covariance is above the hold threshold: hold.
    HeldUncertain,
    /// No reachable point within the step limit could be found: hold.
    HeldUnreachable,
}

/// What one tick produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// What the tick did.
    pub state: TickState,
    /// The command to send, if any.
    pub command: Option<ArmTarget>,
    /// The mapped wrist before projection, robot frame, mm: what the arm is asked to follow (for `workspace`,
    /// after the amplitude gain).
    pub mapped_in_robot_mm: Option<Vector3<f64>>,
    /// The performer's wrist relative to the shoulder, turned into the robot frame (not scaled), m.
    pub wrist_in_robot_m: Option<Vector3<f64>>,
    /// The amplitude gain applied this tick (1 = full size; always 1 for `affine`).
    pub amplitude_gain: f64,
    /// The goal after projection onto the reachable set, robot frame, mm.
    pub goal_in_robot_mm: Option<Vector3<f64>>,
    /// Whether the projection moved the mapped wrist (it was not reachable).
    pub clipped: bool,
    /// 1 = full speed, 0 = hold, from the covariance.
    pub speed_factor: f64,
    /// λ used this tick, mm per m.
    pub scale_mm_per_m: f64,
}

/// Counters over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RetargetStats {
    /// Ticks in all.
    pub ticks: u64,
    /// Ticks whose observation had a pose.
    pub ticks_with_pose: u64,
    /// Ticks whose mapped wrist was outside the reachable set and was projected onto it.
    pub clipped: u64,
    /// Ticks that produced a command.
    pub commands: u64,
    /// Ticks held because the arm joints' covariance was at or above the hold threshold.
    pub held_uncertain: u64,
    /// Ticks slowed down (but not held) by the covariance.
    pub slowed: u64,
    /// Ticks whose pose had non-finite or degenerate arm joints.
    pub invalid_pose: u64,
    /// Ticks held because no reachable point within the step limit was found.
    pub held_unreachable: u64,
}

/// The streaming retargeter: feed it one observation per command tick.
#[derive(Clone)]
pub struct Retargeter<R: ReachableSet> {
    config: RetargetConfig,
    reach: R,
    robot_from_human: Matrix3<f64>,
    joints: ArmJoints,
    arm_length_m: Option<f64>,
    /// The ellipsoid of the `workspace` mapping (`None` for `affine`).
    workspace: Option<Workspace>,
    gain: amplitude::AmplitudeGain,
    commanded_in_robot_mm: Vector3<f64>,
    commanded_wrist_deg: u8,
    stats: RetargetStats,
}

impl<R: ReachableSet> Retargeter<R> {
    /// The arm is assumed to stand at `home_in_robot_mm` with the wrist at `wrist.fixed_deg` (the session puts it
    /// there before streaming), so the first commands start from there.
    pub fn new(config: RetargetConfig, reach: R) -> Result<Self, ConfigError> {
        config.validate()?;
        let robot_from_human = config.calibration.robot_from_human.matrix();
        let joints = config.arm.joints();
        let home = Vector3::from(config.home_in_robot_mm);
        let wrist = config.wrist.fixed_deg.min(180);
        let workspace = match config.mapping {
            MappingMode::Workspace => Some(reach.workspace(
                &home,
                workspace::FitLimits {
                    margin_mm: config.boundary_margin_mm,
                    floor_mm: config.min_tool_height_mm,
                    max_axis_ratio: config.max_axis_ratio,
                },
            )?),
            MappingMode::Affine => None,
        };
        let gain = amplitude::AmplitudeGain::new(&config);
        Ok(Retargeter {
            config,
            reach,
            robot_from_human,
            joints,
            arm_length_m: None,
            workspace,
            gain,
            commanded_in_robot_mm: home,
            commanded_wrist_deg: wrist,
            stats: RetargetStats::default(),
        })
    }

    /// The settings it was built with.
    pub fn config(&self) -> &RetargetConfig {
        &self.config
    }

    /// The reachable set it projects onto.
    pub fn reach(&self) -> &R {
        &self.reach
    }

    /// The counters so far.
    pub fn stats(&self) -> RetargetStats {
        self.stats
    }

    /// The last commanded tool position, robot frame, mm.
    pub fn commanded_in_robot_mm(&self) -> Vector3<f64> {
        self.commanded_in_robot_mm
    }

    /// The last commanded wrist servo angle, degrees.
    pub fn commanded_wrist_deg(&self) -> u8 {
        self.commanded_wrist_deg
    }

    /// λ currently in use, mm per m (`affine`).
    pub fn scale_mm_per_m(&self) -> f64 {
        match self.arm_length_m {
            Some(length) => self.config.robot_reach_mm / length,
            None => self.config.fallback_scale_mm_per_m,
        }
    }

    /// The performer's arm length in use, m: the estimate, or before one the length that makes the fallback scale
    /// (so that an unknown scale moves the arm little in both modes).
    pub fn arm_length_m(&self) -> f64 {
        self.arm_length_m
            .unwrap_or(self.config.robot_reach_mm / self.config.fallback_scale_mm_per_m)
    }

    /// The `workspace` mapping's ellipsoid, `None` with `affine`.
    pub fn workspace(&self) -> Option<&Workspace> {
        self.workspace.as_ref()
    }

    /// The performer's wrist relative to the shoulder in the robot frame, m, when the joints are finite.
    pub fn wrist_in_robot_m(&self, joints_in_human: &Pose) -> Option<Vector3<f64>> {
        let shoulder = joints_in_human.get(self.joints.shoulder)?;
        let wrist = joints_in_human.get(self.joints.wrist)?;
        let v_in_robot_m = self.robot_from_human * (wrist - shoulder);
        v_in_robot_m
            .iter()
            .all(|c| c.is_finite())
            .then_some(v_in_robot_m)
    }

    /// Maps a human-frame pose to the robot frame without projection, limits or amplitude gain (for reports and
    /// checks).
    pub fn map_wrist(&self, joints_in_human: &Pose) -> Option<Vector3<f64>> {
        let v_in_robot_m = self.wrist_in_robot_m(joints_in_human)?;
        let mapped = match &self.workspace {
            Some(workspace) => workspace.robot_from_reach(&(v_in_robot_m / self.arm_length_m())),
            None => v_in_robot_m * self.scale_mm_per_m() + self.config.calibration.offset(),
        };
        mapped.iter().all(|c| c.is_finite()).then_some(mapped)
    }

    /// The mapped wrist the arm is asked to follow this tick: for `workspace` the reach point after the amplitude
    /// gain (which this advances by one tick), for `affine` [`Self::map_wrist`].
    fn follow_target(&mut self, v_in_robot_m: &Vector3<f64>) -> Option<(Vector3<f64>, f64)> {
        let step_speed_mm_s = self.step_speed_mm_s();
        let mapped = match &self.workspace {
            Some(workspace) => {
                let reach = workspace::unit_ball(&(v_in_robot_m / self.arm_length_m()));
                let (gained, gain) = self.gain.apply(
                    &reach,
                    &workspace.semi_axes_mm,
                    step_speed_mm_s,
                    self.config.tick_s(),
                );
                (workspace.robot_from_reach(&gained), gain)
            }
            None => (
                v_in_robot_m * self.scale_mm_per_m() + self.config.calibration.offset(),
                1.0,
            ),
        };
        mapped.0.iter().all(|c| c.is_finite()).then_some(mapped)
    }

    /// One command tick.
    pub fn tick(&mut self, observation: Option<ArmObservation<'_>>) -> Tick {
        self.stats.ticks += 1;
        let hold = |state, scale| Tick {
            state,
            command: None,
            mapped_in_robot_mm: None,
            wrist_in_robot_m: None,
            amplitude_gain: 1.0,
            goal_in_robot_mm: None,
            clipped: false,
            speed_factor: 0.0,
            scale_mm_per_m: scale,
        };
        let Some(observation) = observation else {
            self.gain.interrupt();
            return hold(TickState::NoPose, self.scale_mm_per_m());
        };
        self.stats.ticks_with_pose += 1;
        self.update_scale(observation.joints_in_human);
        let scale = self.scale_mm_per_m();
        let wrist_in_robot_m = self.wrist_in_robot_m(observation.joints_in_human);
        let Some((mapped, amplitude_gain)) = wrist_in_robot_m.and_then(|v| self.follow_target(&v))
        else {
            self.gain.interrupt();
            self.stats.invalid_pose += 1;
            return hold(TickState::InvalidPose, scale);
        };

        let speed_factor = self.speed_factor(observation.covariance_in_human_m2);
        let far_safe = shorten(&mapped, FAR_LIMIT_MM);
        let projected = self.reach.project(&far_safe);
        let clipped = !projected.iter().all(|c| c.is_finite())
            || (projected - mapped).norm() > reach::COORDINATE_RESOLUTION_MM;
        if clipped {
            self.stats.clipped += 1;
        }
        let goal = if projected.iter().all(|c| c.is_finite()) {
            Some(projected)
        } else {
            None
        };
        let mut tick = Tick {
            state: TickState::Tracking,
            command: None,
            mapped_in_robot_mm: Some(mapped),
            wrist_in_robot_m,
            amplitude_gain,
            goal_in_robot_mm: goal,
            clipped,
            speed_factor,
            scale_mm_per_m: scale,
        };
        if speed_factor <= 0.0 {
            self.stats.held_uncertain += 1;
            tick.state = TickState::HeldUncertain;
            return tick;
        }
        if speed_factor < 1.0 {
            self.stats.slowed += 1;
        }
        let Some(goal) = goal else {
            self.stats.held_unreachable += 1;
            tick.state = TickState::HeldUnreachable;
            return tick;
        };

        // The arm keeps no more than its planner's streamed speed, whatever the configuration allows: a target
        // asked to go faster would only fall behind.
        let max_step_mm = self.step_speed_mm_s() * self.config.tick_s() * speed_factor;
        let position = self.step_towards(&goal, max_step_mm);
        let wrist_goal = self.wrist_goal(observation.joints_in_human, position.as_ref());
        let max_wrist_step =
            self.config.wrist.max_speed_deg_s * self.config.tick_s() * speed_factor;
        let wrist_deg = self.step_wrist(wrist_goal, max_wrist_step);

        let move_position = position.is_some();
        let move_wrist = wrist_deg != self.commanded_wrist_deg;
        if !move_position && !move_wrist {
            tick.state =
                match position_hold_reason(&goal, &self.commanded_in_robot_mm, &self.config) {
                    Some(state) => {
                        if state == TickState::HeldUnreachable {
                            self.stats.held_unreachable += 1;
                        }
                        state
                    }
                    None => TickState::Deadband,
                };
            return tick;
        }
        let new_position = position.unwrap_or(self.commanded_in_robot_mm);
        let step_mm = (new_position - self.commanded_in_robot_mm).norm();
        let feed_mm_s = (CATCH_UP * step_mm / self.config.tick_s())
            .max(MIN_FEED_MM_S)
            .min(self.tool_speed_mm_s());
        let feedrate_mm_min = self.reach.feedrate_for_tool_speed(
            &self.commanded_in_robot_mm,
            &new_position,
            feed_mm_s,
        );
        self.commanded_in_robot_mm = new_position;
        self.commanded_wrist_deg = wrist_deg;
        self.stats.commands += 1;
        tick.command = Some(ArmTarget {
            position_in_robot_mm: new_position,
            feedrate_mm_min,
            move_position,
            wrist_deg,
            move_wrist,
        });
        tick
    }

    /// The tool speed the commands keep to, mm/s: `max_speed_mm_s`, or less where the device's planner cannot
    /// keep more over a stream of moves ([`ReachableSet::streamed_tool_speed_cap_mm_s`]).
    pub fn tool_speed_mm_s(&self) -> f64 {
        self.config
            .max_speed_mm_s
            .min(self.reach.streamed_tool_speed_cap_mm_s())
    }

    /// How fast the commanded target may move, mm/s: [`Self::tool_speed_mm_s`] divided by 1.25, the headroom the
    /// planner needs, so that the arm keeps up with its targets instead of falling behind them.
    pub fn step_speed_mm_s(&self) -> f64 {
        self.tool_speed_mm_s() / CATCH_UP
    }

    fn update_scale(&mut self, joints_in_human: &Pose) {
        let j = self.joints;
        let (Some(shoulder), Some(elbow), Some(wrist)) = (
            joints_in_human.get(j.shoulder),
            joints_in_human.get(j.elbow),
            joints_in_human.get(j.wrist),
        ) else {
            return;
        };
        let length = (elbow - shoulder).norm() + (wrist - elbow).norm();
        // NaN fails both comparisons and is ignored like any implausible length.
        if !(length >= self.config.min_arm_length_m && length <= self.config.max_arm_length_m) {
            return;
        }
        self.arm_length_m = Some(match self.arm_length_m {
            None => length,
            Some(previous) => {
                let tau = self.config.scale_time_constant_s;
                let alpha = if tau > 0.0 {
                    1.0 - (-self.config.tick_s() / tau).exp()
                } else {
                    1.0
                };
                previous + alpha * (length - previous)
            }
        });
    }

    fn speed_factor(&self, covariance: Option<&[Matrix3<f64>; JOINT_COUNT]>) -> f64 {
        let Some(covariance) = covariance else {
            return 1.0;
        };
        let j = self.joints;
        let mut worst = 0.0_f64;
        for index in [j.shoulder, j.elbow, j.wrist, j.hand] {
            let trace = covariance.get(index).map_or(f64::NAN, |c| c.trace());
            // A non-finite covariance is treated as unknown, which is as bad as it gets.
            if !trace.is_finite() {
                return 0.0;
            }
            worst = worst.max(trace);
        }
        let UncertaintyConfig {
            slow_trace_m2,
            hold_trace_m2,
        } = self.config.uncertainty;
        if worst <= slow_trace_m2 {
            1.0
        } else if worst >= hold_trace_m2 {
            0.0
        } else {
            (hold_trace_m2 - worst) / (hold_trace_m2 - slow_trace_m2)
        }
    }

    /// The next commanded position, or `None` when the position should not change (deadband or nothing
    /// reachable within the step).
    fn step_towards(&self, goal: &Vector3<f64>, max_step_mm: f64) -> Option<Vector3<f64>> {
        let from = self.commanded_in_robot_mm;
        let delta = goal - from;
        let distance = delta.norm();
        if distance < self.config.deadband_mm.max(reach::COORDINATE_RESOLUTION_MM) {
            return None;
        }
        let step = if distance > max_step_mm {
            delta * (max_step_mm / distance)
        } else {
            delta
        };
        // A usable point is reachable after rounding, within the step limit, an actual move, and reached by a
        // straight path that stays reachable (the firmware refuses a move through the dead zone).
        let usable = |point: &Vector3<f64>| {
            reach::reachable_rounded(&self.reach, point, &from).filter(|p| {
                let length = (p - from).norm();
                length <= max_step_mm + 1e-9
                    && length >= reach::COORDINATE_RESOLUTION_MM
                    && reach::straight_path_reachable(&self.reach, &from, p)
            })
        };
        let candidate = from + step;
        if let Some(point) = usable(&candidate) {
            return Some(point);
        }
        // The line runs into the base's dead zone: go round it, along the cylinder-coordinate path (stretch,
        // rotation and height each interpolated), which keeps the stretch between the two ends' and so stays
        // outside the zone where the line would cut through it.
        if let Some(point) = around_the_base(&from, goal, max_step_mm).and_then(|p| usable(&p)) {
            return Some(point);
        }
        // The straight step leaves the reachable set (it grazes the dead zone or the outer shell): try the nearest
        // reachable point to it, then ever shorter steps along the line, which end at the last command.
        if let Some(point) = usable(&self.reach.project(&candidate)) {
            return Some(point);
        }
        let mut fraction = 0.5;
        while fraction > 1e-3 {
            if let Some(point) = usable(&(from + step * fraction)) {
                return Some(point);
            }
            fraction *= 0.5;
        }
        None
    }

    /// The servo angle the hand asks for, degrees (not yet rate-limited or rounded).
    fn wrist_goal(&self, joints_in_human: &Pose, position: Option<&Vector3<f64>>) -> f64 {
        let fixed = f64::from(self.config.wrist.fixed_deg);
        if self.config.wrist.mode == WristMode::Fixed {
            return fixed;
        }
        let (Some(wrist), Some(hand)) = (
            joints_in_human.get(self.joints.wrist),
            joints_in_human.get(self.joints.hand),
        ) else {
            return f64::from(self.commanded_wrist_deg);
        };
        let hand_in_robot = self.robot_from_human * (hand - wrist);
        let horizontal = hand_in_robot.x.hypot(hand_in_robot.y);
        if horizontal.is_nan() || horizontal < self.config.wrist.min_hand_length_m {
            return f64::from(self.commanded_wrist_deg);
        }
        let tool = position.unwrap_or(&self.commanded_in_robot_mm);
        if tool.x.hypot(tool.y) < 1.0 {
            return f64::from(self.commanded_wrist_deg);
        }
        // The servo turns the tool relative to the arm's own heading; 90 = aligned with the arm.
        let arm_heading = tool.y.atan2(tool.x);
        let hand_heading = hand_in_robot.y.atan2(hand_in_robot.x);
        let relative = wrap_degrees((hand_heading - arm_heading).to_degrees());
        90.0 + relative
    }

    fn step_wrist(&self, goal_deg: f64, max_step_deg: f64) -> u8 {
        let current = f64::from(self.commanded_wrist_deg);
        let goal = if goal_deg.is_finite() {
            goal_deg.clamp(0.0, 180.0)
        } else {
            current
        };
        let delta = goal - current;
        if delta.abs() < self.config.wrist.deadband_deg.max(0.5) {
            return self.commanded_wrist_deg;
        }
        // Floor, not round, so a rounded step never exceeds the limit.
        let step = delta.clamp(-max_step_deg, max_step_deg);
        let next = if step >= 0.0 {
            current + step.floor()
        } else {
            current + step.ceil()
        };
        next.clamp(0.0, 180.0) as u8
    }
}

/// Why a tick with a goal outside the deadband sent nothing: the only other reason is no reachable step.
fn position_hold_reason(
    goal: &Vector3<f64>,
    commanded: &Vector3<f64>,
    config: &RetargetConfig,
) -> Option<TickState> {
    let distance = (goal - commanded).norm();
    if distance < config.deadband_mm.max(reach::COORDINATE_RESOLUTION_MM) {
        None
    } else {
        Some(TickState::HeldUnreachable)
    }
}

fn shorten(point: &Vector3<f64>, limit: f64) -> Vector3<f64> {
    let norm = point.norm();
    if norm > limit {
        point * (limit / norm)
    } else {
        *point
    }
}

fn wrap_degrees(angle: f64) -> f64 {
    let wrapped = (angle + 180.0).rem_euclid(360.0) - 180.0;
    if wrapped.is_finite() { wrapped } else { 0.0 }
}

/// A step of at most `max_step_mm` from `from` towards `goal` along the path that interpolates stretch (distance
/// from the base's axis), rotation about the axis and height linearly: an arc round the base instead of a chord
/// through it. `None` when the two are on the axis or the step would not move.
fn around_the_base(
    from: &Vector3<f64>,
    goal: &Vector3<f64>,
    max_step_mm: f64,
) -> Option<Vector3<f64>> {
    let (r0, r1) = (from.xy().norm(), goal.xy().norm());
    if r0 < 1.0 || r1 < 1.0 {
        return None;
    }
    let (a0, a1) = (from.y.atan2(from.x), goal.y.atan2(goal.x));
    let mut turn = a1 - a0;
    if turn > std::f64::consts::PI {
        turn -= std::f64::consts::TAU;
    } else if turn < -std::f64::consts::PI {
        turn += std::f64::consts::TAU;
    }
    let at = |u: f64| {
        let (r, a) = (r0 + u * (r1 - r0), a0 + u * turn);
        Vector3::new(r * a.cos(), r * a.sin(), from.z + u * (goal.z - from.z))
    };
    // The largest fraction whose point is within the step (the distance grows with the fraction near the start).
    let (mut low, mut high) = (0.0, 1.0);
    if (at(1.0) - from).norm() <= max_step_mm {
        return Some(at(1.0));
    }
    for _ in 0..40 {
        let middle = 0.5 * (low + high);
        if (at(middle) - from).norm() <= max_step_mm {
            low = middle;
        } else {
            high = middle;
        }
    }
    (low > 0.0).then(|| at(low))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A thick spherical shell around the shoulder axis: enough shape to test clipping and stepping without
    /// the firmware kinematics.
    struct Shell;
    impl ReachableSet for Shell {
        fn contains(&self, p: &Vector3<f64>) -> bool {
            let r = p.norm();
            (100.0..=350.0).contains(&r)
        }
        fn project(&self, p: &Vector3<f64>) -> Vector3<f64> {
            let r = p.norm();
            if r < 1e-9 {
                Vector3::new(100.0, 0.0, 0.0)
            } else {
                p * (r.clamp(100.0, 350.0) / r)
            }
        }
    }

    fn pose_with_arm(shoulder: [f64; 3], elbow: [f64; 3], wrist: [f64; 3]) -> Pose {
        let mut pose = [Vector3::zeros(); JOINT_COUNT];
        pose[crate::skeleton::joint::RIGHT_SHOULDER] = Vector3::from(shoulder);
        pose[crate::skeleton::joint::RIGHT_ELBOW] = Vector3::from(elbow);
        pose[crate::skeleton::joint::RIGHT_WRIST] = Vector3::from(wrist);
        pose[crate::skeleton::joint::RIGHT_HAND] =
            Vector3::from(wrist) + Vector3::new(0.05, 0.0, 0.0);
        pose
    }

    #[test]
    fn side_calibration_maps_like_the_reference_system() {
        // Arm stretched forward, 0.3 + 0.3 m, with the reference's L_r: λ = 400 / 0.6.
        let pose = pose_with_arm([0.0, -0.2, 1.4], [0.3, -0.2, 1.4], [0.6, -0.2, 1.4]);
        let config = RetargetConfig {
            robot_reach_mm: 400.0,
            mapping: MappingMode::Affine,
            ..RetargetConfig::default()
        };
        let mut r = Retargeter::new(config, Shell).unwrap();
        r.tick(Some(ArmObservation {
            joints_in_human: &pose,
            covariance_in_human_m2: None,
        }));
        let mapped = r.map_wrist(&pose).unwrap();
        assert!(
            (mapped - Vector3::new(400.0, 0.0, 20.0)).norm() < 1e-9,
            "{mapped}"
        );
    }

    #[test]
    fn the_left_arm_is_selectable_and_ignores_the_right() {
        let config = RetargetConfig {
            arm: HumanArm::Left,
            mapping: MappingMode::Affine,
            ..RetargetConfig::default()
        };
        let r = Retargeter::new(config, Shell).unwrap();
        let mut pose = pose_with_arm([0.0, -0.2, 1.4], [0.3, -0.2, 1.4], [0.6, -0.2, 1.4]);
        use crate::skeleton::joint::{LEFT_ELBOW, LEFT_SHOULDER, LEFT_WRIST};
        pose[LEFT_SHOULDER] = Vector3::new(0.0, 0.2, 1.4);
        pose[LEFT_ELBOW] = Vector3::new(0.0, 0.2, 1.1);
        pose[LEFT_WRIST] = Vector3::new(0.0, 0.2, 0.8);
        // Left arm hanging down: side mounting maps −z to robot −y; λ₀ before any scale update.
        let mapped = r.map_wrist(&pose).unwrap();
        assert!(
            (mapped - Vector3::new(0.0, -0.6 * 180.0, 20.0)).norm() < 1e-9,
            "{mapped}"
        );
    }

    #[test]
    fn implausible_arm_uses_the_fallback_scale() {
        let mut r = Retargeter::new(RetargetConfig::default(), Shell).unwrap();
        let tiny = pose_with_arm([0.0; 3], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0]);
        r.tick(Some(ArmObservation {
            joints_in_human: &tiny,
            covariance_in_human_m2: None,
        }));
        assert_eq!(r.scale_mm_per_m(), 180.0);
    }

    #[test]
    fn steps_never_exceed_the_speed_limit_and_goal_is_reached() {
        let config = RetargetConfig {
            mapping: MappingMode::Affine,
            ..RetargetConfig::default()
        };
        let max_step = config.max_step_mm();
        let mut r = Retargeter::new(config, Shell).unwrap();
        let pose = pose_with_arm([0.0; 3], [0.0, 0.0, 0.3], [0.0, 0.0, 0.6]);
        let mut previous = r.commanded_in_robot_mm();
        for _ in 0..200 {
            let tick = r.tick(Some(ArmObservation {
                joints_in_human: &pose,
                covariance_in_human_m2: None,
            }));
            if let Some(command) = tick.command {
                assert!((command.position_in_robot_mm - previous).norm() <= max_step + 1e-9);
                assert!(Shell.contains(&command.position_in_robot_mm));
                previous = command.position_in_robot_mm;
            }
        }
        // Arm straight up maps to robot y = 300 (side mounting); raised by the offset it lies inside the shell.
        let goal = Shell.project(&Vector3::new(0.0, 300.0, 20.0));
        assert!((r.commanded_in_robot_mm() - goal).norm() < 1.0);
        assert_eq!(r.stats().clipped, 0);
    }

    #[test]
    fn uncertain_frames_hold_the_arm() {
        let config = RetargetConfig::default();
        // A trace of 1.5 × the hold threshold on every joint.
        let noisy = [Matrix3::identity() * (config.uncertainty.hold_trace_m2 * 0.5); JOINT_COUNT];
        let mut r = Retargeter::new(config, Shell).unwrap();
        let pose = pose_with_arm([0.0; 3], [0.0, 0.0, 0.3], [0.0, 0.0, 0.6]);
        for _ in 0..30 {
            let tick = r.tick(Some(ArmObservation {
                joints_in_human: &pose,
                covariance_in_human_m2: Some(&noisy),
            }));
            assert_eq!(tick.state, TickState::HeldUncertain);
            assert!(tick.command.is_none());
        }
        assert_eq!(r.commanded_in_robot_mm(), Vector3::new(200.0, 0.0, 150.0));
    }

    #[test]
    fn wrist_follows_hand_heading_within_servo_range() {
        let mut r = Retargeter::new(RetargetConfig::default(), Shell).unwrap();
        // Arm forward: tool along +x; hand pointing left in the human frame is robot −z (side), so use a hand
        // pointing up in the human frame = robot +y, 90° left of the arm.
        let mut pose = pose_with_arm([0.0; 3], [0.15, 0.0, 0.0], [0.3, 0.0, 0.0]);
        pose[crate::skeleton::joint::RIGHT_HAND] = Vector3::new(0.3, 0.0, 0.08);
        for _ in 0..60 {
            r.tick(Some(ArmObservation {
                joints_in_human: &pose,
                covariance_in_human_m2: None,
            }));
        }
        let wrist = r.commanded_wrist_deg();
        assert!((175..=180).contains(&wrist), "{wrist}");
    }

    #[test]
    fn the_workspace_mapping_puts_the_whole_reach_inside_without_clipping() {
        let mut r = Retargeter::new(RetargetConfig::default(), Shell).unwrap();
        let workspace = *r.workspace().unwrap();
        // Arm stretched straight up (0.3 + 0.3 m): side mounting turns up into robot +y, the reach's pole.
        let pose = pose_with_arm([0.0; 3], [0.0, 0.0, 0.3], [0.0, 0.0, 0.6]);
        for _ in 0..200 {
            let tick = r.tick(Some(ArmObservation {
                joints_in_human: &pose,
                covariance_in_human_m2: None,
            }));
            assert!(!tick.clipped);
        }
        let pole = workspace.centre_in_robot_mm + Vector3::new(0.0, workspace.semi_axes_mm.y, 0.0);
        assert!((r.commanded_in_robot_mm() - pole).norm() < 1.5, "{pole}");
        assert!(Shell.contains(&pole));
        assert_eq!(r.stats().clipped, 0);
    }
}
