//! Live safety on the simulated clock with a scripted source: a source that stops mid-run (frozen camera), one
//! that fails (unplugged), a person who leaves the picture; and the stream's determinism.

use std::sync::atomic::AtomicBool;

use esfp::arm::link::{RecorderSink, Sink};
use esfp::arm::session::{Clock, EndReason, Session};
use esfp::pipeline::stream::{Hooks, MotionSource, ScriptStep, ScriptedSource};
use esfp::pipeline::{HumanFrame, RunOutcome, run_source, twin_sink};
use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::Vector3;

const FPS: f64 = 30.0;

/// A right arm raised forward and moving slowly sideways, at time `t_s`.
fn pose_at(t_s: f64) -> HumanFrame {
    let mut pose = [Vector3::zeros(); JOINT_COUNT];
    let shoulder = Vector3::new(0.0, -0.18, 1.4);
    let elbow = shoulder + Vector3::new(0.25, -0.02, 0.0);
    let wrist = elbow + Vector3::new(0.25, 0.1 * (t_s * 1.5).sin(), 0.05);
    pose[joint::RIGHT_SHOULDER] = shoulder;
    pose[joint::RIGHT_ELBOW] = elbow;
    pose[joint::RIGHT_WRIST] = wrist;
    pose[joint::RIGHT_HAND] = wrist + Vector3::new(0.07, 0.0, 0.0);
    HumanFrame {
        joints_in_human: pose,
        covariance_in_human_m2: None,
    }
}

fn frames(from_s: f64, to_s: f64, person: bool) -> Vec<ScriptStep> {
    let (first, last) = ((from_s * FPS).round() as u64, (to_s * FPS).round() as u64);
    (first..last)
        .map(|i| {
            let time_s = i as f64 / FPS;
            ScriptStep::Frame {
                time_s,
                frame: person.then(|| pose_at(time_s)),
            }
        })
        .collect()
}

/// Runs `source` into the twin on the simulated clock; returns the outcome and the command log's lines as
/// (time, G-code).
fn run(
    source: &mut dyn esfp::pipeline::stream::PoseSource,
) -> (RunOutcome, Vec<(f64, String)>, String) {
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("run.gcode");
    let log = RecorderSink::create(&log_path).unwrap();
    let config = crate::util::arm_only_run_config();
    let mut session = Session::new(
        config.session.clone(),
        twin_sink().unwrap(),
        vec![Box::new(log) as Box<dyn Sink>],
        Clock::simulated(),
    );
    let outcome = run_source(
        source,
        &config,
        &mut session,
        &AtomicBool::new(false),
        &mut Hooks::default(),
    );
    drop(session);
    let text = std::fs::read_to_string(&log_path).unwrap();
    let lines = text
        .lines()
        .filter_map(|line| {
            let rest = line.strip_prefix("t=")?;
            let (t, command) = rest.split_once(' ')?;
            // `#<sequence> <G-code> ; <comment>`
            let command = command.split_once(' ').map_or(command, |(_, c)| c);
            let command = command.split(" ;").next()?.trim().to_string();
            Some((t.parse().ok()?, command))
        })
        .collect();
    (outcome, lines, text)
}

fn streamed_moves_between(lines: &[(f64, String)], from_s: f64, to_s: f64) -> usize {
    lines
        .iter()
        .filter(|(t, l)| *t > from_s && *t < to_s && l.starts_with("G0 ") && !l.contains(" F1000"))
        .count()
}

