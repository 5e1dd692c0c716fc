//! End-to-end runs into the in-process twin: start-up checks, streaming, safe stop, the command log.

use std::sync::atomic::AtomicBool;

use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::link::{EmulatorSink, RecorderSink, Sink};
use esfp::arm::session::{Clock, EndReason, Session, SessionConfig};
use esfp::pipeline::{HumanFrame, Motion, RunConfig, run_motion};
use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::Vector3;

/// A right arm raised to the side and waving: the wrist swings ±0.15 m around a point above the shoulder.
pub fn waving_motion(seconds: f64, fps: f64) -> Motion {
    let frames = (0..(seconds * fps) as usize)
        .map(|i| {
            let t = i as f64 / fps;
            let mut pose = [Vector3::zeros(); JOINT_COUNT];
            let shoulder = Vector3::new(0.0, -0.18, 1.4);
            let swing = (t * 2.0 * std::f64::consts::PI * 0.8).sin();
            let elbow = shoulder + Vector3::new(0.05, -0.2, 0.15);
            let wrist = elbow + Vector3::new(0.05, -0.05 + 0.15 * swing, 0.25);
            pose[joint::RIGHT_SHOULDER] = shoulder;
            pose[joint::RIGHT_ELBOW] = elbow;
            pose[joint::RIGHT_WRIST] = wrist;
            pose[joint::RIGHT_HAND] = wrist + Vector3::new(0.02, -0.02, 0.07);
            // Drop a few frames, as an estimator would.
            (i % 37 != 5).then_some(HumanFrame {
                joints_in_human: pose,
                covariance_in_human_m2: None,
            })
        })
        .collect();
    Motion { fps, frames }
}

fn twin() -> EmulatorSink<Emulator<IdealPlant>> {
    EmulatorSink::new(Emulator::new(
        IdealPlant::at_home(),
        EmulatorConfig::default(),
    ))
}

