//! The twin keeps the firmware's clock: a log of long moves at several feedrates replays in the twin (emulator +
//! MuJoCo) in the time the firmware needs for the same moves, computed here on its own from the firmware's rules
//! and not from the emulator's planner:
//! - Marlin_main.cpp `line_to_destination`: a move of Cartesian length d at F is cut into max(1, ⌊100·d/(F/60)⌋)
//!   segments, each end solved by inverse kinematics;
//! - planner.cpp `buffer_line`: each segment is a block in joint space (degrees), run at F/60 deg/s along the
//!   joint path; over a long move the blocks join at full speed, so the move is one trapezoid from rest to rest
//!   with the normal mode's acceleration (uArmAPI.cpp: 200 deg/s²), starting and ending at half the jerk (5 deg/s);
//! - the look-ahead (planner.cpp `reverse_pass`): the planner holds 12 blocks (Configuration_adv.h
//!   BLOCK_BUFFER_SIZE) and the last one must end at rest, so a block is never faster than it can brake within
//!   the 11 blocks behind it: with segments of s degrees the cruise speed is at most √(2·a·11·s). With 100
//!   segments per nominal second this, not F, bounds fast moves.
//!
//! The replay's `sim_time_s` is the motion plus the settle time after each line; the settle is taken off.

use esfp::arm::kinematics::{JointAngles, Kinematics};
use esfp::twin::Twin;
use esfp::twin::replay::{ReplaySettings, parse_log, replay};
use nalgebra::Vector3;

const ACCELERATION_DEG_S2: f64 = 200.0;
const HALF_JERK_DEG_S: f64 = 2.5;

fn joint_distance(a: &JointAngles, b: &JointAngles) -> f64 {
    ((a.base_deg - b.base_deg).powi(2)
        + (a.lower_deg - b.lower_deg).powi(2)
        + (a.upper_deg - b.upper_deg).powi(2))
    .sqrt()
}

/// The firmware's time for one straight move, from its rules alone.
fn firmware_move_s(from: &Vector3<f64>, to: &Vector3<f64>, feed: f64, lookahead: bool) -> f64 {
    let kinematics = Kinematics::default();
    let d = (to - from).norm();
    let segments = ((100.0 * d / (feed / 60.0)).floor() as usize).max(1);
    let mut previous = kinematics.inverse(from).unwrap();
    let mut path_deg = 0.0;
    for k in 1..=segments {
        let point = from + (to - from) * (k as f64 / segments as f64);
        let joints = kinematics.inverse(&point).unwrap();
        path_deg += joint_distance(&previous, &joints);
        previous = joints;
    }
    let a = ACCELERATION_DEG_S2;
    let v0 = HALF_JERK_DEG_S;
    let segment_deg = path_deg / segments as f64;
    let v = if lookahead {
        (feed / 60.0).min((v0 * v0 + 2.0 * a * 11.0 * segment_deg).sqrt())
    } else {
        feed / 60.0
    };
    let ramp_deg = (v * v - v0 * v0) / (2.0 * a);
    if 2.0 * ramp_deg <= path_deg {
        2.0 * (v - v0) / a + (path_deg - 2.0 * ramp_deg) / v
    } else {
        let peak = (v0 * v0 + a * path_deg).sqrt();
        2.0 * (peak - v0) / a
    }
}

#[test]
fn long_moves_at_several_feedrates_take_the_firmwares_joint_space_time() {
    let moves: [([f64; 3], f64); 6] = [
        ([250.0, 160.0, 40.0], 3000.0),
        ([200.0, 0.0, 150.0], 3000.0),
        ([150.0, -150.0, 100.0], 1500.0),
        ([280.0, 50.0, 20.0], 6000.0),
        ([200.0, 0.0, 150.0], 1000.0),
        ([120.0, 180.0, 60.0], 4500.0),
    ];
    let mut log = String::new();
    let mut expected_s = 0.0;
    let mut from = Kinematics::HOME_MM;
    for ([x, y, z], feed) in moves {
        log.push_str(&format!("G0 X{x} Y{y} Z{z} F{feed}\n"));
        let to = Vector3::new(x, y, z);
        expected_s += firmware_move_s(&from, &to, feed, true);
        from = to;
    }
    let lines = parse_log(&log, std::path::Path::new("moves.gcode")).unwrap();
    let settings = ReplaySettings::default();
    let report = replay(&lines, Twin::default_arm().unwrap(), &settings);
    assert_eq!(report.accepted, moves.len() as u64, "{report:?}");
    assert_eq!(report.reach_violations, 0, "{report:?}");
    // One settle after each line and one at the end of the file.
    let motion_s = report.sim_time_s - settings.settle_s * (moves.len() + 1) as f64;
    let ratio = motion_s / expected_s;
    eprintln!("twin motion {motion_s:.3} s, firmware {expected_s:.3} s, ratio {ratio:.3}");
    assert!(
        (0.85..=1.15).contains(&ratio),
        "twin {motion_s} s vs firmware {expected_s} s"
    );
}

#[test]
fn the_issue_example_is_far_faster_than_a_cartesian_reading_of_f() {
    // G0 X250 Y160 Z40 F3000 from home: d/(F/60) = 4.0 s if F were Cartesian; the joint path at F/60 deg/s takes
    // about 1.7 s, and the 12-block look-ahead over its 0.5° segments stretches that to about 2.7 s.
    let target = Vector3::new(250.0, 160.0, 40.0);
    let nominal_s = firmware_move_s(&Kinematics::HOME_MM, &target, 3000.0, false);
    let planned_s = firmware_move_s(&Kinematics::HOME_MM, &target, 3000.0, true);
    assert!((1.4..2.0).contains(&nominal_s), "{nominal_s}");
    assert!(planned_s >= nominal_s && planned_s < 3.5, "{planned_s}");
}
