//! The firmware emulator driving the MuJoCo twin: homing lands where the firmware says, position reports come from
//! the simulated encoders, and `esfp twin replay` judges command logs (and fails `--strict` on a violation).

use std::process::Command;

use esfp::arm::emulator::{Emulator, EmulatorConfig};
use esfp::arm::kinematics::{JointAngles, Kinematics};
use esfp::twin::{Twin, replay};
use nalgebra::Vector3;

fn run_until_idle(emulator: &mut Emulator<Twin>, settle_s: f64) -> Vec<String> {
    let mut printed = Vec::new();
    let mut waited_s = 0.0;
    while (emulator.is_moving() || emulator.queue_len() > 0) && waited_s < 60.0 {
        printed.extend(emulator.advance(0.01));
        waited_s += 0.01;
    }
    printed.extend(emulator.advance(settle_s));
    printed
}

#[test]
fn home_through_the_emulator_lands_within_2_mm() {
    let mut twin = Twin::default_arm().unwrap();
    // Start somewhere else, so homing is a real move across the workspace.
    twin.set_pose(&JointAngles::new(140.0, 40.0, 70.0), 90.0);
    let start_mm = twin.tool_mm();
    assert!((start_mm - Kinematics::HOME_MM).norm() > 100.0);
    let mut emulator = Emulator::new(twin, EmulatorConfig::default());
    let replies = emulator.receive_line("#1 G0 X200 Y0 Z150 F5000");
    let printed = run_until_idle(&mut emulator, 0.3);
    assert!(
        replies.iter().chain(&printed).any(|line| line == "$1 ok"),
        "no ok for the home move: {replies:?} {printed:?}"
    );
    let tool_mm = emulator.plant().tool_mm();
    let error_mm = (tool_mm - Vector3::new(200.0, 0.0, 150.0)).norm();
    assert!(
        error_mm < 2.0,
        "home ended at {tool_mm:?}, {error_mm} mm off"
    );
}

#[test]
fn position_reports_come_from_the_simulated_encoders() {
    let mut emulator = Emulator::new(Twin::default_arm().unwrap(), EmulatorConfig::default());
    emulator.receive_line("#1 M2120 V0.05");
    emulator.receive_line("#2 G0 X250 Y60 Z40 F6000");
    let printed = run_until_idle(&mut emulator, 0.3);
    let reports: Vec<&String> = printed
        .iter()
        .filter(|line| line.starts_with("@3 "))
        .collect();
    assert!(reports.len() > 5, "too few reports: {printed:?}");
    // The last report after settling reads the target back through the encoders (to the report's 0.01 mm digits
    // plus the servo's gravity droop).
    let last = reports.last().unwrap();
    let value = |letter: char| -> f64 {
        last.split_whitespace()
            .find_map(|word| word.strip_prefix(letter))
            .unwrap()
            .parse()
            .unwrap()
    };
    let reported = Vector3::new(value('X'), value('Y'), value('Z'));
    assert!(
        (reported - Vector3::new(250.0, 60.0, 40.0)).norm() < 1.0,
        "{last}"
    );
    // While moving, reports differ from each other: they are measured, not the commanded end point.
    assert!(reports.first() != reports.last());
}

const PLAIN_LOG: &str = "; a plain G-code file\nM17\nG0 X200 Y0 Z150 F5000\nG0 X250 Y100 Z50 F5000\nG0 X150 Y-150 Z100 F3000\nG0 X500 Y0 Z0 ; beyond reach\nG2202 N3 V45\nG0 X220 Y0 Z0 F2000\n";

#[test]
fn a_plain_file_replays_one_move_at_a_time_and_every_move_arrives() {
    let lines = replay::parse_log(PLAIN_LOG, std::path::Path::new("plain.gcode")).unwrap();
    let report = replay::replay(
        &lines,
        Twin::default_arm().unwrap(),
        &replay::ReplaySettings::default(),
    );
    assert_eq!(report.commands, 7);
    assert_eq!(report.accepted, 6);
    assert_eq!(report.rejected_e22, 1);
    assert_eq!(report.reach_checked, 4);
    assert_eq!(report.superseded, 0);
    assert_eq!(report.reach_violations, 0);
    assert!(report.max_reach_error_mm < 2.0 && report.max_reach_error_mm > 0.0);
    assert!(!report.timed);
    assert!(report.sim_realtime_factor > 1.0);
    assert_eq!(report.violations().len(), 1, "{:?}", report.violations());
}

