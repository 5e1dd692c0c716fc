//! Bad-input matrix, the command line: each row runs the real `esfp` binary and checks the exit code
//! (docs/exit-codes.md), that the message names the problem, that nothing panicked, and that no partial file that
//! looks complete is left behind.
use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

use crate::util::demo_joints;

const INPUT: i32 = 3;
const OUTPUT: i32 = 4;
const DEVICE: i32 = 5;

fn esfp(args: &[&str], dir: &Path) -> (i32, String) {
    let output: Output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    eprintln!("$ esfp {}\n{stderr}", args.join(" "));
    assert!(!stderr.contains("panicked"), "{stderr}");
    (output.status.code().unwrap_or(-1), stderr)
}

/// The error line the binary printed.
fn error_line(stderr: &str) -> &str {
    stderr
        .lines()
        .find(|l| l.starts_with("esfp: error:"))
        .unwrap_or_else(|| panic!("no `esfp: error:` line in {stderr}"))
}

#[test]
fn a_missing_joint_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = esfp(&["run", "--joints", "missing.json"], dir.path());
    assert_eq!(code, INPUT);
    assert!(error_line(&stderr).contains("missing.json"), "{stderr}");
}

#[test]
fn a_malformed_joint_file_is_described_once() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bad.json"), "garbage").unwrap();
    std::fs::write(dir.path().join("not_a_video.mp4"), "garbage").unwrap();
    for args in [
        &["run", "--joints", "bad.json"][..],
        &["eval", "--joints", "bad.json", "--json", "out.json"],
        &["run", "--video", "not_a_video.mp4"],
    ] {
        let (code, stderr) = esfp(args, dir.path());
        assert_eq!(code, INPUT);
        let line = error_line(&stderr);
        let file = args[2];
        // The file, where it went wrong and why, each said once.
        assert_eq!(line.matches(file).count(), 1, "{line}");
        let parts: Vec<&str> = line.split(": ").collect();
        for (i, part) in parts.iter().enumerate() {
            assert!(!parts[i + 1..].contains(part), "`{part}` twice in {line}");
        }
        assert!(!line.contains("at line"), "{line}");
    }
    assert!(!dir.path().join("out.json").exists());
}

#[test]
fn empty_joint_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for (name, wanted) in [
        ("empty.json", "EOF while parsing"),
        ("empty.csv", "no header row"),
    ] {
        std::fs::write(dir.path().join(name), "").unwrap();
        let (code, stderr) = esfp(&["run", "--joints", name], dir.path());
        assert_eq!(code, INPUT, "{name}");
        let line = error_line(&stderr);
        assert!(line.contains(name) && line.contains(wanted), "{line}");
    }
}

#[test]
fn a_file_of_the_wrong_format_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("clip.bvh"), "HIERARCHY\n").unwrap();
    let (code, stderr) = esfp(&["run", "--joints", "clip.bvh"], dir.path());
    assert_eq!(code, INPUT);
    assert!(
        error_line(&stderr).contains("unknown joint-file format"),
        "{stderr}"
    );
    // A picture renamed to .json.
    std::fs::write(
        dir.path().join("photo.json"),
        b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR",
    )
    .unwrap();
    let (code, stderr) = esfp(&["run", "--joints", "photo.json"], dir.path());
    assert_eq!(code, INPUT);
    assert!(
        error_line(&stderr).contains("photo.json: line 1"),
        "{stderr}"
    );
}

