//! `esfp run` as users type it: a joint file in, a summary JSON and a command log out, clear failures.

use std::ffi::OsString;
use std::path::Path;

use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::Vector3;

use crate::util::{esfp, read_json};

/// Two seconds of a right arm reaching forward and back, performer 3 m from the camera, one frame without a pose.
fn write_joints(path: &Path) {
    write_joints_for(path, 60);
}

fn write_joints_for(path: &Path, count: u64) {
    let poses = (0..count).map(|i| {
        let t = i as f64 / 30.0;
        let mut body = [Vector3::zeros(); JOINT_COUNT];
        body[joint::RIGHT_SHOULDER] = Vector3::new(0.0, -0.2, 1.4);
        body[joint::RIGHT_ELBOW] = Vector3::new(0.25, -0.25, 1.35);
        body[joint::RIGHT_WRIST] = Vector3::new(0.35 + 0.1 * t.sin(), -0.2, 1.5);
        body[joint::RIGHT_HAND] = body[joint::RIGHT_WRIST] + Vector3::new(0.07, 0.0, 0.0);
        (i != 10).then_some(body)
    });
    crate::util::write_poses(path, 30.0, poses);
}

#[test]
fn run_writes_the_summary_and_a_log_that_twin_replay_reproduces() {
    let dir = tempfile::tempdir().unwrap();
    let joints = dir.path().join("reach.json");
    write_joints(&joints);
    let summary_path = dir.path().join("summary.json");
    // The file moves only the right arm: Savitzky–Golay, as `util::arm_only_run_config` says why.
    let output = esfp()
        .args(["run", "--smoother", "savgol", "--joints"])
        .arg(&joints)
        .arg("--json")
        .arg(&summary_path)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = read_json(&summary_path);
    for key in esfp::pipeline::SUMMARY_KEYS {
        assert!(summary.get(key).is_some(), "summary lacks {key}: {summary}");
    }
    assert_eq!(summary["frames"], 60);
    assert_eq!(summary["frames_with_pose"], 59);
    assert_eq!(summary["rejected_e22"], 0);
    assert!(summary["commands"].as_u64().unwrap() > 10);

    // The log lies next to the summary, and the twin replay of it agrees with the run.
    let log = summary_path.with_extension("gcode");
    assert!(log.exists());
    let replay_path = dir.path().join("replay.json");
    let replay = esfp()
        .args(["twin", "replay"])
        .arg(&log)
        .arg("--json")
        .arg(&replay_path)
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let report = read_json(&replay_path);
    assert_eq!(report["rejected_e22"], summary["rejected_e22"]);
    assert_eq!(report["reach_violations"], summary["reach_violations"]);
    assert_eq!(report["commands"], summary["lines_sent"]);
}