#[test]
fn a_source_that_stops_mid_run_holds_then_stops_slowly_and_goes_home() {
    let config = crate::util::arm_only_run_config();
    // 3 s of motion, then the camera freezes: the next frame would only come at 30 s.
    let mut steps = frames(0.0, 3.0, true);
    steps.extend(frames(30.0, 31.0, true));
    let mut source = ScriptedSource::new(FPS, steps);
    let (outcome, lines, text) = run(&mut source);
    let summary = &outcome.summary;
    assert!(summary.stall_stopped, "{summary:#?}");
    assert_eq!(summary.source_stalls, 1);
    assert!(
        matches!(&summary.end, EndReason::Error(message) if message.contains("no frame")),
        "{:?}",
        summary.end
    );
    // Held for `stall_stop_s` (one tick of slack), not for the whole gap.
    let stop_s = config.live.stall_stop_s;
    assert!(
        (summary.stall_held_s - stop_s).abs() <= 2.0 * config.retarget.tick_s(),
        "held {} s",
        summary.stall_held_s
    );
    assert!(
        summary.stop.quick_stop_sent && summary.stop.returned_home,
        "{:?}",
        summary.stop
    );
    // The motion was followed, then nothing streamed during the hold: no burst of moves when it ends.
    assert!(summary.commands > 20, "{}", summary.commands);
    let first_move_s = lines
        .iter()
        .find(|(_, l)| l.starts_with("G0 ") && !l.contains("X200 Y0 Z150"))
        .map(|(t, _)| *t)
        .unwrap();
    // The motion's clock starts after the lead-in (the arm's approach from home); the last frame is at 3 s of
    // motion, the stall is declared `stall_ms` later.
    let stall_from_s = first_move_s + summary.lead_in_s + 3.0 + config.live.stall_ms / 1e3 + 0.1;
    let after_stall = streamed_moves_between(&lines, stall_from_s, f64::INFINITY);
    assert_eq!(after_stall, 0, "moves during or after the stall:\n{text}");
    // The end: quick stop, then the slow move home.
    let quick = lines.iter().position(|(_, l)| l == "M2000").unwrap();
    assert!(
        lines[quick..]
            .iter()
            .any(|(_, l)| l.starts_with("G0 X200 Y0 Z150") && l.contains("F1000")),
        "{text}"
    );
}

#[test]
fn a_failed_source_holds_then_stops_and_says_why() {
    let mut steps = frames(0.0, 2.0, true);
    steps.push(ScriptStep::Fail {
        message: "camera 0 unplugged".into(),
    });
    let mut source = ScriptedSource::new(FPS, steps);
    let (outcome, _lines, _) = run(&mut source);
    let summary = &outcome.summary;
    assert!(summary.stall_stopped);
    assert_eq!(
        summary.source_failure.as_deref(),
        Some("camera 0 unplugged")
    );
    assert!(
        matches!(&summary.end, EndReason::Error(message) if message.contains("camera 0 unplugged")),
        "{:?}",
        summary.end
    );
    assert!(summary.stop.returned_home);
}

#[test]
fn a_person_who_leaves_is_held_then_the_arm_goes_home_and_follows_again() {
    let config = crate::util::arm_only_run_config();
    let mut steps = frames(0.0, 3.0, true);
    steps.extend(frames(3.0, 3.0 + config.live.lost_person_s + 2.0, false));
    let back_s = 3.0 + config.live.lost_person_s + 2.0;
    // Back long enough for the arm to get home (slowly) and follow again.
    steps.extend(frames(back_s, back_s + 14.0, true));
    let mut source = ScriptedSource::new(FPS, steps);
    let (outcome, lines, text) = run(&mut source);
    let summary = &outcome.summary;
    assert_eq!(summary.end, EndReason::Finished, "{:?}", summary.end);
    assert_eq!(summary.lost_person_homes, 1);
    assert!(!summary.stall_stopped);
    // One slow move home in the middle of the run (besides the start-up's and the stop's).
    let homes: Vec<f64> = lines
        .iter()
        .filter(|(_, l)| l.starts_with("G0 X200 Y0 Z150") && l.contains("F1000"))
        .map(|(t, _)| *t)
        .collect();
    assert!(homes.len() >= 2, "{text}");
    // Following again afterwards.
    let last_home_mid = homes[0];
    assert!(
        streamed_moves_between(&lines, last_home_mid + 0.1, f64::INFINITY) > 10,
        "{text}"
    );
}

#[test]
fn the_same_motion_gives_the_same_command_log_twice() {
    let motion = esfp::pipeline::Motion {
        fps: FPS,
        frames: (0..120).map(|i| Some(pose_at(i as f64 / FPS))).collect(),
    };
    let (_, _, first) = run(&mut MotionSource::new(motion.clone()));
    let (_, _, second) = run(&mut MotionSource::new(motion));
    assert!(first.lines().count() > 50);
    assert_eq!(first, second);
}