#[test]
fn nan_and_inf_in_joint_files_name_the_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("good.csv"), 0.5, true);
    let text = std::fs::read_to_string(dir.path().join("good.csv")).unwrap();
    for (bad, name) in [
        ("NaN", "nan.csv"),
        ("inf", "inf.csv"),
        ("-Infinity", "neginf.csv"),
    ] {
        // Replace the third frame's right-wrist x (a column the retargeter reads).
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let header = lines.iter().position(|l| l.starts_with("index,")).unwrap();
        let column = lines[header]
            .split(',')
            .position(|c| c == "right_wrist_x")
            .unwrap();
        let row = header + 3;
        let mut cells: Vec<String> = lines[row].split(',').map(str::to_string).collect();
        cells[column] = bad.to_string();
        lines[row] = cells.join(",");
        std::fs::write(dir.path().join(name), lines.join("\n") + "\n").unwrap();
        let (code, stderr) = esfp(&["run", "--joints", name], dir.path());
        assert_eq!(code, INPUT, "{name}");
        let line = error_line(&stderr);
        assert!(
            line.contains(&format!("line {}", row + 1)) && line.contains("right_wrist_x"),
            "{line}"
        );
    }
    // JSON has no NaN literal; a file written by hand with one is a syntax error at its place.
    let json = r#"{"format":"esfp-joints","version":1,"frame":"camera","units":"m","joint_names":[],"frames":[{"index":0,"time_s":NaN,"joints":null}]}"#;
    std::fs::write(dir.path().join("nan.json"), json).unwrap();
    let (code, stderr) = esfp(&["run", "--joints", "nan.json"], dir.path());
    assert_eq!(code, INPUT);
    assert!(
        error_line(&stderr).contains("nan.json: line 1, column"),
        "{stderr}"
    );
    // 1e999 overflows a JSON number: refused at its place (or, if a reader took it as infinity, by the finite check).
    demo_joints(&dir.path().join("good.json"), 0.2, true);
    let good = std::fs::read_to_string(dir.path().join("good.json")).unwrap();
    let first = good.find("\"joints\":[[").unwrap() + "\"joints\":[[".len();
    let comma = first + good[first..].find(',').unwrap();
    let inf = format!("{}1e999{}", &good[..first], &good[comma..]);
    std::fs::write(dir.path().join("inf.json"), inf).unwrap();
    let (code, stderr) = esfp(&["run", "--joints", "inf.json"], dir.path());
    assert_eq!(code, INPUT);
    let line = error_line(&stderr);
    assert!(
        line.contains("inf.json")
            && (line.contains("frames[0].joints[0]") || line.contains("out of range")),
        "{line}"
    );
}

#[test]
fn frames_with_no_person_move_nothing_but_home_and_say_so() {
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("nobody.json"), 2.0, false);
    let (code, stderr) = esfp(
        &["run", "--joints", "nobody.json", "--json", "summary.json"],
        dir.path(),
    );
    assert_eq!(code, 3, "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(dir.path().join("summary.json").is_file());
    assert!(stderr.contains("(0 with a pose, 0 dropped)"), "{stderr}");
    assert!(stderr.contains("; 0 commands"), "{stderr}");
    assert!(
        stderr.contains("no person was found in any of the 60 frames"),
        "{stderr}"
    );
    let log = std::fs::read_to_string(dir.path().join("summary.gcode")).unwrap();
    let moves: Vec<&str> = log.lines().filter(|l| l.contains(" G0 ")).collect();
    assert!(
        moves.iter().all(|l| l.contains("G0 X200 Y0 Z150")),
        "moves other than home: {moves:?}"
    );
    crate::util::no_partial_files(dir.path());
}

#[test]
fn a_malformed_configuration_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 0.5, true);
    for (text, key) in [
        (
            "[retarget]\ncommand_rate_hz = \"fast\"\n",
            "command_rate_hz",
        ),
        ("[retarget]\ncomand_rate_hz = 30\n", "comand_rate_hz"),
        (
            "[retarget]\ncommand_rate_hz = 500\n",
            "retarget.command_rate_hz",
        ),
        ("[session.stream]\nmax_in_flight = -1\n", "max_in_flight"),
        ("[retarget\n", "line 1"),
    ] {
        std::fs::write(dir.path().join("bad.toml"), text).unwrap();
        let (code, stderr) = esfp(
            &["run", "--joints", "demo.json", "--config", "bad.toml"],
            dir.path(),
        );
        assert_eq!(code, INPUT, "{text}");
        assert!(
            stderr.contains("bad.toml") && stderr.contains(key),
            "{key}: {stderr}"
        );
    }
}

#[test]
fn a_urdf_with_a_missing_joint_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = std::fs::read_to_string(esfp::twin::model::default_urdf_path()).unwrap();
    let start = urdf.find("<joint name=\"elbow\"").unwrap();
    let end = start + urdf[start..].find("</joint>").unwrap() + "</joint>".len();
    let broken = format!("{}{}", &urdf[..start], &urdf[end..]);
    std::fs::write(dir.path().join("no_elbow.urdf"), broken).unwrap();
    let (code, stderr) = esfp(
        &["twin", "--urdf", "no_elbow.urdf", "export-mjcf", "out.xml"],
        dir.path(),
    );
    assert_eq!(code, INPUT);
    assert!(
        error_line(&stderr).contains("no joint named `elbow`"),
        "{stderr}"
    );
    assert!(!dir.path().join("out.xml").exists());
}

