//! Recordings read back with rerun's own decoder: a known `esfp run --record` must hold these entity paths,
//! timelines and row counts, and its report folder the plots; the recorder's other inputs (smoothed skeletons with
//! covariance, video) land where `record::paths` says. Needs the `record` feature
//! (`cargo test --test it record_readback`).
#![cfg(feature = "record")]

use std::path::{Path, PathBuf};
use std::process::Command;

use esfp::estimate::joints_file::{self, JointsFile, JointsMeta};
use esfp::estimate::{EstimatedFrame, PoseEstimate};
use esfp::pipeline::human_from_camera;
use esfp::record::inspect::{RecordingContents, read_recording};
use esfp::record::{RecordEvent, Recorder, RecorderSettings, paths, report};
use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::{Matrix3, Vector3};

const FRAMES: u64 = 45;
const FPS: f64 = 30.0;
/// The frame without a pose.
const GAP: u64 = 7;

/// A right arm sweeping sideways and up, performer 3 m in front of the camera, 1.5 s at 30 fps.
fn sweep_pose(t: f64) -> [Vector3<f64>; JOINT_COUNT] {
    let mut body = [Vector3::zeros(); JOINT_COUNT];
    for (j, p) in body.iter_mut().enumerate() {
        // A plausible standing body so the bones draw; the arm below is what the retargeter follows.
        *p = Vector3::new(0.0, 0.1 * ((j % 3) as f64 - 1.0), 0.05 * j as f64);
    }
    body[joint::RIGHT_SHOULDER] = Vector3::new(0.0, -0.2, 1.4);
    body[joint::RIGHT_ELBOW] = Vector3::new(0.22, -0.3, 1.33);
    body[joint::RIGHT_WRIST] = Vector3::new(0.4, -0.25 + 0.12 * (2.0 * t).sin(), 1.45 + 0.08 * t);
    body[joint::RIGHT_HAND] = body[joint::RIGHT_WRIST] + Vector3::new(0.07, 0.0, 0.0);
    body
}

fn write_joints(path: &Path) {
    let camera_from_human = human_from_camera().transpose();
    let frames = (0..FRAMES)
        .map(|i| {
            let t = i as f64 / FPS;
            EstimatedFrame {
                index: i,
                time_s: t,
                pose: (i != GAP).then(|| PoseEstimate {
                    joints_in_camera: sweep_pose(t)
                        .map(|j| camera_from_human * j + Vector3::new(0.0, 0.9, 3.0)),
                    visibility: [1.0; JOINT_COUNT],
                    joints_in_image_px: None,
                    covariance_in_camera_m2: None,
                    score: 1.0,
                }),
            }
        })
        .collect();
    let file = JointsFile {
        meta: JointsMeta {
            fps: Some(FPS),
            source: Some("record test".into()),
        },
        frames,
    };
    joints_file::write(path, &file).unwrap();
}

fn temporal_rows(contents: &RecordingContents, path: &str) -> u64 {
    contents
        .entity(path)
        .unwrap_or_else(|| {
            panic!(
                "{path} is missing; entities: {:?}",
                contents.entities.keys()
            )
        })
        .temporal_rows
}