#[test]
fn streamed_targets_are_superseded_and_the_last_one_is_judged() {
    let mut log = String::from("t=0 M2120 V0.05\n");
    for tick in 0..30 {
        let t = tick as f64 / 30.0;
        log.push_str(&format!(
            "t={t:.4} G0 X{:.2} Y{:.2} Z120 F20000\n",
            200.0 + tick as f64,
            tick as f64
        ));
    }
    let lines = replay::parse_log(&log, std::path::Path::new("stream.gcode")).unwrap();
    let report = replay::replay(
        &lines,
        Twin::default_arm().unwrap(),
        &replay::ReplaySettings::default(),
    );
    assert!(report.timed);
    assert_eq!(report.commands, 31);
    assert_eq!(report.rejected_e22, 0);
    assert!(report.superseded > 0, "{report:?}");
    assert!(report.reach_checked >= 1, "{report:?}");
    assert_eq!(report.reach_violations, 0, "{report:?}");
    // The servos lag the planner while it moves: a critically damped servo trails by 2/ω ≈ 9 ms of motion, about
    // 3 mm at this feedrate (333 mm/s) — measurable, and bounded.
    assert!(
        report.max_tracking_error_mm > 0.5 && report.max_tracking_error_mm < 5.0,
        "{report:?}"
    );
    assert!(report.sim_time_s >= 1.0);
}

#[test]
fn a_tolerance_tighter_than_the_servo_droop_is_reported_as_violations() {
    let lines = replay::parse_log(PLAIN_LOG, std::path::Path::new("plain.gcode")).unwrap();
    let settings = replay::ReplaySettings {
        settle_s: 0.0,
        tolerance_mm: 1e-4,
        ..replay::ReplaySettings::default()
    };
    let report = replay::replay(&lines, Twin::default_arm().unwrap(), &settings);
    assert!(report.reach_violations > 0, "{report:?}");
    assert!(report.max_reach_error_mm > 1e-4);
}

/// `esfp twin replay FILE --json JSON [--strict]`.
fn replay_cli(
    file: &std::path::Path,
    json: &std::path::Path,
    strict: bool,
) -> std::process::Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_esfp"));
    command
        .args(["twin", "replay"])
        .arg(file)
        .arg("--json")
        .arg(json);
    if strict {
        command.arg("--strict");
    }
    command.output().unwrap()
}

#[test]
fn cli_replay_writes_the_report_and_strict_fails_on_a_violation() {
    let folder = tempfile::tempdir().unwrap();
    let good = folder.path().join("good.gcode");
    std::fs::write(&good, "G0 X200 Y0 Z150 F5000\nG0 X240 Y-40 Z90 F5000\n").unwrap();
    let json = folder.path().join("good.json");
    let status = replay_cli(&good, &json, true).status;
    assert!(status.success());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "commands",
        "accepted",
        "rejected_e22",
        "reach_violations",
        "max_reach_error_mm",
        "sim_realtime_factor",
    ] {
        assert!(report.get(key).is_some(), "report lacks {key}: {report}");
    }
    assert_eq!(report["commands"], 2);
    assert_eq!(report["reach_violations"], 0);

    let bad = folder.path().join("bad.gcode");
    std::fs::write(&bad, "G0 X200 Y0 Z150\nG0 X600 Y0 Z0\n").unwrap();
    let output = replay_cli(&bad, &folder.path().join("bad.json"), true);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("E22"), "{stderr}");

    let malformed = folder.path().join("malformed.gcode");
    std::fs::write(&malformed, "t=0 G0 X200\nt=later G0 X210\n").unwrap();
    let output = replay_cli(&malformed, &folder.path().join("malformed.json"), false);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("malformed.gcode:2:") && !stderr.contains("panicked"),
        "{stderr}"
    );

    // A file that holds no firmware command at all is the wrong file, not an empty replay; with --strict a line the
    // firmware does not know fails the check even beside good moves.
    let not_gcode = folder.path().join("notes.gcode");
    std::fs::write(&not_gcode, "HIERARCHY\nROOT Hips\n").unwrap();
    let output = replay_cli(&not_gcode, &folder.path().join("notes.json"), false);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("none of its 2 line(s)"), "{stderr}");

    let mixed = folder.path().join("mixed.gcode");
    std::fs::write(&mixed, "G0 X200 Y0 Z150 F5000\nM9999\n").unwrap();
    let output = replay_cli(&mixed, &folder.path().join("mixed.json"), true);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stdout.contains("1 not firmware commands"), "{stdout}");
    assert!(stderr.contains("does not know as a command"), "{stderr}");
}