#[test]
fn unwritable_outputs_are_named_and_leave_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 0.5, true);
    // /proc takes no new files, not even for root.
    let (code, stderr) = esfp(
        &[
            "run",
            "--joints",
            "demo.json",
            "--log",
            "/proc/esfp-test/run.gcode",
        ],
        dir.path(),
    );
    assert_eq!(code, OUTPUT);
    assert!(error_line(&stderr).contains("/proc/esfp-test"), "{stderr}");
    let (code, stderr) = esfp(
        &[
            "run",
            "--joints",
            "demo.json",
            "--log",
            "run.gcode",
            "--json",
            "/proc/esfp-summary.json",
        ],
        dir.path(),
    );
    assert_eq!(code, OUTPUT);
    assert!(
        error_line(&stderr).contains("/proc/esfp-summary.json"),
        "{stderr}"
    );
    // The summary's place is checked before the arm moves: no run, so no command log either.
    assert!(!dir.path().join("run.gcode").exists());
    // An evaluation checks every output before it computes: a bad second output leaves no first one behind.
    let (code, stderr) = esfp(
        &[
            "eval",
            "--joints",
            "demo.json",
            "--methods",
            "savgol",
            "--json",
            "eval.json",
            "--markdown",
            "/proc/esfp-eval.md",
        ],
        dir.path(),
    );
    assert_eq!(code, OUTPUT);
    assert!(
        error_line(&stderr).contains("/proc/esfp-eval.md"),
        "{stderr}"
    );
    assert!(!dir.path().join("eval.json").exists());
    let (code, _) = esfp(
        &["run", "--joints", "demo.json", "--log", "run.gcode"],
        dir.path(),
    );
    assert_eq!(code, 0);
    let (code, stderr) = esfp(
        &[
            "twin",
            "replay",
            "run.gcode",
            "--json",
            "/proc/esfp-replay.json",
        ],
        dir.path(),
    );
    assert_eq!(code, OUTPUT);
    assert!(
        error_line(&stderr).contains("/proc/esfp-replay.json"),
        "{stderr}"
    );
    crate::util::no_partial_files(dir.path());
}

#[test]
fn option_values_out_of_range_are_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        &["soak", "--minutes", "0"][..],
        &["soak", "--rate", "0", "--minutes", "0.1"],
        &[
            "twin",
            "replay",
            "x.gcode",
            "--json",
            "x.json",
            "--tolerance-mm",
            "0",
        ],
    ] {
        let (code, stderr) = esfp(args, dir.path());
        assert_eq!(code, 3, "{args:?}: {stderr}");
        assert!(error_line(&stderr).contains("must be a"), "{stderr}");
    }
    // A count of 0 frames would only make an empty run that looks like a result: a usage error.
    for args in [
        &["demo", "--frames", "0"][..],
        &["run", "--joints", "x.json", "--max-frames", "0"],
        &["eval", "--json", "x.json", "--max-frames", "0"],
    ] {
        let (code, stderr) = esfp(args, dir.path());
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains("at least 1"), "{stderr}");
    }
    let (code, stderr) = esfp(
        &[
            "demo",
            "--frames",
            "5",
            "--no-record",
            "--out",
            "/proc/esfp-demo",
        ],
        dir.path(),
    );
    assert_eq!(code, OUTPUT, "{stderr}");
    // Half an hour of soak would otherwise end in a report that cannot be written.
    let (code, stderr) = esfp(&["soak", "--json", "/proc/esfp-soak.json"], dir.path());
    assert_eq!(code, OUTPUT);
    assert!(
        error_line(&stderr).contains("/proc/esfp-soak.json"),
        "{stderr}"
    );
}

#[test]
fn a_missing_serial_port_is_named() {
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 0.5, true);
    let (code, stderr) = esfp(
        &[
            "run",
            "--joints",
            "demo.json",
            "--real",
            "/dev/esfp-no-such-port",
        ],
        dir.path(),
    );
    assert_eq!(code, DEVICE);
    let line = error_line(&stderr);
    assert!(
        line.contains("/dev/esfp-no-such-port") && line.contains("does not exist"),
        "{line}"
    );
    crate::util::no_partial_files(dir.path());
}

#[test]
fn a_busy_serial_port_is_reported_busy() {
    use serialport::SerialPort;
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 0.5, true);
    let (_master, slave) = serialport::TTYPort::pair().unwrap();
    let name = slave.name().unwrap();
    // serialport opens ports exclusively (TIOCEXCL), as another program holding the arm would.
    let _holder = serialport::new(&name, 115_200).open().unwrap();
    let (code, stderr) = esfp(
        &["run", "--joints", "demo.json", "--real", &name],
        dir.path(),
    );
    assert_eq!(code, DEVICE);
    let line = error_line(&stderr);
    assert!(line.contains(&name) && line.contains("busy"), "{line}");
}

