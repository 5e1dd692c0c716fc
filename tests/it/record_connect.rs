//! `esfp run --connect URL` streams the recording to a running rerun server while the run goes: checked headlessly
//! against the rerun CLI's own server (`rerun --port P --save FILE` writes what it receives), from setup's rerun.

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

#[test]
fn connect_delivers_the_recordings_entities_to_a_running_server() {
    let Some(cli) = rerun_cli() else {
        crate::util::skip("the rerun CLI is not installed (run scripts/setup)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let port = 19_876 + (std::process::id() % 1000) as u16;
    let mut server = Command::new(&cli)
        .args(["--port", &port.to_string(), "--save"])
        .arg(&received)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the server to listen.
    let started = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the rerun server did not start"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let joints = dir.path().join("demo.json");
    // A joint file of the demo motion (no models needed).
    let clip = esfp::motion::procedural::demo_clip();
    let camera_from_human = esfp::pipeline::human_from_camera().transpose();
    let frames = clip
        .frames
        .iter()
        .take(90)
        .enumerate()
        .map(|(i, pose)| esfp::estimate::EstimatedFrame {
            index: i as u64,
            time_s: i as f64 / clip.fps,
            pose: Some(esfp::estimate::PoseEstimate {
                joints_in_camera: pose.map(|j| camera_from_human * j),
                visibility: [1.0; esfp::skeleton::JOINT_COUNT],
                joints_in_image_px: None,
                score: 1.0,
            }),
        })
        .collect();
    esfp::estimate::joints_file::write(
        &joints,
        &esfp::estimate::joints_file::JointsFile {
            meta: esfp::estimate::joints_file::JointsMeta {
                fps: Some(clip.fps),
                source: Some("test".into()),
            },
            frames,
        },
    )
    .unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(["run", "--joints"])
        .arg(&joints)
        .arg("--log")
        .arg(dir.path().join("run.gcode"))
        .arg("--connect")
        .arg(format!("rerun+http://127.0.0.1:{port}/proxy"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    // The server writes as it receives; give it a moment after the run's final flush, then stop it.
    std::thread::sleep(Duration::from_secs(2));
    let _ = server.kill();
    let _ = server.wait();
    let contents = esfp::record::inspect::read_recording(&received).unwrap();
    for entity in ["/human/", "/robot/"] {
        assert!(
            contents
                .entities
                .keys()
                .any(|path| path.starts_with(entity)),
            "no {entity} in {:?}",
            contents.entities.keys().collect::<Vec<_>>()
        );
    }
}
