//! `esfp emulate` end to end: a serial client on the printed pseudo-terminal gets the firmware's answers, and
//! Ctrl-C (SIGINT) ends the emulator cleanly.
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn read_reply(port: &mut Box<dyn serialport::SerialPort>, deadline: Duration) -> String {
    let start = Instant::now();
    let mut line = Vec::new();
    let mut byte = [0u8; 1];
    while start.elapsed() < deadline {
        match port.read(&mut byte) {
            Ok(1) if byte[0] == b'\n' => return String::from_utf8_lossy(&line).into_owned(),
            Ok(1) => line.push(byte[0]),
            _ => {}
        }
    }
    panic!(
        "no complete reply within {deadline:?}; got {:?}",
        String::from_utf8_lossy(&line)
    );
}

#[test]
fn emulate_serves_a_pty_and_stops_on_sigint() {
    serve_and_interrupt("ideal");
}

#[test]
fn emulate_drives_the_mujoco_twin() {
    serve_and_interrupt("twin");
}

fn serve_and_interrupt(plant: &str) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(["emulate", "--plant", plant])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    let path = first
        .trim()
        .strip_prefix("pty: ")
        .expect("first line names the pty")
        .to_owned();

    let mut port = serialport::new(&path, 115_200)
        .timeout(Duration::from_millis(50))
        .open()
        .unwrap();
    // Marlin_main.cpp `setup()`: a reset board greets first, ending with the power report.
    while read_reply(&mut port, Duration::from_secs(5)) != "@5 V1" {}
    port.write_all(b"#1 P2203\n").unwrap();
    assert_eq!(
        read_reply(&mut port, Duration::from_secs(5)),
        "$1 ok V3.2.0"
    );
    port.write_all(b"#2 G0 X210 Y0 Z150 F6000\n#3 G9999\n")
        .unwrap();
    assert_eq!(read_reply(&mut port, Duration::from_secs(5)), "$2 ok");
    assert_eq!(
        read_reply(&mut port, Duration::from_secs(5)),
        "echo:Unknown command: \"G9999\""
    );
    // The move takes 0.1 s of real time; the twin's servos need a little longer to settle.
    std::thread::sleep(Duration::from_millis(600));
    port.write_all(b"#4 P2200\n").unwrap();
    let angles = read_reply(&mut port, Duration::from_secs(5));
    assert!(angles.starts_with("$4 ok B"), "{angles}");
    let reply = esfp::arm::Reply::parse(&angles);
    let esfp::arm::Reply::Ok { payload, .. } = reply else {
        panic!("{angles}")
    };
    let base = esfp::arm::command::field(&payload, 'B').unwrap();
    assert!((base - 90.0).abs() < 0.5, "{angles}");
    assert_ne!(
        angles, "$4 ok B90.00 L101.04 R7.78",
        "the arm should have left home"
    );
    // Marlin_main.cpp case 0 / `gcode_get_destination` / `routine_valid` / `inverse_kinematics`: E22 and E26 in the
    // G0 form, and a target behind the base accepted and solved at x = 0.01.
    port.write_all(b"#5 G0 X600 Y0 Z150\n").unwrap();
    assert_eq!(
        read_reply(&mut port, Duration::from_secs(5)),
        "$5 ok E22 unreachable"
    );
    port.write_all(b"#6 G0 X0 Y250 Z150 F20000\n").unwrap();
    assert_eq!(read_reply(&mut port, Duration::from_secs(10)), "$6 ok");
    port.write_all(b"#7 G0 X0 Y-250 Z150\n").unwrap();
    assert_eq!(
        read_reply(&mut port, Duration::from_secs(5)),
        "$7 ok E26 unreachable"
    );
    port.write_all(b"#8 G0 X-200 Y0 Z150\n").unwrap();
    assert_eq!(read_reply(&mut port, Duration::from_secs(10)), "$8 ok");
    // G2203 answers once the motion has ended (`stepper.synchronize()`).
    port.write_all(b"#9 G2203\n").unwrap();
    assert_eq!(read_reply(&mut port, Duration::from_secs(20)), "$9 ok");
    std::thread::sleep(Duration::from_millis(500));
    port.write_all(b"#10 P2200\n").unwrap();
    let angles = read_reply(&mut port, Duration::from_secs(5));
    let esfp::arm::Reply::Ok { payload, .. } = esfp::arm::Reply::parse(&angles) else {
        panic!("{angles}")
    };
    let joint = |letter| esfp::arm::command::field(&payload, letter).unwrap();
    // The firmware's own solution: B 90, L 9.95, R 116.19 (the tool near (140, 0, -86)).
    assert!((joint('B') - 90.0).abs() < 1.0, "{angles}");
    assert!((joint('L') - 9.95).abs() < 2.0, "{angles}");
    assert!((joint('R') - 116.19).abs() < 2.0, "{angles}");
    drop(port);

    // SAFETY: sending a signal to our own child process.
    let sent = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(sent, 0);
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "emulator did not stop on SIGINT"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(status.success(), "exit {status:?}, stderr {stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(stderr.contains("1 unknown"), "{stderr}");
}