/// `esfp run --real` against a pseudo-terminal whose far side never answers (`reply: None`) or answers every read
/// with `reply`: the exit code, standard error, how long the run took and the command log.
fn run_against_an_unknown_device(reply: Option<&'static [u8]>) -> (i32, String, Duration, String) {
    use std::io::{Read, Write};
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 0.5, true);
    let (mut master, slave) = serialport::TTYPort::pair().unwrap();
    let name = serialport::SerialPort::name(&slave).unwrap();
    drop(slave);
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(5)).unwrap();
    let done = std::sync::Arc::new(AtomicBool::new(false));
    let far_done = done.clone();
    // The far side keeps the pty open (a closed one would read as a disconnect, not as silence).
    let far = std::thread::spawn(move || {
        let mut buffer = [0_u8; 256];
        while !far_done.load(Ordering::SeqCst) {
            let got_bytes = master.read(&mut buffer).is_ok_and(|count| count > 0);
            if let (true, Some(reply)) = (got_bytes, reply) {
                let _ = master.write_all(reply);
            }
        }
    });
    let started = std::time::Instant::now();
    let (code, stderr) = esfp(
        &[
            "run",
            "--joints",
            "demo.json",
            "--real",
            &name,
            "--log",
            "run.gcode",
        ],
        dir.path(),
    );
    let elapsed = started.elapsed();
    done.store(true, Ordering::SeqCst);
    far.join().unwrap();
    let log = std::fs::read_to_string(dir.path().join("run.gcode")).unwrap_or_default();
    crate::util::no_partial_files(dir.path());
    (code, stderr, elapsed, log)
}

/// Only the identification query went out: nothing that moves an arm, and no stop for a device never identified.
fn assert_only_the_query_was_sent(log: &str) {
    let sent: Vec<&str> = log.lines().collect();
    assert_eq!(sent.len(), 1, "{log}");
    assert!(sent[0].contains("#1 P2203"), "{log}");
}

#[test]
fn a_silent_serial_device_is_named_within_the_hello_timeout() {
    let (code, stderr, elapsed, log) = run_against_an_unknown_device(None);
    assert_eq!(code, DEVICE, "{stderr}");
    let line = error_line(&stderr);
    assert!(
        line.contains("does not answer like a uArm Swift Pro")
            && line.contains("`P2203`")
            && line.contains("no answer within 3 s")
            && line.contains("check that this is the port of a uArm Swift Pro"),
        "{line}"
    );
    // The motion timeout (20 s) never comes into it: a moment past the 3 s hello timeout, with room for a slow CI.
    assert!(elapsed < Duration::from_secs(15), "took {elapsed:?}");
    assert!(!stderr.contains("G0"), "{stderr}");
    assert_only_the_query_was_sent(&log);
}

#[test]
fn a_device_that_answers_garbage_is_not_taken_for_a_uarm() {
    let (code, stderr, elapsed, log) =
        run_against_an_unknown_device(Some(b"\x00READY> \xff modem at your service\r\n"));
    assert_eq!(code, DEVICE, "{stderr}");
    let line = error_line(&stderr);
    assert!(
        line.contains("does not answer like a uArm Swift Pro")
            && line.contains("no uArm reply")
            && line.contains("READY>")
            && line.contains("check that this is the port of a uArm Swift Pro"),
        "{line}"
    );
    assert!(elapsed < Duration::from_secs(15), "took {elapsed:?}");
    assert_only_the_query_was_sent(&log);
}

