//! The emulator against transcripts: `> line` is sent, `~ seconds` lets time pass, and the `< line`s that follow
//! are exactly what the firmware must print in response (nothing more). `//` starts a note. Each test names the
//! firmware code (SwiftProForArduino v3.2, `lib/Marlin/`) it mirrors.
use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::{Kinematics, Plant};

fn run(emulator: &mut Emulator<IdealPlant>, script: &str) {
    let mut pending: Vec<String> = Vec::new();
    let mut last_action = String::from("(start)");
    for (number, raw) in script.lines().enumerate() {
        let line = raw.trim();
        let line_number = number + 1;
        if line.is_empty() || line.starts_with("//") {
            continue;
        }
        if let Some(expected) = line.strip_prefix("< ") {
            assert!(
                !pending.is_empty(),
                "script line {line_number}: expected {expected:?} after {last_action:?}, got nothing more"
            );
            let actual = pending.remove(0);
            assert_eq!(
                actual, expected,
                "script line {line_number}: after {last_action:?}"
            );
            continue;
        }
        assert!(
            pending.is_empty(),
            "script line {line_number}: unexpected output after {last_action:?}: {pending:?}"
        );
        if let Some(sent) = line.strip_prefix("> ") {
            pending = emulator.receive_line(sent);
        } else if line == ">" {
            pending = emulator.receive_line("");
        } else if let Some(seconds) = line.strip_prefix("~ ") {
            pending = emulator.advance(seconds.parse().unwrap());
        } else {
            panic!("script line {line_number}: cannot read {line:?}");
        }
        last_action = line.to_owned();
    }
    assert!(
        pending.is_empty(),
        "unexpected output after {last_action:?}: {pending:?}"
    );
}

fn emulator() -> Emulator<IdealPlant> {
    Emulator::new(IdealPlant::at_home(), EmulatorConfig::default())
}

/// uArmSwift.cpp `uarm_gcode_P2201..P2205`, `M2220`/`M2221`/`M2222` (inverse_kinematics, S1 = polar), `M2200`,
/// `P2400`, `P2231`/`P2232`, `M2231`/`M2232`.
#[test]
fn identity_queries_and_kinematics_commands() {
    run(
        &mut emulator(),
        r##"
        > P2201
        < ok VSwiftPro
        > #1 P2202
        < $1 ok V3.3.1
        > #2 P2203
        < $2 ok V3.2.0
        > #3 P2204
        < $3 ok V3.2.0
        > #4 P2205
        < $4 ok VESFP-EMULATOR
        // M17 waits 1 s, then reads the encoders (gcode_M17)
        > #5 M17
        ~ 1.01
        < $5 ok
        > #6 P2200
        < $6 ok B90.00 L101.04 R7.78
        > #7 P2220
        < $7 ok X200.00 Y0.00 Z150.00
        > #8 P2221
        < $8 ok S200.00 R90.00 H150.00
        > #9 M2222 X200 Y0 Z150 S0
        < $9 ok V1
        // out of the lower arm's limit, in the dead zone
        > #10 M2222 X90 Y0 Z150 S0
        < $10 ok V0
        > #11 M2222 X130 Y0 Z100
        < $11 ok V0
        // behind the base: inverse_kinematics tests the dead zone on the true reach, then sets x = 0.01
        > #12 M2222 X-200 Y0 Z150
        < $12 ok V1
        > #13 M2222 X200 Y90 Z150 S1
        < $13 ok V1
        > #14 M2220 X200 Y0 Z150
        < $14 ok B90.00 L101.04 R7.78
        > #15 M2220 X600 Y0 Z150
        < $15 E22
        > #16 M2221 B90 L101.0372900 R7.7778279
        < $16 ok X200.00 Y0.00 Z150.00
        > #17 M2200
        < $17 ok V0
        > #18 P2400
        < $18 ok V0
        > #19 P2231
        < $19 ok V0
        > #20 M2231 V1
        < $20 ok
        > #21 P2231
        < $21 ok V1
        > #22 M2232 V1
        < $22 ok
        > #23 P2232
        < $23 ok V1
        "##,
    );
}