#[test]
fn cli_export_mjcf_writes_a_model_stock_mujoco_loads() {
    let folder = tempfile::tempdir().unwrap();
    for (name, extra) in [("arm.xml", None), ("scene.xml", Some("--scene"))] {
        let out = folder.path().join(name);
        let mut command = Command::new(env!("CARGO_BIN_EXE_esfp"));
        command.args(["twin", "export-mjcf"]).arg(&out);
        if let Some(flag) = extra {
            command.arg(flag);
        }
        assert!(command.status().unwrap().success());
        let model = mujoco_rs::prelude::MjModel::from_xml(&out).unwrap();
        assert_eq!(model.ffi().nu, 4, "{name}");
    }
}

#[test]
fn detached_motors_let_the_arm_fall_and_attaching_holds_it_again() {
    let mut emulator = Emulator::new(Twin::default_arm().unwrap(), EmulatorConfig::default());
    let home_mm = emulator.plant().tool_mm();
    emulator.receive_line("#1 M2019");
    emulator.advance(1.0);
    let fallen_mm = emulator.plant().tool_mm();
    assert!(
        (fallen_mm - home_mm).norm() > 20.0,
        "a limp arm should not hold its pose: {home_mm:?} -> {fallen_mm:?}"
    );
    emulator.receive_line("#2 M17");
    emulator.advance(0.5);
    let held_mm = emulator.plant().tool_mm();
    emulator.advance(0.5);
    assert!(
        (emulator.plant().tool_mm() - held_mm).norm() < 0.5,
        "attached again, the arm must hold still"
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]

    /// Whatever a log file holds, reading it gives lines or a located error, never a panic.
    #[test]
    fn any_log_text_parses_or_is_refused_without_panicking(text in "(t=[0-9.e+-]{0,6} ?)?[ -~\t;#]{0,40}(\n(t=[0-9.]{0,4} )?[ -~;]{0,30}){0,6}") {
        match replay::parse_log(&text, std::path::Path::new("fuzz.gcode")) {
            Ok(lines) => proptest::prop_assert!(lines.iter().all(|line| !line.gcode.trim().is_empty())),
            Err(error) => proptest::prop_assert!(error.to_string().starts_with("fuzz.gcode:")),
        }
    }
}

#[test]
fn garbage_lines_replay_without_panicking() {
    let log = "\u{0}\u{1}garbage\nG0 X nan Y inf\n#99999999999 G0 X200\nG2004 P20\nM2120 V-1\nG2202 N9 V1000\n#1 M2000\nG1 X180 Y20 Z140 F-5\n";
    let lines = replay::parse_log(log, std::path::Path::new("garbage.gcode")).unwrap();
    let report = replay::replay(
        &lines,
        Twin::default_arm().unwrap(),
        &replay::ReplaySettings::default(),
    );
    assert_eq!(report.commands, lines.len() as u64);
    assert!(
        report.rejected_e21 + report.unknown_commands > 0,
        "{report:?}"
    );
}