#[test]
fn a_known_run_has_its_entities_timelines_and_rows() {
    let dir = tempfile::tempdir().unwrap();
    let joints = dir.path().join("sweep.json");
    write_joints(&joints);
    let recording = dir.path().join("out").join("sweep.rrd");
    let summary_path = dir.path().join("summary.json");
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .arg("run")
        .arg("--joints")
        .arg(&joints)
        .arg("--json")
        .arg(&summary_path)
        .arg("--record")
        .arg(&recording)
        // The counts below are for 60 Hz ticks (two per frame) on the estimator's joints as they are.
        .args(["--rate", "60", "--smoother", "none"])
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "esfp run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary_path).unwrap()).unwrap();
    let ticks = summary["ticks"].as_u64().unwrap();
    let tracking_samples = summary["tracking_samples"].as_u64().unwrap();
    // 60 Hz ticks over 1.5 s of frames, after the lead-in ticks on the first frame.
    let lead_in_ticks = (summary["lead_in_s"].as_f64().unwrap() * 60.0).round() as u64;
    assert_eq!(ticks, 90 + lead_in_ticks);

    let contents = read_recording(&recording).unwrap();
    assert!(contents.timelines.contains(paths::TIMELINE_FRAME));
    assert!(contents.timelines.contains(paths::TIMELINE_TIME));
    assert_eq!(
        contents.timelines.len(),
        2,
        "only our timelines: {:?}",
        contents.timelines
    );
    for path in paths::RUN_PATHS {
        let entity = contents
            .entity(path)
            .unwrap_or_else(|| panic!("{path} missing"));
        assert!(entity.temporal_rows > 0, "{path} has no rows");
        assert!(
            entity.timelines.contains(paths::TIMELINE_FRAME)
                && entity.timelines.contains(paths::TIMELINE_TIME),
            "{path} timelines {:?}",
            entity.timelines
        );
    }
    // Per-tick series: one row per tick.
    assert_eq!(temporal_rows(&contents, paths::SERIES_CLIPPED), ticks);
    assert_eq!(temporal_rows(&contents, paths::SERIES_REJECTED_E22), ticks);
    assert_eq!(temporal_rows(&contents, paths::SERIES_LATENCY_TICK), ticks);
    // frames/s needs two ticks to start.
    assert_eq!(temporal_rows(&contents, paths::SERIES_FPS), ticks - 1);
    // The skeleton once per frame with a pose (two ticks share a frame).
    assert_eq!(
        temporal_rows(&contents, paths::HUMAN_RAW_JOINTS),
        FRAMES - 1
    );
    assert_eq!(temporal_rows(&contents, paths::HUMAN_RAW_BONES), FRAMES - 1);
    // Tracking: every in-loop sample of the run's own definition; the run adds one more after the settle.
    let tracked = temporal_rows(&contents, paths::SERIES_TRACKING_ERROR);
    assert!(
        tracked + 1 == tracking_samples || tracked == tracking_samples,
        "{tracked} rows for {tracking_samples} samples"
    );
    // The arm and the tool are drawn on every tick (the twin always has a tool).
    assert_eq!(temporal_rows(&contents, paths::ROBOT_TOOL), ticks);
    assert_eq!(temporal_rows(&contents, paths::ROBOT_ARM_LINKS), ticks);
    // No smoother and no video in this run.
    assert!(contents.entity(paths::HUMAN_SMOOTHED_JOINTS).is_none());
    assert!(contents.entity(paths::VIDEO_IMAGE).is_none());
    // The summary as a static document, the layout as a blueprint.
    assert_eq!(contents.entity(paths::SUMMARY).unwrap().static_rows, 1);
    assert!(contents.has_blueprint);
    assert!(
        contents
            .blueprint_entities
            .iter()
            .any(|e| e.starts_with("/view/")),
        "blueprint entities: {:?}",
        contents.blueprint_entities
    );

    let report_dir = report::report_dir(&recording);
    let text = std::fs::read_to_string(report_dir.join(report::REPORT_FILE)).unwrap();
    assert!(text.contains(&format!("| `ticks` | {ticks} |")), "{text}");
    assert!(text.contains(report::TRACKING_PLOT) && text.contains(report::ERROR_HISTOGRAM));
    for plot in [report::TRACKING_PLOT, report::ERROR_HISTOGRAM] {
        let image = image::open(report_dir.join(plot)).unwrap().to_rgb8();
        assert!(image.width() >= 800 && image.height() >= 400);
        // Not a blank canvas: the curves and the text put plenty of non-white pixels in.
        let inked = image
            .pixels()
            .filter(|p| p.0.iter().any(|c| *c < 200))
            .count();
        assert!(inked > 5_000, "{plot}: {inked} inked pixels");
    }
}

