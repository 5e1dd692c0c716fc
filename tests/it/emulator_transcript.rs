//! The emulator against transcripts: `> line` is sent, `~ seconds` lets time pass, and the `< line`s that follow
//! are exactly what the firmware must print in response (nothing more). `//` starts a note.
use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::{Kinematics, Plant, Reply};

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
        > #5 M17
        < $5 ok
        > #6 P2200
        < $6 ok B90.00 L101.04 R7.78
        > #7 P2220
        < $7 ok X200.00 Y0.00 Z150.00
        > #8 P2221
        < $8 ok S200.00 R90.00 H150.00
        > #9 M2222 X200 Y0 Z150 P0
        < $9 ok V1
        // out of the lower arm's limit, in the dead zone, behind the base
        > #10 M2222 X90 Y0 Z150 P0
        < $10 ok V0
        > #11 M2222 X130 Y0 Z100
        < $11 ok V0
        > #12 M2222 X-200 Y0 Z150 P0
        < $12 ok V0
        > #13 M2222 S200 R90 H150 P1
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

#[test]
fn moves_take_their_nominal_time_and_report_measured_positions() {
    run(
        &mut emulator(),
        r##"
        // 50 mm at 3000 mm/min: one segment over 1 s, acknowledged when planned
        > #1 G0 X250 Y0 Z150 F3000
        < $1 ok
        > #2 M2200
        < $2 ok V1
        > #3 P2220
        < $3 ok X250.00 Y0.00 Z150.00
        ~ 0.5
        > #4 M2200
        < $4 ok V1
        ~ 0.51
        > #5 M2200
        < $5 ok V0
        > #6 P2200
        < $6 ok B90.00 L80.72 R8.06
        // reports every 0.5 s from the encoders, through the forward kinematics
        > #7 M2120 V0.5
        < $7 ok
        ~ 1.0
        < @3 X250.00 Y0.00 Z150.00 R90.00
        < @3 X250.00 Y0.00 Z150.00 R90.00
        > #8 G2202 N3 V45
        < $8 ok
        ~ 0.5
        < @3 X250.00 Y0.00 Z150.00 R45.00
        > #9 M2120 V0
        < $9 ok
        ~ 2
        // polar, relative and relative polar moves; the feedrate is modal
        > #10 G2201 S200 R90 H150
        < $10 ok
        > #11 G2204 X10 Y0 Z-5
        < $11 ok
        > #12 P2220
        < $12 ok X210.00 Y0.00 Z145.00
        > #13 G2205 S-10 R0 H5
        < $13 ok
        > #14 P2220
        < $14 ok X200.00 Y0.00 Z150.00
        // 1 s + 0.22 s + 0.22 s of motion at the modal 3000 mm/min
        ~ 1.5
        // a base joint move in degrees per minute
        > #15 G2202 N0 V80 F600
        < $15 ok
        ~ 1.1
        > #16 P2200
        < $16 ok B80.00 L101.04 R7.78
        > #17 P2220
        < $17 ok X196.96 Y-34.73 Z150.00
        > #18 G2202 N1 V140
        < $18 E22
        > #19 G2202 N3 V181
        < $19 E22
        // G2203 answers once motion has ended, G2004 after its dwell
        > #20 G0 X200 Y0 Z150 F600
        < $20 ok
        // 34.9 mm (a 10° arc's chord at 200 mm) at 10 mm/s
        > #21 G2203
        ~ 3.4
        ~ 0.1
        < $21 ok
        > #22 G2004 P500
        ~ 0.4
        ~ 0.2
        < $22 ok
        "##,
    );
}

#[test]
fn every_error_code_and_malformed_lines() {
    run(
        &mut emulator(),
        r##"
        // E22: out of reach, behind the base, in the dead zone, and a straight path through the dead zone whose
        // end points are both reachable (one segment at this feedrate, so only the path check can catch it)
        > #1 G0 X600 Y0 Z150
        < $1 E22
        > #2 G0 X-200 Y0 Z150
        < $2 E22
        > #3 G0 X130 Y0 Z100
        < $3 E22
        > #4 G0 X0 Y-250 Z150 F100000
        < $4 ok
        ~ 1
        > #5 G0 X0 Y250 Z150 F100000
        < $5 E22
        > #6 P2220
        < $6 ok X0.00 Y-250.00 Z150.00
        // E21: parameters that are not numbers, a zero feedrate, a joint that does not exist, missing values
        > #7 G0 Xabc
        < $7 E21
        > #8 G0 X200 F0
        < $8 E21
        > #9 G2202 N7 V10
        < $9 E21
        > #10 G2202 N1
        < $10 E21
        > #11 M2120
        < $11 E21
        > #12 G0 X200 Y0 Z150 !!
        < $12 E21
        > #13 M2222 X1 Y2
        < $13 E21
        > #14 M2400 S9
        < $14 E21
        > #15 M2231 V2
        < $15 E21
        > G0 X1x
        < E21
        // unknown commands are echoed without an ok; ids are not part of the echo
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
        // blank lines and comments are ignored; a comment after a command is stripped
        >
        > ; just a comment
        > #18 G0 X200 Y0 Z150 F6000 ; back home
        < $18 ok
        > G0 X200 Y0 Z150
        < ok
        "##,
    );
    let mut quiet = emulator();
    run(&mut quiet, "> #1 G0 X600 Y0 Z150\n< $1 E22\n");
    assert_eq!(quiet.counters().rejected_e22, 1);
}

