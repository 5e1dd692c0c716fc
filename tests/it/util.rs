//! Helpers every test module shares: the binary under test and the one rule for a missing input. On a user's
//! clone without `../shared` or the installed models a test skips with a loud message; under
//! `ESFP_REQUIRE_DATA=1` (which `.ci/run` sets: CI always has both) the same skip is a failure naming what is
//! missing, so nothing passes in CI by skipping.
use std::path::Path;
use std::process::Command;

use esfp::estimate::joints_file::{self, JointsFile, JointsMeta};
use esfp::estimate::{EstimatedFrame, PoseEstimate};
use esfp::pipeline::human_from_camera;
use esfp::skeleton::JOINT_COUNT;
use nalgebra::Vector3;

/// The `esfp` binary that this test run built.
pub fn esfp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_esfp"))
}

/// Runs `command`, failing the test with its standard error unless it succeeds.
pub fn succeeds(command: &mut Command) -> std::process::Output {
    let output = command.output().unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// A JSON file (a summary, a report) as a value.
pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The one rule for a missing input, shared with the library's unit tests (the same file, compiled here too).
#[path = "../../src/test_support.rs"]
mod test_support;

/// Says loudly that a test did not run, or fails it when the environment promises everything is there.
pub fn skip(why: &str) {
    test_support::skip(why);
}

/// Fails when an atomic write left its temporary `.partial` file behind in `dir`.
pub fn no_partial_files(dir: &Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        assert!(
            !path.to_string_lossy().ends_with(".partial"),
            "left behind: {}",
            path.display()
        );
    }
}

/// A joint file of `poses` (the body frame, one per frame at `fps`; `None`: no person in that frame), the performer
/// 3 m in front of the camera.
pub fn write_poses(
    path: &Path,
    fps: f64,
    poses: impl IntoIterator<Item = Option<[Vector3<f64>; JOINT_COUNT]>>,
) {
    let camera_from_human = human_from_camera().transpose();
    let frames = poses
        .into_iter()
        .enumerate()
        .map(|(index, pose)| EstimatedFrame {
            index: index as u64,
            time_s: index as f64 / fps,
            pose: pose.map(|body| PoseEstimate {
                joints_in_camera: body.map(|j| camera_from_human * j + Vector3::new(0.0, 0.9, 3.0)),
                visibility: [1.0; JOINT_COUNT],
                joints_in_image_px: None,
                covariance_in_camera_m2: None,
                score: 1.0,
            }),
        })
        .collect();
    joints_file::write(
        path,
        &JointsFile {
            meta: JointsMeta {
                fps: Some(fps),
                source: Some("test".into()),
            },
            frames,
        },
    )
    .unwrap();
}

/// A short joint file of the built-in demo motion ([`write_poses`]); `person: false` keeps its frames but no pose.
pub fn demo_joints(path: &Path, seconds: f64, person: bool) {
    let clip = esfp::motion::procedural::demo_clip();
    let count = (clip.fps * seconds) as usize;
    write_poses(
        path,
        clip.fps,
        clip.frames
            .into_iter()
            .take(count)
            .map(|pose| person.then_some(pose)),
    );
}

/// The run configuration of tests whose synthetic motions move only the right arm, every other joint at the
/// origin: the default smoother, the learned one, rightly finds such a body implausible and holds the arm on
/// nearly every tick, while these tests are about the stream, the twin and the port, not the smoother; they run
/// Savitzky–Golay.
pub fn arm_only_run_config() -> esfp::pipeline::RunConfig {
    esfp::pipeline::RunConfig {
        smoother: "savgol".to_string(),
        ..esfp::pipeline::RunConfig::default()
    }
}