#[test]
fn a_port_that_vanishes_mid_run_ends_with_a_clear_message() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 6.0, true);
    let (mut master, slave) = serialport::TTYPort::pair().unwrap();
    let name = serialport::SerialPort::name(&slave).unwrap();
    drop(slave);
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(1)).unwrap();
    // The far side: the emulator in real time, which hangs up after 60 lines (the start-up takes 10).
    let far = std::thread::spawn(move || {
        let mut emulator = esfp::arm::emulator::Emulator::new(
            esfp::arm::emulator::IdealPlant::at_home(),
            esfp::arm::emulator::EmulatorConfig::default(),
        );
        let started = std::time::Instant::now();
        let mut simulated = 0.0;
        let mut partial = Vec::new();
        let mut lines = 0;
        let mut buffer = [0_u8; 256];
        while started.elapsed() < Duration::from_secs(30) {
            let now = started.elapsed().as_secs_f64();
            let mut out = emulator.advance(now - simulated);
            simulated = now;
            if let Ok(count) = master.read(&mut buffer) {
                partial.extend_from_slice(&buffer[..count]);
            }
            while let Some(end) = partial.iter().position(|b| *b == b'\n') {
                let raw: Vec<u8> = partial.drain(..=end).collect();
                out.extend(emulator.receive_line(String::from_utf8_lossy(&raw).trim()));
                lines += 1;
                if lines >= 60 {
                    return lines;
                }
            }
            for reply in out {
                let _ = master.write_all(format!("{reply}\n").as_bytes());
            }
        }
        lines
    });
    let (code, stderr) = esfp(
        &[
            "run",
            "--joints",
            "demo.json",
            "--real",
            &name,
            "--log",
            "run.gcode",
        ],
        dir.path(),
    );
    assert_eq!(far.join().unwrap(), 60, "the far side hung up early");
    assert_eq!(code, DEVICE, "{stderr}");
    // The host notices either at its next write (disconnected) or by the missing answer, whichever comes first.
    let line = error_line(&stderr);
    assert!(
        line.contains(&name) && (line.contains("disconnected") || line.contains("did not answer")),
        "{line}"
    );
    assert!(stderr.contains("stop:"), "no stop report: {stderr}");
    // After the 60 lines the far side took, the host sent at most what the flow control already allowed in flight
    // (2 lines), then only the safe stop: the first missing answer (or the failed write) ends the sending.
    let log = std::fs::read_to_string(dir.path().join("run.gcode")).unwrap();
    let after: Vec<&str> = log.lines().skip(60).collect();
    eprintln!("logged after the hang-up: {after:?}");
    let not_stop = after
        .iter()
        .filter(|l| {
            !(l.contains(" M2000") || l.contains("G0 X200 Y0 Z150 F1000") || l.contains(" G2203"))
        })
        .count();
    assert!(not_stop <= 2, "{after:?}");
    assert!(after.iter().any(|l| l.contains(" M2000")), "{after:?}");
    crate::util::no_partial_files(dir.path());
}

#[test]
fn outputs_never_overwrite_inputs_and_devices_and_links_survive() {
    let dir = tempfile::tempdir().unwrap();
    demo_joints(&dir.path().join("demo.json"), 0.5, true);
    let before = std::fs::read(dir.path().join("demo.json")).unwrap();
    for args in [
        &["run", "--joints", "demo.json", "--json", "demo.json"][..],
        &[
            "run",
            "--joints",
            "demo.json",
            "--json",
            "a.out",
            "--log",
            "./a.out",
        ][..],
        &["smooth", "--joints", "demo.json", "--out", "demo.json"][..],
        &[
            "smooth",
            "--joints",
            "demo.json",
            "--out",
            "s.json",
            "--json",
            "s.json",
        ][..],
        &[
            "eval",
            "--joints",
            "demo.json",
            "--methods",
            "savgol",
            "--json",
            "demo.json",
        ][..],
    ] {
        let (code, stderr) = esfp(args, dir.path());
        assert_eq!(code, 2, "{args:?}");
        assert!(
            error_line(&stderr).contains("give each output its own file"),
            "{stderr}"
        );
    }
    assert_eq!(std::fs::read(dir.path().join("demo.json")).unwrap(), before);

    // A summary sent to a device is written into it (the device stays one); a link keeps pointing at its file,
    // which gets the output; a folder is refused as an output.
    let (code, _) = esfp(
        &[
            "run",
            "--joints",
            "demo.json",
            "--json",
            "/dev/null",
            "--log",
            "link.gcode",
        ],
        dir.path(),
    );
    assert_eq!(code, 0);
    assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
    std::fs::write(dir.path().join("real.json"), b"old").unwrap();
    std::os::unix::fs::symlink("real.json", dir.path().join("link.json")).unwrap();
    let (code, _) = esfp(
        &["smooth", "--joints", "demo.json", "--out", "link.json"],
        dir.path(),
    );
    assert_eq!(code, 0);
    let link = std::fs::symlink_metadata(dir.path().join("link.json")).unwrap();
    assert!(link.file_type().is_symlink());
    assert!(
        std::fs::read_to_string(dir.path().join("real.json"))
            .unwrap()
            .contains("esfp-joints")
    );
    std::fs::create_dir(dir.path().join("folder")).unwrap();
    let (code, stderr) = esfp(
        &["run", "--joints", "demo.json", "--log", "folder"],
        dir.path(),
    );
    assert_eq!(code, OUTPUT);
    assert!(error_line(&stderr).contains("is a folder"), "{stderr}");
}