#[test]
fn a_full_queue_answers_e23_and_quick_stop_clears_it() {
    let mut emulator = emulator();
    run(
        &mut emulator,
        r##"
        // 50 mm at 300 mm/min: 16 segments over 10 s; the planner takes 12, so the ok waits for 4 to finish
        > #1 G0 X250 Y0 Z150 F300
        ~ 2.4
        ~ 0.11
        < $1 ok
        > #2 G0 X250 Y0 Z100 F300
        > #3 P2220
        > #4 P2220
        > #5 P2220
        > #6 P2220
        > #7 P2220
        < $7 E23
        > P2220
        < E23
        "##,
    );
    assert_eq!(emulator.queue_len(), 4);
    assert_eq!(emulator.counters().rejected_e23, 2);
    // The quick stop jumps the queue, stops where the setpoint is, and drops what was waiting.
    let before = emulator.commanded_joints();
    run(
        &mut emulator,
        r##"
        > #8 M2000
        < $8 ok
        > #9 M2200
        < $9 ok V0
        ~ 1
        "##,
    );
    assert_eq!(emulator.commanded_joints(), before);
    assert_eq!(emulator.counters().discarded, 4);
    assert_eq!(emulator.queue_len(), 0);
    let stopped = Kinematics::default().forward(&before);
    assert!(stopped.x > 200.0 && stopped.x < 250.0, "{stopped:?}");
}

#[test]
fn detach_attach_and_modes() {
    run(
        &mut emulator(),
        r##"
        > #1 M2019
        < $1 ok
        > #2 M17
        < $2 ok
        > #3 M2400 S3
        < $3 ok
        > #4 P2400
        < $4 ok V3
        // the same joints, seen through the pen's offsets
        > #5 P2220
        < $5 ok X212.85 Y0.00 Z150.12
        > #6 M2400 S0
        < $6 ok
        > #7 P2220
        < $7 ok X200.00 Y0.00 Z150.00
        > #8 M2122 V1
        < $8 ok
        > #9 G0 X210 Y0 Z150 F600
        < $9 ok
        ~ 1.1
        < @9 V0
        "##,
    );
}

#[test]
fn unreachable_can_be_answered_as_ok_with_payload() {
    let config = EmulatorConfig {
        unreachable_as_ok_payload: true,
        ..EmulatorConfig::default()
    };
    let mut emulator = Emulator::new(IdealPlant::at_home(), config);
    let replies = emulator.receive_line("#3 G0 X600 Y0 Z150");
    assert_eq!(replies, ["$3 ok E22"]);
    assert!(matches!(
        Reply::parse(&replies[0]),
        Reply::Error {
            id: Some(3),
            via_ok: true,
            ..
        }
    ));
}

#[test]
fn moves_are_split_into_firmware_segments_and_logged() {
    let mut emulator = emulator();
    // 100 mm at 1000 mm/min: ⌊100·100/1000⌋ = 10 segments over 6 s.
    assert_eq!(
        emulator.receive_line("#1 G0 X200 Y100 Z150 F1000"),
        ["$1 ok"]
    );
    assert_eq!(emulator.planner_len(), 10);
    let log = emulator.take_move_log();
    assert_eq!(log.len(), 1);
    assert!((log[0].nominal_end_s - 6.0).abs() < 1e-9);
    emulator.advance(3.0);
    assert_eq!(emulator.planner_len(), 5);
    emulator.advance(3.01);
    assert_eq!(emulator.planner_len(), 0);
    let reached = Kinematics::default().forward(&emulator.plant().measured().0);
    assert!((reached - nalgebra::Vector3::new(200.0, 100.0, 150.0)).norm() < 1e-9);
    assert_eq!(emulator.counters().accepted_moves, 1);
}