#[test]
fn smoothed_skeletons_covariance_and_video_land_on_their_paths() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("parts.rrd");
    let recorder = Recorder::create(&recording, RecorderSettings::default()).unwrap();
    let covariance =
        Box::new([Matrix3::from_diagonal(&Vector3::new(4e-4, 1e-4, 9e-4)); JOINT_COUNT]);
    for i in 0..5u64 {
        let t = i as f64 / FPS;
        let pose = Box::new(sweep_pose(t));
        recorder.send(RecordEvent::Skeletons {
            frame_index: i,
            t_s: t,
            raw_in_human: Some(pose.clone()),
            smoothed_in_human: Some(pose),
            covariance_in_human_m2: (i % 2 == 0).then(|| covariance.clone()),
        });
        let (width, height) = (640u32, 480u32);
        let rgb = (0..width * height * 3).map(|k| (k % 251) as u8).collect();
        let mut joints_in_image_px = Box::new([[320.0, 240.0]; JOINT_COUNT]);
        joints_in_image_px[joint::RIGHT_WRIST] = [400.0 + i as f64, 200.0];
        recorder.send(RecordEvent::Video {
            frame_index: i,
            t_s: t,
            width,
            height,
            rgb,
            joints_in_image_px: Some(joints_in_image_px),
        });
    }
    let finished = recorder.finish().unwrap();
    assert_eq!(finished.stats.video_frames, 5);
    let contents = read_recording(&recording).unwrap();
    assert_eq!(temporal_rows(&contents, paths::HUMAN_RAW_JOINTS), 5);
    assert_eq!(temporal_rows(&contents, paths::HUMAN_SMOOTHED_JOINTS), 5);
    assert_eq!(temporal_rows(&contents, paths::HUMAN_SMOOTHED_BONES), 5);
    assert_eq!(temporal_rows(&contents, paths::HUMAN_COVARIANCE), 3);
    assert_eq!(temporal_rows(&contents, paths::VIDEO_IMAGE), 5);
    assert_eq!(temporal_rows(&contents, paths::VIDEO_LANDMARKS), 5);
    let image = contents.entity(paths::VIDEO_IMAGE).unwrap();
    assert!(
        image.components.iter().any(|c| c.contains("blob")),
        "{:?}",
        image.components
    );
}

#[test]
fn a_file_that_is_not_a_recording_is_refused_with_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("not.rrd");
    std::fs::write(&path, b"this is not rerun data").unwrap();
    let error = read_recording(&path).unwrap_err().to_string();
    assert!(error.contains("not.rrd"), "{error}");
    let missing = read_recording(&dir.path().join("missing.rrd"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("missing.rrd"), "{missing}");
}

/// The `rerun` CLI of the same version (scripts/setup's optional step) agrees that the file is valid.
#[test]
fn the_rerun_cli_verifies_a_recording() {
    let Some(cli) = rerun_cli() else {
        crate::util::skip(
            "no rerun CLI (run `ESFP_SETUP_RERUN=1 scripts/setup` or set ESFP_RERUN to the executable)",
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("cli.rrd");
    let recorder = Recorder::create(&recording, RecorderSettings::default()).unwrap();
    recorder.send(RecordEvent::Skeletons {
        frame_index: 0,
        t_s: 0.0,
        raw_in_human: Some(Box::new(sweep_pose(0.0))),
        smoothed_in_human: None,
        covariance_in_human_m2: None,
    });
    recorder.finish().unwrap();
    let output = Command::new(&cli)
        .args(["rrd", "verify"])
        .arg(&recording)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "rerun rrd verify: {}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

fn rerun_cli() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ESFP_RERUN") {
        return Some(PathBuf::from(path));
    }
    let linked = Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache/rerun/bin/rerun");
    linked.is_file().then_some(linked)
}
