//! `esfp run --connect URL` streams the recording to a running rerun server while the run goes: checked headlessly
//! against the rerun CLI's own server (`rerun --port P --save FILE` writes what it receives), from setup's rerun.
//! One test reads the server's file after the run, one while the run is still going.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn rerun_cli() -> Option<PathBuf> {
    let cache = std::env::var_os("ESFP_REPO_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache"));
    let cli = cache.join("rerun/bin/rerun");
    cli.exists().then_some(cli)
}

/// A rerun server saving what it receives into `received`, on a port of its own; killed on drop.
struct Server {
    child: std::process::Child,
    port: u16,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_server(cli: &Path, received: &Path, port_offset: u16) -> Server {
    let port = 19_876 + port_offset + (std::process::id() % 1000) as u16;
    let child = Command::new(cli)
        .args(["--port", &port.to_string(), "--save"])
        .arg(received)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let server = Server { child, port };
    let started = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the rerun server did not start"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    server
}

/// A joint file of the demo motion (no models needed), `repeats` times over.
fn demo_joints(path: &Path, frames: usize, repeats: usize) {
    let clip = esfp::motion::procedural::demo_clip();
    let camera_from_human = esfp::pipeline::human_from_camera().transpose();
    let poses: Vec<_> = clip.frames.iter().take(frames).collect();
    let frames = (0..repeats)
        .flat_map(|_| poses.iter())
        .enumerate()
        .map(|(i, pose)| esfp::estimate::EstimatedFrame {
            index: i as u64,
            time_s: i as f64 / clip.fps,
            pose: Some(esfp::estimate::PoseEstimate {
                joints_in_camera: pose.map(|j| camera_from_human * j),
                visibility: [1.0; esfp::skeleton::JOINT_COUNT],
                joints_in_image_px: None,
                covariance_in_camera_m2: None,
                score: 1.0,
            }),
        })
        .collect();
    esfp::estimate::joints_file::write(
        path,
        &esfp::estimate::joints_file::JointsFile {
            meta: esfp::estimate::joints_file::JointsMeta {
                fps: Some(clip.fps),
                source: Some("test".into()),
            },
            frames,
        },
    )
    .unwrap();
}

fn run_connected(dir: &Path, joints: &Path, port: u16) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_esfp"));
    command
        .args(["run", "--quiet", "--joints"])
        .arg(joints)
        .arg("--log")
        .arg(dir.join("run.gcode"))
        .arg("--connect")
        .arg(format!("rerun+http://127.0.0.1:{port}/proxy"));
    command
}

fn has_human_and_robot(contents: &esfp::record::inspect::RecordingContents) -> bool {
    ["/human/", "/robot/"].iter().all(|entity| {
        contents
            .entities
            .keys()
            .any(|path| path.starts_with(entity))
    })
}

#[test]
fn connect_delivers_the_recordings_entities_to_a_running_server() {
    let Some(cli) = rerun_cli() else {
        crate::util::skip("the rerun CLI is not installed (run scripts/setup)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let server = start_server(&cli, &received, 0);
    let joints = dir.path().join("demo.json");
    demo_joints(&joints, 90, 1);
    let output = run_connected(dir.path(), &joints, server.port)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    // The server writes as it receives; give it a moment after the run's final flush, then stop it.
    std::thread::sleep(Duration::from_secs(2));
    drop(server);
    let contents = esfp::record::inspect::read_recording(&received).unwrap();
    assert!(
        has_human_and_robot(&contents),
        "no /human/ or /robot/ in {:?}",
        contents.entities.keys().collect::<Vec<_>>()
    );
}

#[test]
fn the_server_has_the_entities_while_the_run_is_still_going() {
    let Some(cli) = rerun_cli() else {
        crate::util::skip("the rerun CLI is not installed (run scripts/setup)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let server = start_server(&cli, &received, 1000);
    let joints = dir.path().join("long.json");
    // A long motion, so the run outlasts the first deliveries by far.
    demo_joints(&joints, usize::MAX, 12);
    let mut run = run_connected(dir.path(), &joints, server.port)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let mut seen_while_running = false;
    while run.try_wait().unwrap().is_none() && started.elapsed() < Duration::from_secs(300) {
        if esfp::record::inspect::read_recording_so_far(&received)
            .is_ok_and(|contents| has_human_and_robot(&contents))
        {
            // The run may have finished while the file was read: count it only if it still goes on.
            seen_while_running = run.try_wait().unwrap().is_none();
            if seen_while_running {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let _ = run.kill();
    let output = run.wait_with_output().unwrap();
    assert!(
        seen_while_running,
        "the server held no /human/ and /robot/ entities while the run went (run: {}; {})",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
}
