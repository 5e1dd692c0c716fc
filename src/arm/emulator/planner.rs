//! The firmware's motion planner (Marlin 1.1 `planner.cpp` as configured by SwiftProForArduino v3.2), in joint
//! space: its axes are the three stepper angles, so its "millimetres" are degrees and a block's speed is degrees per
//! second along the joint-space path.
//!
//! What is modelled, each from `planner.cpp` `Planner::buffer_line` unless noted:
//! - a block shorter than `dropsegments` (5) steps on every axis (320 steps/deg) is dropped and its travel joins
//!   the next block;
//! - nominal speed F/60 deg/s along the path, each axis capped at its maximum feedrate (2000, Configuration.h);
//! - SLOWDOWN (Configuration_adv.h): a block added while 2–5 blocks are planned and shorter than the minimum
//!   segment time (20 ms) is stretched by 2·(20 ms − its time)/queued;
//! - the junction speed the jerk allows ("old jerk": a safe speed of half the jerk, or, behind a planned block, the
//!   nominal speed scaled so that the x-y speed change stays within the xy jerk and the z change within the z jerk,
//!   never above the previous nominal speed);
//! - the look-ahead (reverse and forward passes) and one trapezoid per block with the travel acceleration
//!   (200 deg/s² in normal mode, `uArmAPI.cpp`), its exit speed the next block's entry, the last block ending at
//!   `MINIMUM_PLANNER_SPEED`; step rates below 120 steps/s are raised to it (`calculate_trapezoid_for_block`).
//!
//! Simplification: the block being executed keeps the trapezoid it had when it started (the stepper owns it, as
//! in Marlin), and the passes are recomputed over the whole buffer whenever a block is added.

use std::collections::VecDeque;

use crate::arm::kinematics::{EndEffector, JointAngles};

/// Segments per second of a move's nominal Cartesian time d / (F/60) (Marlin_main.cpp `line_to_destination`,
/// SEGMENTS_PER_SECOND): a G0/G1 of length d at F is cut into max(1, ⌊100·d/(F/60)⌋) blocks.
pub const SEGMENTS_PER_SECOND: f64 = 100.0;

/// Planner numbers of one end-effector mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSettings {
    /// Blocks the planner holds (BLOCK_BUFFER_SIZE).
    pub capacity: usize,
    /// Steps per degree of each stepper (DEFAULT_AXIS_STEPS_PER_UNIT: 20/36 · 128 · 4.5).
    pub steps_per_deg: f64,
    /// Blocks with at most this many steps on every axis are dropped (`dropsegments`).
    pub drop_steps: f64,
    /// Per-axis speed limit, deg/s (DEFAULT_MAX_FEEDRATE).
    pub max_axis_speed_deg_s: f64,
    /// Acceleration of moves without extrusion (`travel_acceleration`), deg/s².
    pub acceleration_deg_s2: f64,
    /// Speed change allowed without acceleration on B/L together (`max_xy_jerk`) and on R (`max_z_jerk`), deg/s.
    pub xy_jerk_deg_s: f64,
    /// Speed change allowed without acceleration on R (`max_z_jerk`), deg/s.
    pub z_jerk_deg_s: f64,
    /// SLOWDOWN's minimum segment time (DEFAULT_MINSEGMENTTIME), s.
    pub min_segment_time_s: f64,
    /// Exit speed of the last block (MINIMUM_PLANNER_SPEED), deg/s.
    pub minimum_speed_deg_s: f64,
    /// Slowest step rate of a trapezoid, steps/s.
    pub minimum_step_rate: f64,
}

impl PlannerSettings {
    /// The values `uArmAPI.cpp` sets for a mode: normal mode 200 deg/s² and jerk 5; laser, 3D printing and pen
    /// 25 deg/s² and jerk 0.5.
    pub fn for_mode(effector: EndEffector) -> Self {
        let (acceleration_deg_s2, jerk) = match effector {
            EndEffector::Normal => (200.0, 5.0),
            EndEffector::Laser | EndEffector::Printing3d | EndEffector::Pen => (25.0, 0.5),
        };
        PlannerSettings {
            capacity: 12,
            steps_per_deg: 20.0 / 36.0 * 128.0 * 4.5,
            drop_steps: 5.0,
            max_axis_speed_deg_s: 2000.0,
            acceleration_deg_s2,
            xy_jerk_deg_s: jerk,
            z_jerk_deg_s: jerk,
            min_segment_time_s: 0.02,
            minimum_speed_deg_s: 0.05,
            minimum_step_rate: 120.0,
        }
    }
}

