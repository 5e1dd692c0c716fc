//! Property tests of the retargeter against the firmware's own reachable set: whatever the human pose stream
//! (random, NaN, huge, zero-length arms, teleports, missing frames, wild covariances), every command is
//! reachable, finite, within the speed limit, and the wrist stays in the servo range.

use esfp::arm::Kinematics;
use esfp::arm::kinematics::EndEffector;
use esfp::retarget::{ArmObservation, RetargetConfig, Retargeter, RobotFromHuman, TickState};
use esfp::skeleton::{JOINT_COUNT, Pose, joint};
use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;

#[derive(Debug, Clone)]
enum Frame {
    Missing,
    Arm {
        shoulder: [f64; 3],
        elbow: [f64; 3],
        wrist: [f64; 3],
        hand: [f64; 3],
        covariance_trace: Option<f64>,
    },
}

fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1.0..1.0_f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => prop_oneof![Just(1e6), Just(-1e300), Just(1e300), Just(0.0)],
        1 => -100.0..100.0_f64,
    ]
}

fn point() -> impl Strategy<Value = [f64; 3]> {
    [coordinate(), coordinate(), coordinate()]
}

fn frame() -> impl Strategy<Value = Frame> {
    let trace = prop_oneof![
        Just(None),
        (0.0..0.02_f64).prop_map(Some),
        Just(Some(f64::NAN)),
        Just(Some(1e9)),
    ];
    prop_oneof![
        1 => Just(Frame::Missing),
        // A plausible arm: shoulder near (0, −0.2, 1.4), elbow and wrist within arm's length.
        6 => (
            [-0.05..0.05_f64, -0.25..-0.15, 1.35..1.45],
            [-0.3..0.3_f64, -0.3..0.3, -0.3..0.3],
            [-0.3..0.3_f64, -0.3..0.3, -0.3..0.3],
            [-0.1..0.1_f64, -0.1..0.1, -0.1..0.1],
            trace.clone(),
        )
            .prop_map(|(s, e, w, h, covariance_trace)| {
                let elbow = [s[0] + e[0], s[1] + e[1], s[2] + e[2]];
                let wrist = [elbow[0] + w[0], elbow[1] + w[1], elbow[2] + w[2]];
                let hand = [wrist[0] + h[0], wrist[1] + h[1], wrist[2] + h[2]];
                Frame::Arm { shoulder: s, elbow, wrist, hand, covariance_trace }
            }),
        // Zero-length arm: every joint at one point.
        1 => (point(), trace.clone()).prop_map(|(p, covariance_trace)| Frame::Arm {
            shoulder: p, elbow: p, wrist: p, hand: p, covariance_trace,
        }),
        // Anything at all, teleports and non-finite values included.
        3 => (point(), point(), point(), point(), trace).prop_map(|(shoulder, elbow, wrist, hand, covariance_trace)| {
            Frame::Arm { shoulder, elbow, wrist, hand, covariance_trace }
        }),
    ]
}

fn pose_of(frame: &Frame) -> Option<(Pose, Option<[Matrix3<f64>; JOINT_COUNT]>)> {
    match frame {
        Frame::Missing => None,
        Frame::Arm {
            shoulder,
            elbow,
            wrist,
            hand,
            covariance_trace,
        } => {
            let mut pose = [Vector3::zeros(); JOINT_COUNT];
            pose[joint::RIGHT_SHOULDER] = Vector3::from(*shoulder);
            pose[joint::RIGHT_ELBOW] = Vector3::from(*elbow);
            pose[joint::RIGHT_WRIST] = Vector3::from(*wrist);
            pose[joint::RIGHT_HAND] = Vector3::from(*hand);
            let covariance =
                covariance_trace.map(|trace| [Matrix3::identity() * (trace / 3.0); JOINT_COUNT]);
            Some((pose, covariance))
        }
    }
}