#[test]
fn a_run_into_the_twin_starts_streams_stops_and_logs() {
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("run.gcode");
    let recorder = RecorderSink::create(&log_path).unwrap();
    let mut session = Session::new(
        SessionConfig::default(),
        Box::new(twin()),
        vec![Box::new(recorder) as Box<dyn Sink>],
        Clock::simulated(),
    );
    let motion = waving_motion(4.0, 30.0);
    let outcome = run_motion(
        &motion,
        &crate::util::arm_only_run_config(),
        &mut session,
        &AtomicBool::new(false),
    );
    let summary = &outcome.summary;
    assert_eq!(summary.end, EndReason::Finished, "{summary:?}");
    assert!(outcome.error.is_none());
    assert_eq!(summary.frames, 120);
    assert!(summary.frames_with_pose < 120);
    assert!(summary.commands > 30, "{summary:?}");
    assert_eq!(summary.rejected_e22, 0);
    assert_eq!(summary.busy_e23, 0);
    assert_eq!(summary.unknown_command, 0);
    assert!(
        summary.stop.quick_stop_sent && summary.stop.returned_home,
        "{:?}",
        summary.stop
    );
    assert_eq!(summary.identity.home_reported_mm, [200.0, 0.0, 150.0]);
    eprintln!(
        "mean tracking error {:.3} mm, max {:.3} mm over {} samples, clipped {:.1}%",
        summary.tracking_error_mm_mean,
        summary.tracking_error_mm_max,
        summary.tracking_samples,
        summary.clipped_share * 100.0
    );
    assert!(summary.tracking_error_mm_mean < 5.0);
    assert_eq!(summary.rejected_e26, 0);
    // On the firmware's clock: the tool (the twin's tool site) keeps to the speed the commands keep, the
    // planner's streamed cap below the configured 200 mm/s, and a quick stop waits no longer than the bound.
    let stream_speed_mm_s = esfp::arm::emulator::PlannerSettings::default()
        .streamed_tool_speed_cap_mm_s()
        .min(RunConfig::default().retarget.max_speed_mm_s);
    let tool_speed = summary.max_tool_speed_mm_s.unwrap();
    eprintln!(
        "max tool speed {tool_speed:.1} mm/s (stream {stream_speed_mm_s} mm/s), stop latency {:?} ms (bound {} ms)",
        summary.stop_latency_ms, summary.stop_latency_bound_ms
    );
    assert!(tool_speed <= 1.1 * stream_speed_mm_s, "{tool_speed}");
    let stop_latency_ms = summary.stop_latency_ms.unwrap();
    assert!(
        stop_latency_ms > 0.0 && stop_latency_ms <= summary.stop_latency_bound_ms,
        "{stop_latency_ms}"
    );

    let log = std::fs::read_to_string(&log_path).unwrap();
    let lines: Vec<&str> = log.lines().collect();
    assert!(
        lines.first().unwrap().starts_with("t=0.0000 #1 P2203"),
        "{}",
        lines[0]
    );
    assert!(lines.iter().any(|l| l.contains(" M17")));
    assert!(lines.iter().any(|l| l.contains(" M2000")));
    assert_eq!(lines.len() as u64, summary.lines_sent);
    // Log times never go backwards.
    let times: Vec<f64> = lines
        .iter()
        .map(|l| l[2..l.find(' ').unwrap()].parse::<f64>().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn an_interrupted_run_stops_and_goes_home() {
    let mut session = Session::new(
        SessionConfig::default(),
        Box::new(twin()),
        Vec::new(),
        Clock::simulated(),
    );
    let outcome = run_motion(
        &waving_motion(2.0, 30.0),
        &crate::util::arm_only_run_config(),
        &mut session,
        &AtomicBool::new(true),
    );
    assert_eq!(outcome.summary.end, EndReason::Interrupted);
    assert_eq!(outcome.summary.commands, 0);
    assert!(outcome.summary.stop.quick_stop_sent);
    assert!(outcome.summary.stop.returned_home);
}

/// The emulator, except that after `healthy_lines` lines every move is answered E24 (no power), like an arm
/// whose power supply fails mid-run.
struct PowerFails {
    inner: Emulator<IdealPlant>,
    healthy_lines: usize,
    lines: usize,
}

impl esfp::arm::link::LineDevice for PowerFails {
    fn receive_line(&mut self, line: &str) -> Vec<String> {
        self.lines += 1;
        if self.lines > self.healthy_lines && line.contains(" G0 ") {
            let id = line
                .trim_start_matches('#')
                .split(' ')
                .next()
                .unwrap_or("0");
            return vec![format!("${id} E24")];
        }
        self.inner.receive_line(line)
    }
    fn advance(&mut self, dt_s: f64) -> Vec<String> {
        self.inner.advance(dt_s)
    }
    fn tool_in_robot_mm(&self) -> Option<[f64; 3]> {
        esfp::arm::link::LineDevice::tool_in_robot_mm(&self.inner)
    }
}

#[test]
fn a_firmware_failure_mid_stream_ends_the_run_with_a_stop() {
    let device = PowerFails {
        inner: Emulator::new(IdealPlant::at_home(), EmulatorConfig::default()),
        healthy_lines: 30,
        lines: 0,
    };
    let mut session = Session::new(
        SessionConfig::default(),
        Box::new(EmulatorSink::new(device)),
        Vec::new(),
        Clock::simulated(),
    );
    let outcome = run_motion(
        &waving_motion(3.0, 30.0),
        &crate::util::arm_only_run_config(),
        &mut session,
        &AtomicBool::new(false),
    );
    let EndReason::Error(message) = &outcome.summary.end else {
        panic!("expected an error, got {:?}", outcome.summary.end);
    };
    assert!(message.contains("E24"), "{message}");
    assert!(outcome.summary.stop.quick_stop_sent);
    // The way home is a move too, and this arm refuses moves now: reported, not hidden.
    assert!(!outcome.summary.stop.returned_home);
    assert!(!outcome.summary.stop.problems.is_empty());
}