impl PlannerSettings {
    /// The time of one move of `length_deg` along the joint path at `feed_deg_s` from rest to rest: a trapezoid
    /// (or triangle) at the travel acceleration, ignoring the look-ahead cap and the jerk's start speed (which
    /// only make it shorter, or longer for a long move at high F), s.
    pub fn move_time_from_rest_s(&self, length_deg: f64, feed_deg_s: f64) -> f64 {
        let a = self.acceleration_deg_s2.max(1e-9);
        let v = feed_deg_s.max(1e-9);
        let length = length_deg.max(0.0);
        if length >= v * v / a {
            length / v + v / a
        } else {
            2.0 * (length / a).sqrt()
        }
    }

    /// The fastest tool speed, mm/s, that a stream of moves can keep when each move's F is the one that moves
    /// its tool at that speed (F/60 deg/s times the tool's mm per joint degree, as the host chooses it).
    ///
    /// Why: such a move's segments are F/6000 mm of tool travel each, so the look-ahead (the planner's last block
    /// must end at rest, and a full buffer holds `capacity` blocks) sees (capacity − 1)·F/6000 mm ahead; the tool
    /// may go no faster than it can brake within that, at the joint acceleration times the same mm per degree.
    /// With F = 60·v/k (k mm/deg) the condition v² ≤ 2·(a·k)·(capacity − 1)·(60·v/k)/6000 gives
    /// v ≤ 2·a·(capacity − 1)/[`SEGMENTS_PER_SECOND`], whatever k is: 44 mm/s in normal mode (200 deg/s², 12
    /// blocks), 5.5 mm/s in the slow modes. A target asked to move faster is followed at √(v_cap·v) at most, and
    /// falls behind.
    pub fn streamed_tool_speed_cap_mm_s(&self) -> f64 {
        2.0 * self.acceleration_deg_s2 * self.capacity.saturating_sub(1) as f64
            / SEGMENTS_PER_SECOND
    }
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self::for_mode(EndEffector::Normal)
    }
}

/// A block's velocity profile: entry, peak and exit speed, and the three phase durations.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Profile {
    entry: f64,
    peak: f64,
    exit: f64,
    accelerate_s: f64,
    cruise_s: f64,
    decelerate_s: f64,
    acceleration: f64,
}

impl Profile {
    fn duration_s(&self) -> f64 {
        self.accelerate_s + self.cruise_s + self.decelerate_s
    }

    /// Distance travelled after `t` seconds, deg.
    fn distance_at(&self, t: f64) -> f64 {
        let a = self.acceleration;
        let t1 = t.clamp(0.0, self.accelerate_s);
        let mut s = self.entry * t1 + 0.5 * a * t1 * t1;
        if t > self.accelerate_s {
            let t2 = (t - self.accelerate_s).min(self.cruise_s);
            s += self.peak * t2;
            if t > self.accelerate_s + self.cruise_s {
                let t3 = (t - self.accelerate_s - self.cruise_s).min(self.decelerate_s);
                s += self.peak * t3 - 0.5 * a * t3 * t3;
            }
        }
        s
    }