/// Marlin_main.cpp `process_next_command` case 0/1 (`E%d unreachable` with `ok`), `gcode_get_destination` (E22),
/// `routine_valid` (E26), `inverse_kinematics` (x < 0.01 set to 0.01 after the dead-zone test).
#[test]
fn unreachable_moves_answer_ok_with_the_error_and_x_below_zero_is_moved() {
    let mut emulator = emulator();
    run(
        &mut emulator,
        r##"
        > #1 G0 X600 Y0 Z150
        < $1 ok E22 unreachable
        > #2 G0 X130 Y0 Z100
        < $2 ok E22 unreachable
        // both ends reachable, the straight path crosses the base axis
        > #3 G0 X0 Y-250 Z150 F20000
        ~ 3
        < $3 ok
        > #4 G0 X0 Y250 Z150
        < $4 ok E26 unreachable
        > #5 P2220
        < $5 ok X0.00 Y-250.00 Z150.00
        // polar moves answer the plain error (gcode_get_destination_polor)
        > #6 G2201 S600 R90 H150
        < $6 E22
        "##,
    );
    assert_eq!(emulator.counters().rejected_e22, 3);
    assert_eq!(emulator.counters().rejected_e26, 1);
    // From (0, 250) the path to (-200, 0) passes the zone; the firmware accepts it and solves it at x = 0.01.
    let mut emulator = self::emulator();
    run(
        &mut emulator,
        r##"
        > #7 G0 X0 Y250 Z150 F20000
        ~ 4
        < $7 ok
        > #8 G0 X-200 Y0 Z150
        ~ 4
        < $8 ok
        // the last segment swings the base from about 180 to 90 degrees
        ~ 3
        > #9 P2200
        < $9 ok B90.00 L9.95 R116.19
        > #10 P2220
        < $10 ok X-200.00 Y0.00 Z150.00
        "##,
    );
    let tool = Kinematics::default().forward(&emulator.plant().measured().0);
    assert!(
        (tool - nalgebra::Vector3::new(139.7, 0.0, -85.9)).norm() < 1.0,
        "{tool:?}"
    );
}

/// Marlin_main.cpp `gcode_G0_G1` (malformed values are refused here, see the module docs), `gcode_get_destination`
/// (`F` ≤ 0 ignored), `unknown_command_error`, `get_available_commands` (comments, blank lines).
#[test]
fn malformed_and_unknown_lines() {
    run(
        &mut emulator(),
        r##"
        > #7 G0 Xabc
        < $7 E21
        > #8 G0 X200 F0
        < $8 ok
        > #9 G2202 N7 V10
        < $9 E21
        > #10 G2202 N1
        < $10 E21
        > #12 G0 X200 Y0 Z150 !!
        < $12 E21
        > #13 M2222 X1 Y2
        < $13 E21
        > #14 M2400 S9
        < $14 E21
        > G0 X1x
        < E21
        > #16 G9999
        < echo:Unknown command: "G9999"
        > hello
        < echo:Unknown command: "hello"
        > #x G0
        < echo:Unknown command: "#x G0"
        > g0 x200
        < echo:Unknown command: "g0 x200"
        > #17 M
        < echo:Unknown command: "M"
        > G0.5
        < echo:Unknown command: "G0.5"
        >
        > ; just a comment
        > #18 G0 X200 Y0 Z150 F6000 ; back home
        < $18 ok
        "##,
    );
}

/// Marlin_main.cpp `loop` / `get_available_commands` (reads only while fewer than BUFSIZE = 4 commands are queued
/// and none is running), `uarm_gcode_M2000` (`clear_command_queue`, `quickstop_stepper`).
#[test]
fn a_full_queue_stops_reading_and_quick_stop_runs_in_order() {
    let mut emulator = emulator();
    run(
        &mut emulator,
        r##"
        // a long slow move: its ok waits until its last segment is in the planner
        > #1 G0 X250 Y100 Z100 F300
        > #2 P2220
        > #3 M2000
        > #4 P2220
        "##,
    );
    // While the move is being planned the firmware reads nothing: the lines wait in the serial buffer.
    assert_eq!(emulator.queue_len(), 1);
    assert_eq!(emulator.unread_lines(), 3);
    let replies = emulator.receive_line("#5 P2201");
    assert!(replies.is_empty(), "{replies:?}");
    assert_eq!(emulator.unread_lines(), 4);
    assert_eq!(emulator.counters().rejected_e23, 0);
    // Once the move's last segment is planned the four lines are read; the quick stop runs after the query
    // before it and drops the two behind it. By then the arm is within the planner's 12 blocks of the target.
    let mut seen = Vec::new();
    for _ in 0..10_000 {
        seen.extend(emulator.advance(0.01));
        if seen.len() >= 3 {
            break;
        }
    }
    assert_eq!(seen, ["$1 ok", "$2 ok X250.00 Y100.00 Z100.00", "$3 ok"]);
    assert_eq!(emulator.counters().discarded, 2);
    assert!(!emulator.is_moving());
    let stopped = Kinematics::default().forward(&emulator.commanded_joints());
    assert!(
        (stopped - nalgebra::Vector3::new(250.0, 100.0, 100.0)).norm() < 3.0,
        "{stopped:?}"
    );
    assert!(
        emulator.max_queue_wait_s() > 5.0,
        "{}",
        emulator.max_queue_wait_s()
    );
}