#[test]
fn a_missing_port_or_joint_file_fails_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let joints = dir.path().join("reach.json");
    write_joints(&joints);
    let output = esfp()
        .args(["run", "--joints"])
        .arg(&joints)
        .args(["--real", "/dev/esfp-no-such-port", "--log"])
        .arg(dir.path().join("x.gcode"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    // 5: the arm or its port (docs/exit-codes.md).
    assert_eq!(output.status.code(), Some(5), "{stderr}");
    assert!(stderr.contains("/dev/esfp-no-such-port"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    let output = esfp()
        .args(["run", "--joints"])
        .arg(dir.path().join("missing.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("missing.json"), "{stderr}");

    let output = esfp()
        .args(["run", "--joints"])
        .arg(&joints)
        .args(["--rate", "500"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("command_rate_hz"), "{stderr}");
}

/// `esfp emulate` in the background; the pty path it printed.
struct Emulate {
    child: std::process::Child,
    path: String,
}

impl Emulate {
    fn start() -> Self {
        use std::io::BufRead;
        let mut child = esfp()
            .arg("emulate")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
        let mut first = String::new();
        stdout.read_line(&mut first).unwrap();
        let path = first.trim().strip_prefix("pty: ").unwrap().to_owned();
        Emulate { child, path }
    }
}

impl Drop for Emulate {
    fn drop(&mut self) {
        // SAFETY: sends SIGINT to our own child process by its id.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGINT);
        }
        let _ = self.child.wait();
    }
}

/// A JSON file the run wrote (its `--json` summary, a replay report).
fn gcode_lines(log: &Path) -> Vec<String> {
    std::fs::read_to_string(log)
        .unwrap()
        .lines()
        .map(|l| {
            let content = l.split(';').next().unwrap().trim();
            content.split_once(' ').unwrap().1.to_string()
        })
        .collect()
}

/// The default return home after the stop is slow (1000 mm/min); on the wall clock that only makes tests long.
/// 2000 mm/min is the fastest the safety gate lets a long move home go.
fn quick_config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("quick.toml");
    std::fs::write(&path, "[session]\nreturn_feed_mm_min = 2000.0\n").unwrap();
    path
}

/// What [`offline_then_real`] leaves behind.
struct OfflineAndReal {
    /// Kept alive until the caller has read the summary (it names the pty).
    emulate: Emulate,
    offline_log: std::path::PathBuf,
    offline_summary: serde_json::Value,
    real_log: std::path::PathBuf,
    real_summary: serde_json::Value,
    /// The real run's standard error.
    stderr: String,
}

/// `esfp run INPUT` offline, then the same through `esfp emulate` with `--real` (both with `quick_config`); both
/// must succeed.
fn offline_then_real(dir: &Path, input: &[OsString]) -> OfflineAndReal {
    let config = quick_config(dir);
    let offline_log = dir.join("offline.gcode");
    let offline_summary_path = dir.join("offline.json");
    let offline = esfp()
        .arg("run")
        .args(input)
        .arg("--config")
        .arg(&config)
        .arg("--log")
        .arg(&offline_log)
        .arg("--json")
        .arg(&offline_summary_path)
        .output()
        .unwrap();
    assert!(
        offline.status.success(),
        "{}",
        String::from_utf8_lossy(&offline.stderr)
    );

    let emulate = Emulate::start();
    let real_log = dir.join("real.gcode");
    let real_summary_path = dir.join("real.json");
    let real = esfp()
        .arg("run")
        .args(input)
        .arg("--config")
        .arg(&config)
        .args(["--real", &emulate.path, "--log"])
        .arg(&real_log)
        .arg("--json")
        .arg(&real_summary_path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&real.stderr).into_owned();
    assert!(real.status.success(), "{stderr}");
    OfflineAndReal {
        emulate,
        offline_log,
        offline_summary: read_json(&offline_summary_path),
        real_log,
        real_summary: read_json(&real_summary_path),
        stderr,
    }
}

/// The body of a logged move without its id and feedrate (`G0 X… Y… Z…`), or `None` for other lines.
fn move_target(line: &str) -> Option<&str> {
    let body = line.split_once(' ').map_or(line, |(_, body)| body);
    body.starts_with("G0 ")
        .then(|| body.split(" F").next().unwrap_or(body))
}

/// The real run sent what the offline run sent. On the wall clock the flow control decides with the device's
/// answers as they come: under load an answer can come late enough that a newer target replaces a waiting one
/// (`superseded`; the ids and the next move's F shift from there), or a tick is skipped (the targets differ from
/// there, by design); offline the twin's own clock can make a target wait too. Byte for byte when neither run was
/// held up at all; otherwise the start-up is the same and, without a skipped tick, every target the arm got is, in
/// order, one the offline run sent, except at most as many as the offline run superseded itself.
fn assert_real_sends_what_offline_sends(runs: &OfflineAndReal) {
    let (real_lines, offline_lines) = (gcode_lines(&runs.real_log), gcode_lines(&runs.offline_log));
    let (real, offline) = (&runs.real_summary, &runs.offline_summary);
    let undisturbed = |summary: &serde_json::Value| {
        summary["ticks_skipped"] == 0 && summary["superseded"] == 0 && summary["busy_e23"] == 0
    };
    if undisturbed(real) && undisturbed(offline) {
        assert_eq!(real_lines, offline_lines);
        return;
    }
    eprintln!(
        "NOTE: the flow control held targets back (ticks skipped {}, superseded {} real vs {} offline, busy {} \
         vs {}); comparing the start-up and the order of the targets",
        real["ticks_skipped"],
        real["superseded"],
        offline["superseded"],
        real["busy_e23"],
        offline["busy_e23"]
    );
    let start_up = offline_lines
        .iter()
        .position(|l| l.ends_with("P2220"))
        .unwrap();
    assert_eq!(real_lines[..=start_up], offline_lines[..=start_up]);
    if real["ticks_skipped"] != 0 {
        return;
    }
    let offline_targets: Vec<&str> = offline_lines[start_up + 1..]
        .iter()
        .filter_map(|l| move_target(l))
        .collect();
    let mut next = 0;
    let mut not_offline = Vec::new();
    for target in real_lines[start_up + 1..]
        .iter()
        .filter_map(|l| move_target(l))
    {
        match offline_targets[next..].iter().position(|&t| t == target) {
            Some(at) => next += at + 1,
            None => not_offline.push(target),
        }
    }
    let allowed = offline["superseded"].as_u64().unwrap() + offline["busy_e23"].as_u64().unwrap();
    assert!(
        not_offline.len() as u64 <= allowed,
        "the arm got targets that are not, in order, the offline run's: {not_offline:?}\nreal \
         {real_lines:?}\noffline {offline_lines:?}"
    );
}

#[test]
fn run_real_through_esfp_emulate_sends_what_the_offline_run_sends() {
    let dir = tempfile::tempdir().unwrap();
    let joints = dir.path().join("reach.json");
    write_joints(&joints);
    let input = [OsString::from("--joints"), joints.into_os_string()];
    let runs = offline_then_real(dir.path(), &input);
    let summary = &runs.real_summary;
    assert_eq!(summary["device"], format!("serial {}", runs.emulate.path));
    assert_eq!(summary["rejected_e22"], 0);
    assert_eq!(summary["twin_rejected_e22"], 0);
    assert_eq!(summary["timed_out"], 0);
    assert_real_sends_what_offline_sends(&runs);
}

#[test]
fn ctrl_c_during_a_real_run_stops_the_arm_and_returns_home() {
    let dir = tempfile::tempdir().unwrap();
    let joints = dir.path().join("long.json");
    write_joints_for(&joints, 600);
    let emulate = Emulate::start();
    let log = dir.path().join("cut.gcode");
    let summary_path = dir.path().join("cut.json");
    let child = esfp()
        .args(["run", "--smoother", "savgol", "--joints"])
        .arg(&joints)
        .arg("--config")
        .arg(quick_config(dir.path()))
        .args(["--real", &emulate.path, "--log"])
        .arg(&log)
        .arg("--json")
        .arg(&summary_path)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    // SAFETY: sends SIGINT to our own child process by its id.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(stderr.contains("quick stop sent"), "{stderr}");
    assert!(stderr.contains("returned home yes"), "{stderr}");
    let summary = read_json(&summary_path);
    assert_eq!(summary["end"], "interrupted");
    let lines = gcode_lines(&log);
    let stop = lines.iter().position(|l| l.ends_with("M2000")).unwrap();
    // Streaming had begun, and after the quick stop only the slow way home (and the wait for it) follows.
    assert!(stop > 20, "{lines:?}");
    let after: Vec<&String> = lines[stop + 1..].iter().collect();
    assert_eq!(after.len(), 2, "{after:?}");
    assert!(after[0].contains("G0 X200 Y0 Z150"), "{after:?}");
    assert!(after[1].ends_with("G2203"), "{after:?}");
}

/// The test photos of scripts/setup, or `None` (skipped loudly) without them or the BlazePose models.
fn test_photos() -> Option<std::path::PathBuf> {
    let photos = Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache/images");
    if !photos.join("astronaut.png").exists()
        || esfp::native::model_file("pose_landmark_full.onnx").is_err()
    {
        crate::util::skip(
            "the test photos or the BlazePose models are missing (run scripts/setup)",
        );
        return None;
    }
    Some(photos)
}

#[test]
fn run_real_from_images_streams_and_sends_what_the_offline_run_sends() {
    let Some(photos) = test_photos() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let input = [
        OsString::from("--quiet"),
        OsString::from("--images"),
        photos.into_os_string(),
    ];
    let runs = offline_then_real(dir.path(), &input);
    // Streamed on the wall clock (not estimated first), the twin mirroring the port.
    assert!(
        runs.stderr.contains("streaming to the arm on"),
        "{}",
        runs.stderr
    );
    let summary = &runs.real_summary;
    assert_eq!(summary["device"], format!("serial {}", runs.emulate.path));
    assert_eq!(summary["frames_with_pose"], 2);
    assert_eq!(summary["rejected_e22"], 0);
    assert_eq!(summary["stop"]["returned_home"], true);
    let real_lines = gcode_lines(&runs.real_log);
    assert!(
        real_lines.iter().any(|l| l.contains("G0")),
        "{real_lines:?}"
    );
    assert_real_sends_what_offline_sends(&runs);
}

#[test]
fn a_missing_camera_fails_fast_naming_the_device_and_sends_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("camera.gcode");
    let started = std::time::Instant::now();
    let output = esfp()
        .args([
            "run",
            "--camera",
            "7",
            "--real",
            "/dev/esfp-no-such-port",
            "--log",
        ])
        .arg(&log)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    if stderr.contains("scripts/setup") {
        crate::util::skip(&format!("the BlazePose models are not installed: {stderr}"));
        return;
    }
    assert!(!output.status.success(), "{stderr}");
    assert!(stderr.contains("camera 7"), "{stderr}");
    assert!(stderr.contains("nothing was sent"), "{stderr}");
    // Before the port, the twin or the log were opened.
    assert!(!log.exists());
    assert!(started.elapsed() < std::time::Duration::from_secs(30));
}