    /// The speed after `t` seconds, deg/s.
    fn speed_at(&self, t: f64) -> f64 {
        if t < self.accelerate_s {
            self.entry + self.acceleration * t
        } else if t < self.accelerate_s + self.cruise_s {
            self.peak
        } else {
            (self.peak - self.acceleration * (t - self.accelerate_s - self.cruise_s)).max(self.exit)
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Block {
    start: JointAngles,
    end: JointAngles,
    length_deg: f64,
    nominal_speed: f64,
    acceleration: f64,
    max_entry_speed: f64,
    entry_speed: f64,
    nominal_length_flag: bool,
}

/// Speed reachable at the end of `distance` from `target` with acceleration `-acceleration` (Marlin's
/// `max_allowable_speed`).
fn max_allowable_speed(acceleration: f64, target: f64, distance: f64) -> f64 {
    (target * target + 2.0 * acceleration * distance)
        .max(0.0)
        .sqrt()
}

/// The trapezoid of a block from `entry` to `exit` (`calculate_trapezoid_for_block`, in speeds rather than step
/// rates).
fn trapezoid(block: &Block, entry: f64, exit: f64, floor_speed: f64) -> Profile {
    let a = block.acceleration.max(1e-9);
    let nominal = block.nominal_speed;
    let entry = entry.max(floor_speed).min(nominal.max(floor_speed));
    let exit = exit.max(floor_speed).min(nominal.max(floor_speed));
    let length = block.length_deg;
    let mut accelerate_d = ((nominal * nominal - entry * entry) / (2.0 * a)).max(0.0);
    let decelerate_d = ((nominal * nominal - exit * exit) / (2.0 * a)).max(0.0);
    let mut cruise_d = length - accelerate_d - decelerate_d;
    if cruise_d < 0.0 {
        // No cruise: accelerate and decelerate meet ("intersection_distance").
        accelerate_d =
            ((2.0 * a * length - entry * entry + exit * exit) / (4.0 * a)).clamp(0.0, length);
        cruise_d = 0.0;
    }
    let peak = max_allowable_speed(a, entry, accelerate_d).max(entry);
    let decelerate_d = (length - accelerate_d - cruise_d).max(0.0);
    let accelerate_s = (peak - entry) / a;
    let cruise_s = if peak > 0.0 { cruise_d / peak } else { 0.0 };
    // Decelerating from the peak over the rest of the block, never below the exit speed (Marlin's stepper holds
    // the final rate once reached).
    let end_speed = (peak * peak - 2.0 * a * decelerate_d)
        .max(0.0)
        .sqrt()
        .max(exit.min(peak));
    let decelerate_s = if decelerate_d > 0.0 {
        2.0 * decelerate_d / (peak + end_speed)
    } else {
        0.0
    };
    Profile {
        entry,
        peak,
        exit: end_speed,
        accelerate_s,
        cruise_s,
        decelerate_s,
        acceleration: a,
    }
}

/// The planner: blocks in joint space and the one being executed.
#[derive(Debug, Clone)]
pub struct JointPlanner {
    /// The planner's numbers; the firmware changes them with `M2400`, `M204` and `M205`.
    pub settings: PlannerSettings,
    blocks: VecDeque<Block>,
    /// The trapezoid of the block being executed, fixed when it started, and the time spent in it.
    running: Option<(Profile, f64)>,
    /// Where the planner's last block ends (Marlin's `position[]`), which dropped blocks do not move.
    position: JointAngles,
    previous_speed: [f64; 3],
    previous_nominal_speed: f64,
}

impl JointPlanner {
    /// An empty planner whose position is `position`.
    pub fn new(settings: PlannerSettings, position: JointAngles) -> Self {
        JointPlanner {
            settings,
            blocks: VecDeque::new(),
            running: None,
            position,
            previous_speed: [0.0; 3],
            previous_nominal_speed: 0.0,
        }
    }

    /// Blocks in the planner, the one being executed included.
    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    /// Whether no block is planned or running.
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// Whether the planner holds `capacity` blocks (the firmware waits before it adds one).
    pub fn is_full(&self) -> bool {
        self.blocks.len() >= self.settings.capacity
    }

    /// Empties the planner and puts its position at `joints` (a quick stop, or the encoders after `M17`).
    pub fn reset(&mut self, joints: JointAngles) {
        self.blocks.clear();
        self.running = None;
        self.position = joints;
    }

    /// Adds a block to `target` at `feed_deg_s` along the joint path (`buffer_line`); `false` when it was
    /// dropped as too short. The caller checks [`Self::is_full`] first (the firmware waits there).
    pub fn buffer_line(&mut self, target: JointAngles, feed_deg_s: f64) -> bool {
        let s = self.settings;
        let delta = [
            target.base_deg - self.position.base_deg,
            target.lower_deg - self.position.lower_deg,
            target.upper_deg - self.position.upper_deg,
        ];
        let steps = delta.map(|d| (d * s.steps_per_deg).abs().round());
        if steps.iter().all(|&n| n <= s.drop_steps) || feed_deg_s.is_nan() || feed_deg_s <= 0.0 {
            return false;
        }
        let length_deg = delta[0].hypot(delta[1]).hypot(delta[2]);
        let moves_queued = self.blocks.len();
        let mut inverse_s = feed_deg_s / length_deg;
        if moves_queued > 1 && moves_queued < s.capacity / 2 {
            let segment_us = (1e6 / inverse_s).round();
            let min_us = s.min_segment_time_s * 1e6;
            if segment_us < min_us {
                inverse_s = 1e6
                    / (segment_us + (2.0 * (min_us - segment_us) / moves_queued as f64).round());
            }
        }
        let mut nominal_speed = length_deg * inverse_s;
        let mut current_speed = delta.map(|d| d * inverse_s);
        let speed_factor = current_speed
            .iter()
            .map(|v| {
                if v.abs() > s.max_axis_speed_deg_s {
                    s.max_axis_speed_deg_s / v.abs()
                } else {
                    1.0
                }
            })
            .fold(1.0, f64::min);
        if speed_factor < 1.0 {
            current_speed = current_speed.map(|v| v * speed_factor);
            nominal_speed *= speed_factor;
        }
        let acceleration = s.acceleration_deg_s2;
        let mut vmax_junction = s.xy_jerk_deg_s * 0.5;
        let half_z_jerk = s.z_jerk_deg_s * 0.5;
        if current_speed[2].abs() > half_z_jerk {
            vmax_junction = vmax_junction.min(half_z_jerk);
        }
        vmax_junction = vmax_junction.min(nominal_speed);
        if moves_queued > 1 && self.previous_nominal_speed > 0.0001 {
            let dsx = current_speed[0] - self.previous_speed[0];
            let dsy = current_speed[1] - self.previous_speed[1];
            let dsz = (current_speed[2] - self.previous_speed[2]).abs();
            let jerk = dsx.hypot(dsy);
            let mut factor: f64 = 1.0;
            if jerk > s.xy_jerk_deg_s {
                factor = s.xy_jerk_deg_s / jerk;
            }
            if dsz > s.z_jerk_deg_s {
                factor = factor.min(s.z_jerk_deg_s / dsz);
            }
            vmax_junction = self.previous_nominal_speed.min(nominal_speed * factor);
        }
        let v_allowable = max_allowable_speed(acceleration, s.minimum_speed_deg_s, length_deg);
        self.blocks.push_back(Block {
            start: self.position,
            end: target,
            length_deg,
            nominal_speed,
            acceleration,
            max_entry_speed: vmax_junction,
            entry_speed: vmax_junction.min(v_allowable),
            nominal_length_flag: nominal_speed <= v_allowable,
        });
        self.previous_speed = current_speed;
        self.previous_nominal_speed = nominal_speed;
        self.position = target;
        self.replan();
        true
    }

    /// The reverse and forward passes over the blocks that have not started.
    fn replan(&mut self) {
        let first = usize::from(self.running.is_some());
        let n = self.blocks.len();
        if n <= first {
            return;
        }
        let floor = self.settings.minimum_speed_deg_s;
        // Reverse: each block's entry no faster than it can brake to the next one's entry.
        let mut next_entry = floor;
        for i in (first..n).rev() {
            let block = &mut self.blocks[i];
            block.entry_speed = if !block.nominal_length_flag && block.max_entry_speed > next_entry
            {
                block.max_entry_speed.min(max_allowable_speed(
                    block.acceleration,
                    next_entry,
                    block.length_deg,
                ))
            } else {
                block.max_entry_speed
            };
            next_entry = block.entry_speed;
        }
        // Forward: no faster than the block before can accelerate to.
        let mut previous = match self.running {
            Some((profile, _)) => Some((profile.entry, self.blocks[0])),
            None => None,
        };
        for i in first..n {
            if let Some((previous_entry, previous_block)) = previous
                && !previous_block.nominal_length_flag
            {
                let reachable = max_allowable_speed(
                    previous_block.acceleration,
                    previous_entry,
                    previous_block.length_deg,
                );
                let block = &mut self.blocks[i];
                block.entry_speed = block.entry_speed.min(reachable);
            }
            previous = Some((self.blocks[i].entry_speed, self.blocks[i]));
        }
    }

    fn profile_of(&self, index: usize) -> Option<Profile> {
        let block = self.blocks.get(index)?;
        let exit = self
            .blocks
            .get(index + 1)
            .map_or(self.settings.minimum_speed_deg_s, |b| b.entry_speed);
        let floor = self.settings.minimum_step_rate / self.settings.steps_per_deg;
        Some(trapezoid(block, block.entry_speed, exit, floor))
    }

    /// Seconds of motion left in the plan as it stands (no block added).
    pub fn remaining_s(&self) -> f64 {
        let mut total = 0.0;
        for index in 0..self.blocks.len() {
            match (index, self.running) {
                (0, Some((profile, elapsed))) => total += (profile.duration_s() - elapsed).max(0.0),
                _ => total += self.profile_of(index).map_or(0.0, |p| p.duration_s()),
            }
        }
        total
    }

    /// Executes `dt_s` seconds of the plan; returns the joint setpoint, or `None` when the planner is empty.
    pub fn step(&mut self, mut dt_s: f64) -> Option<JointAngles> {
        loop {
            let front = *self.blocks.front()?;
            let (profile, elapsed) = match self.running {
                Some(running) => running,
                None => {
                    let profile = self.profile_of(0)?;
                    (profile, 0.0)
                }
            };
            let left = profile.duration_s() - elapsed;
            if left <= dt_s {
                dt_s -= left;
                self.blocks.pop_front();
                self.running = None;
                if self.blocks.is_empty() {
                    return Some(front.end);
                }
                continue;
            }
            let elapsed = elapsed + dt_s;
            self.running = Some((profile, elapsed));
            let fraction = (profile.distance_at(elapsed) / front.length_deg).clamp(0.0, 1.0);
            return Some(lerp_joints(&front.start, &front.end, fraction));
        }
    }

    /// The speed along the joint path now, deg/s (0 when idle).
    pub fn speed_deg_s(&self) -> f64 {
        match self.running {
            Some((profile, elapsed)) => profile.speed_at(elapsed),
            None => 0.0,
        }
    }
}

/// The joint angles a `fraction` (clamped to 0–1) of the way from `from` to `to`, each joint linearly.
pub fn lerp_joints(from: &JointAngles, to: &JointAngles, fraction: f64) -> JointAngles {
    let f = fraction.clamp(0.0, 1.0);
    JointAngles::new(
        from.base_deg + f * (to.base_deg - from.base_deg),
        from.lower_deg + f * (to.lower_deg - from.lower_deg),
        from.upper_deg + f * (to.upper_deg - from.upper_deg),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_to_end(planner: &mut JointPlanner) -> f64 {
        let mut t = 0.0;
        while !planner.is_empty() {
            planner.step(0.001);
            t += 0.001;
        }
        t
    }

    #[test]
    fn a_long_block_is_a_trapezoid_at_the_feedrate() {
        let mut planner = JointPlanner::new(
            PlannerSettings::default(),
            JointAngles::new(90.0, 90.0, 10.0),
        );
        // 60 deg at 30 deg/s and 200 deg/s², from half the jerk (2.5) to the slowest step rate (120/320 deg/s).
        assert!(planner.buffer_line(JointAngles::new(150.0, 90.0, 10.0), 30.0));
        let (v, a, v0, v1) = (30.0f64, 200.0, 2.5, 120.0 / 320.0);
        let ramps = (v * v - v0 * v0) / (2.0 * a) + (v * v - v1 * v1) / (2.0 * a);
        let expected = (v - v0) / a + (v - v1) / a + (60.0 - ramps) / v;
        let t = run_to_end(&mut planner);
        assert!((t - expected).abs() < 0.01, "{t} vs {expected}");
    }

    #[test]
    fn tiny_blocks_are_dropped_and_join_the_next() {
        let mut planner = JointPlanner::new(
            PlannerSettings::default(),
            JointAngles::new(90.0, 90.0, 10.0),
        );
        assert!(!planner.buffer_line(JointAngles::new(90.01, 90.0, 10.0), 30.0));
        assert!(planner.buffer_line(JointAngles::new(90.03, 90.0, 10.0), 30.0));
        assert_eq!(planner.len(), 1);
    }

    #[test]
    fn a_draining_buffer_slows_short_blocks_down() {
        let settings = PlannerSettings::default();
        let mut planner = JointPlanner::new(settings, JointAngles::new(90.0, 90.0, 10.0));
        for k in 1..=4 {
            planner.buffer_line(JointAngles::new(90.0 + 0.1 * k as f64, 90.0, 10.0), 50.0);
        }
        // Blocks 3 and 4 were added with 2 and 3 queued: 2 ms nominal becomes 2 + 18 and 2 + 12 ms.
        let nominal = planner.blocks[2].nominal_speed;
        assert!((0.1 / nominal - 0.020).abs() < 1e-4, "{}", 0.1 / nominal);
        let nominal = planner.blocks[3].nominal_speed;
        assert!((0.1 / nominal - 0.014).abs() < 1e-4, "{}", 0.1 / nominal);
    }
}