fn calibration() -> impl Strategy<Value = RobotFromHuman> {
    prop_oneof![
        Just(RobotFromHuman::Side),
        Just(RobotFromHuman::Mirror),
        Just(RobotFromHuman::Matrix([
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0]
        ])),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn every_command_is_reachable_finite_and_within_limits(
        frames in prop::collection::vec(frame(), 1..120),
        rate in prop_oneof![Just(20.0), Just(30.0), Just(60.0)],
        rotation in calibration(),
    ) {
        let kinematics = Kinematics::new(EndEffector::Normal);
        let mut config = RetargetConfig { command_rate_hz: rate, ..RetargetConfig::default() };
        config.calibration.robot_from_human = rotation;
        let max_step = config.max_step_mm();
        let max_wrist_step = config.wrist.max_speed_deg_s / rate;
        let mut retargeter = Retargeter::new(config, kinematics).unwrap();
        let mut position = retargeter.commanded_in_robot_mm();
        let mut wrist = f64::from(retargeter.commanded_wrist_deg());
        for frame in &frames {
            let decoded = pose_of(frame);
            let observation = decoded.as_ref().map(|(pose, covariance)| ArmObservation {
                joints_in_human: pose,
                covariance_in_human_m2: covariance.as_ref(),
            });
            let tick = retargeter.tick(observation);
            if let Some(command) = tick.command {
                let target = command.position_in_robot_mm;
                prop_assert!(target.iter().all(|c| c.is_finite()), "non-finite target {target}");
                prop_assert!(kinematics.is_reachable(&target), "unreachable target {target}");
                prop_assert!(
                    esfp::retarget::reach::straight_path_reachable(&kinematics, &position, &target),
                    "the move {position} -> {target} crosses the unreachable set"
                );
                let step = (target - position).norm();
                prop_assert!(step <= max_step + 1e-6, "step {step} > {max_step}");
                prop_assert!(command.feedrate_mm_min.is_finite() && command.feedrate_mm_min > 0.0);
                prop_assert!(command.wrist_deg <= 180);
                let wrist_step = (f64::from(command.wrist_deg) - wrist).abs();
                prop_assert!(wrist_step <= max_wrist_step + 1e-9, "wrist step {wrist_step}");
                for arm_command in command.commands() {
                    // Every command encodes, so nothing the retargeter emits is refused before it is sent.
                    prop_assert!(arm_command.to_gcode().is_ok(), "{arm_command:?}");
                }
                position = target;
                wrist = f64::from(command.wrist_deg);
            }
        }
    }
}

fn steady_pose() -> Pose {
    let mut pose = [Vector3::zeros(); JOINT_COUNT];
    pose[joint::RIGHT_SHOULDER] = Vector3::new(0.0, -0.2, 1.4);
    pose[joint::RIGHT_ELBOW] = Vector3::new(0.2, -0.2, 1.3);
    pose[joint::RIGHT_WRIST] = Vector3::new(0.4, -0.2, 1.35);
    pose[joint::RIGHT_HAND] = Vector3::new(0.48, -0.2, 1.35);
    pose
}

#[test]
fn a_burst_of_high_variance_frames_produces_no_large_motion() {
    let config = RetargetConfig::default();
    let slow = config.uncertainty.slow_trace_m2;
    let hold = config.uncertainty.hold_trace_m2;
    let max_step = config.max_step_mm();
    let mut retargeter = Retargeter::new(config, Kinematics::new(EndEffector::Normal)).unwrap();
    let steady = steady_pose();
    let confident = [Matrix3::identity() * (slow / 10.0); JOINT_COUNT];
    for _ in 0..150 {
        retargeter.tick(Some(ArmObservation {
            joints_in_human: &steady,
            covariance_in_human_m2: Some(&confident),
        }));
    }
    let settled = retargeter.commanded_in_robot_mm();

    // A burst of 1 s in which the estimate jumps around by decimetres and says it is very unsure.
    let unsure = [Matrix3::identity() * (hold / 2.0); JOINT_COUNT];
    let mut state = 12345_u64;
    for _ in 0..30 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let jump = ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.8;
        let mut noisy = steady;
        noisy[joint::RIGHT_WRIST] += Vector3::new(jump, -jump, jump * 0.5);
        noisy[joint::RIGHT_ELBOW] += Vector3::new(-jump * 0.5, jump, 0.0);
        let tick = retargeter.tick(Some(ArmObservation {
            joints_in_human: &noisy,
            covariance_in_human_m2: Some(&unsure),
        }));
        assert_eq!(tick.state, TickState::HeldUncertain);
        assert!(tick.command.is_none());
    }
    assert_eq!(retargeter.commanded_in_robot_mm(), settled);

    // Half-way between the thresholds the arm moves, at half speed at most.
    let between = [Matrix3::identity() * ((slow + hold) / 2.0 / 3.0); JOINT_COUNT];
    let mut previous = settled;
    let mut moved = 0.0;
    for k in 0..30 {
        let mut shifted = steady;
        shifted[joint::RIGHT_WRIST] += Vector3::new(0.0, 0.0, 0.2 * (k as f64 / 30.0));
        let tick = retargeter.tick(Some(ArmObservation {
            joints_in_human: &shifted,
            covariance_in_human_m2: Some(&between),
        }));
        if let Some(command) = tick.command {
            let step = (command.position_in_robot_mm - previous).norm();
            assert!(step <= max_step * 0.5 + 1e-6, "step {step}");
            moved += step;
            previous = command.position_in_robot_mm;
        }
    }
    assert!(
        moved > 0.0,
        "a moderately unsure estimate still moves the arm"
    );
}

/// A unit vector from two angles.
fn direction(azimuth: f64, elevation: f64) -> Vector3<f64> {
    Vector3::new(
        elevation.cos() * azimuth.cos(),
        elevation.cos() * azimuth.sin(),
        elevation.sin(),
    )
}