/// Marlin_main.cpp `gcode_M17` (`delay(1000)`, `update_current_pos`), case 2019 (`disable_all_steppers` only),
/// uArmSwift.cpp `uarm_gcode_M2400`, `M2203`, `M2122`.
#[test]
fn detach_attach_and_modes() {
    run(
        &mut emulator(),
        r##"
        > #1 M2019
        < $1 ok
        > #2 M2203 N1
        < $2 ok V0
        > #3 M17
        ~ 0.99
        ~ 0.02
        < $3 ok
        > #4 M2400 S3
        < $4 ok
        > #5 P2400
        < $5 ok V3
        // the same joints, seen through the pen's offsets
        > #6 P2220
        < $6 ok X212.85 Y0.00 Z150.12
        > #7 M2400 S0
        < $7 ok
        > #8 P2220
        < $8 ok X200.00 Y0.00 Z150.00
        > #9 M2122 V1
        < $9 ok
        > #10 G0 X210 Y0 Z150 F600
        ~ 2
        < $10 ok
        < @9 V0
        "##,
    );
}

/// The commands an SDK may send that ESFP does not: each gets the firmware's reply shape
/// (Marlin_main.cpp `process_next_command`, uArmSwift.cpp `uarm_gcode_*`).
#[test]
fn other_firmware_commands_answer() {
    run(
        &mut emulator(),
        r##"
        > #1 M2201 N0
        < $1 ok
        > #2 M2202 N3
        < $2 ok
        > #3 M2203 N0
        < $3 ok V1
        > #4 M2210 F1000 T200
        < $4 ok
        > #5 M2211 N0 A100 T1
        < $5 ok V0
        > #6 M2211 N0
        < $6 E21
        > #7 M2212 N0 A100 T1 V3
        < $7 ok
        > #8 M2213 V1
        < $8 ok
        > #9 M2240 N5 V1
        < $9 ok
        > #10 M2241 N5 V1
        < $10 ok
        > #11 M2410 S74
        < $11 ok
        > #12 M2411 S56
        < $12 ok
        > #13 M204 T200
        < $13 ok
        > #14 M205 X5 Z5
        < $14 ok
        > #15 G91
        < $15 ok
        > #16 G90
        < $16 ok
        > #17 G92 X200 Y0 Z150
        < $17 ok
        > #18 P2206 N0
        < $18 ok V90.00
        > #19 P2206 N9
        < $19 E22
        > #20 P2233
        < $20 ok V0
        > #21 P2240 N5
        < $21 ok V0
        > #22 P2241 N5
        < $22 ok V0
        > #23 P2242
        < $23 ok B1024 L1150 R88
        "##,
    );
}

/// Marlin_main.cpp `line_to_destination`: max(1, ⌊100 · d / (F/60)⌋) segments, each a planner block in joint
/// space; planner.cpp: F/60 is degrees per second along the joint path.
#[test]
fn moves_are_split_into_firmware_segments_and_run_in_joint_space() {
    let mut emulator = emulator();
    // 100 mm at 1000: ⌊100 · 100 / (1000/60)⌋ = 600 segments; the planner holds 12, the ok waits.
    assert!(
        emulator
            .receive_line("#1 G0 X200 Y100 Z150 F1000")
            .is_empty()
    );
    assert_eq!(emulator.planner_len(), 12);
    let kinematics = Kinematics::default();
    let from = kinematics.inverse(&Kinematics::HOME_MM).unwrap();
    let to = kinematics
        .inverse(&nalgebra::Vector3::new(200.0, 100.0, 150.0))
        .unwrap();
    let joint_deg = ((to.base_deg - from.base_deg).powi(2)
        + (to.lower_deg - from.lower_deg).powi(2)
        + (to.upper_deg - from.upper_deg).powi(2))
    .sqrt();
    let mut t = 0.0;
    let mut ok_at = None;
    while emulator.is_moving() && t < 60.0 {
        if !emulator.advance(0.01).is_empty() {
            ok_at.get_or_insert(t);
        }
        t += 0.01;
    }
    // At least the joint path at 1000/60 deg/s; the SLOWDOWN of a buffer that drains adds at most a little.
    let nominal_s = joint_deg / (1000.0 / 60.0);
    assert!(
        t > nominal_s && t < nominal_s * 1.3,
        "{t} s vs {nominal_s} s"
    );
    assert!(ok_at.is_some_and(|ok| ok < t));
    let reached = kinematics.forward(&emulator.plant().measured().0);
    assert!((reached - nalgebra::Vector3::new(200.0, 100.0, 150.0)).norm() < 1e-6);
    assert_eq!(emulator.counters().accepted_moves, 1);
}

/// Marlin_main.cpp `setup()` and uArmService.cpp `powerDetect`: the lines after a reset.
#[test]
fn boot_lines_end_with_the_power_report() {
    let lines = Emulator::<IdealPlant>::boot_lines();
    assert_eq!(lines.first().map(String::as_str), Some("start"));
    assert_eq!(lines.last().map(String::as_str), Some("@5 V1"));
}