/// One arm of a body of the given segment lengths, pointing its upper arm and forearm along two directions.
fn arm_pose(
    shoulder: Vector3<f64>,
    upper_m: f64,
    forearm_m: f64,
    upper: (f64, f64),
    fore: (f64, f64),
) -> Pose {
    let mut pose = [Vector3::zeros(); JOINT_COUNT];
    let elbow = shoulder + direction(upper.0, upper.1) * upper_m;
    let wrist = elbow + direction(fore.0, fore.1) * forearm_m;
    pose[joint::RIGHT_SHOULDER] = shoulder;
    pose[joint::RIGHT_ELBOW] = elbow;
    pose[joint::RIGHT_WRIST] = wrist;
    pose[joint::RIGHT_HAND] = wrist + direction(fore.0, fore.1) * 0.08;
    pose
}

fn angles() -> impl Strategy<Value = (f64, f64)> {
    (-3.2..3.2_f64, -1.57..1.57_f64)
}

fn body() -> impl Strategy<Value = ([f64; 3], f64, f64)> {
    // Shoulder anywhere near a standing person's, segments from a child's to a tall adult's.
    (
        [-1.0..1.0_f64, -1.0..1.0, 0.8..1.8],
        0.15..0.45_f64,
        0.15..0.45_f64,
    )
}

/// `margin` from the boundary: the point pushed that far along each axis either way is still reachable.
fn reachable_with_margin(kinematics: &Kinematics, p: &Vector3<f64>, margin: f64) -> bool {
    let pushes = [
        Vector3::zeros(),
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
    ];
    pushes
        .iter()
        .all(|push| kinematics.is_reachable(&(p + push * margin)))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    /// The default (`workspace`) mapping: any pose of any body size maps inside the reachable set, a margin from
    /// its boundary and above the desk, without projection.
    #[test]
    fn workspace_targets_of_random_poses_and_bodies_are_reachable_with_the_margin(
        (shoulder, upper_m, forearm_m) in body(),
        poses in prop::collection::vec((angles(), angles()), 1..40),
        rotation in calibration(),
    ) {
        let kinematics = Kinematics::new(EndEffector::Normal);
        let mut config = RetargetConfig::default();
        config.calibration.robot_from_human = rotation;
        // The fit guarantees the margin at its probes; between them and after rounding a little less is certain.
        let margin = config.boundary_margin_mm * 0.8;
        let floor = config.min_tool_height_mm;
        let mut retargeter = Retargeter::new(config, kinematics).unwrap();
        for (upper, fore) in &poses {
            let pose = arm_pose(Vector3::from(shoulder), upper_m, forearm_m, *upper, *fore);
            let tick = retargeter.tick(Some(ArmObservation { joints_in_human: &pose, covariance_in_human_m2: None }));
            let mapped = tick.mapped_in_robot_mm.unwrap();
            prop_assert!(!tick.clipped, "clipped {mapped}");
            prop_assert!(reachable_with_margin(&kinematics, &mapped, margin), "{mapped} not {margin} mm inside");
            prop_assert!(mapped.z >= floor + margin, "{mapped} below the floor");
            if let Some(command) = tick.command {
                prop_assert!(kinematics.is_reachable(&command.position_in_robot_mm));
            }
        }
    }

    /// Moving the wrist along any robot axis (after a random history, which sets the running centre, the gain
    /// and the arm length) never moves the mapped target the other way along that axis, in either mode.
    #[test]
    fn moving_the_wrist_along_an_axis_never_moves_the_target_the_other_way(
        (shoulder, upper_m, forearm_m) in body(),
        history in prop::collection::vec((angles(), angles()), 0..30),
        now in (angles(), angles()),
        axis in 0..3_usize,
        shift_m in 0.0..0.4_f64,
        rotation in calibration(),
        affine in any::<bool>(),
    ) {
        let kinematics = Kinematics::new(EndEffector::Normal);
        let mut config = RetargetConfig::default();
        if affine {
            config.mapping = esfp::retarget::MappingMode::Affine;
        }
        let robot_from_human = rotation.matrix();
        config.calibration.robot_from_human = rotation;
        let mut retargeter = Retargeter::new(config, kinematics).unwrap();
        let shoulder = Vector3::from(shoulder);
        for (upper, fore) in &history {
            let pose = arm_pose(shoulder, upper_m, forearm_m, *upper, *fore);
            retargeter.tick(Some(ArmObservation { joints_in_human: &pose, covariance_in_human_m2: None }));
        }
        let pose = arm_pose(shoulder, upper_m, forearm_m, now.0, now.1);
        let mut moved = pose;
        // The human-frame displacement that is `shift_m` along the robot axis.
        let along_robot_axis = robot_from_human.try_inverse().unwrap() * Vector3::ith(axis, shift_m);
        moved[joint::RIGHT_WRIST] += along_robot_axis;
        moved[joint::RIGHT_HAND] += along_robot_axis;
        let mut other = retargeter.clone();
        let here = retargeter
            .tick(Some(ArmObservation { joints_in_human: &pose, covariance_in_human_m2: None }))
            .mapped_in_robot_mm
            .unwrap();
        let there = other
            .tick(Some(ArmObservation { joints_in_human: &moved, covariance_in_human_m2: None }))
            .mapped_in_robot_mm
            .unwrap();
        prop_assert!(there[axis] >= here[axis] - 1e-6, "axis {axis}: {here} -> {there}");
    }
}
