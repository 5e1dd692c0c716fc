//! The measurement of following a clean benchmark clip (Bandai Namco `wave-right-hand`, loaded with the BVH loader,
//! written as a joint file in the camera frame), the default calibration, through `Motion::from_joints_file` →
//! retargeter → the firmware emulator driving the MuJoCo twin. The twin's tool must follow the mapped targets
//! with a mean error ≤ 5 mm; the test prints that error and the share of clipped ticks.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use esfp::arm::link::{RecorderSink, Sink};
use esfp::arm::session::{Clock, EndReason, Session, SessionConfig};
use esfp::estimate::joints_file::{self, JointsFile, JointsMeta};
use esfp::estimate::{EstimatedFrame, PoseEstimate};
use esfp::pipeline::{
    Motion, RunConfig, RunOutcome, check_log_with_twin, human_from_camera, run_motion, twin_sink,
};
use esfp::skeleton::JOINT_COUNT;
use esfp::twin::replay::ReplayReport;
use nalgebra::Vector3;

const CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/mocap/bandai_namco/ds2_normal_subset/dataset-2_wave-right-hand_normal_001.bvh"
);

/// Writes a body-frame clip as a joint file with the performer 3 m in front of the camera, facing it.
fn write_joint_file(path: &Path) -> usize {
    let clip = esfp::motion::load_bvh(Path::new(CLIP)).unwrap();
    let camera_from_human = human_from_camera().transpose();
    let frames = clip
        .frames
        .iter()
        .enumerate()
        .map(|(index, joints_in_body)| EstimatedFrame {
            index: index as u64,
            time_s: index as f64 / clip.fps,
            pose: Some(PoseEstimate {
                joints_in_camera: joints_in_body
                    .map(|j| camera_from_human * j + Vector3::new(0.0, 0.9, 3.0)),
                visibility: [1.0; JOINT_COUNT],
                joints_in_image_px: None,
                covariance_in_camera_m2: None,
                score: 1.0,
            }),
        })
        .collect::<Vec<_>>();
    let count = frames.len();
    joints_file::write(
        path,
        &JointsFile {
            meta: JointsMeta {
                fps: Some(clip.fps),
                source: Some(clip.name.clone()),
            },
            frames,
        },
    )
    .unwrap();
    count
}

/// The clip as a joint file → `Motion::from_joints_file` → `run_motion` with `config` into the twin, its command log
/// checked by the twin's replay (whose reach numbers go into the summary).
fn follow_the_clip(config: &RunConfig) -> (RunOutcome, ReplayReport) {
    let dir = tempfile::tempdir().unwrap();
    let joints_path = dir.path().join("wave.json");
    let count = write_joint_file(&joints_path);
    let motion = Motion::from_joints_file(&joints_path).unwrap();
    assert_eq!(motion.frames.len(), count);

    let log_path = dir.path().join("wave.gcode");
    let recorder = RecorderSink::create(&log_path).unwrap();
    let mut session = Session::new(
        SessionConfig::default(),
        twin_sink().unwrap(),
        vec![Box::new(recorder) as Box<dyn Sink>],
        Clock::simulated(),
    );
    let mut outcome = run_motion(&motion, config, &mut session, &AtomicBool::new(false));
    drop(session);
    let report = check_log_with_twin(&log_path).unwrap();
    outcome.summary.apply_twin_check(&report);
    (outcome, report)
}

#[test]
fn the_twin_follows_a_waving_clip_within_5_mm() {
    if !Path::new(CLIP).exists() {
        crate::util::skip(&format!(
            "{CLIP} is missing; the tracking measurement did not run"
        ));
        return;
    }
    let (outcome, report) = follow_the_clip(&RunConfig::default());
    let summary = &outcome.summary;
    assert_eq!(summary.end, EndReason::Finished, "{summary:?}");
    eprintln!("{}", serde_json::to_string_pretty(summary).unwrap());
    eprintln!(
        "MEASURED wave-right-hand_normal_001: {} frames, {} ticks, {} commands; tracking error mean {:.3} mm, \
         p95 {:.3} mm, max {:.3} mm over {} samples; tool vs reachable mapped wrist mean {:.3} mm, p95 {:.3} mm \
         over {} samples; clipped ticks {:.1}%; E22 {}; twin replay: {} reach violations of {} judged moves, \
         worst {:.3} mm",
        summary.frames,
        summary.ticks,
        summary.commands,
        summary.tracking_error_mm_mean,
        summary.tracking_error_mm_p95,
        summary.tracking_error_mm_max,
        summary.tracking_samples,
        summary.follow_error_mm_mean,
        summary.follow_error_mm_p95,
        summary.follow_samples,
        summary.clipped_share * 100.0,
        summary.rejected_e22,
        report.reach_violations,
        report.reach_checked,
        report.max_reach_error_mm,
    );
    // How the tool follows what the person asked for, once it has first caught up with it (the clip starts with
    // the arm at home and the mapped wrist ~30 cm away).
    let follow: Vec<(f64, f64)> = outcome
        .tracking
        .iter()
        .filter_map(|s| s.follow_error_mm().map(|e| (s.t_s, e)))
        .collect();
    let caught_up = follow.iter().position(|(_, e)| *e < 10.0);
    if let Some(start) = caught_up {
        let after = &follow[start..];
        let mean = after.iter().map(|(_, e)| e).sum::<f64>() / after.len() as f64;
        let within_5 = after.iter().filter(|(_, e)| *e <= 5.0).count();
        eprintln!(
            "MEASURED follow after catching up at t={:.2} s: mean {mean:.2} mm over {} samples, {} within 5 mm",
            after[0].0,
            after.len(),
            within_5
        );
    } else {
        eprintln!("MEASURED follow: the tool never got within 10 mm of the mapped wrist");
    }
    eprintln!(
        "MEASURED twin replay of the log: joint-limit contacts {}",
        report.joint_limit_contacts
    );
    assert!(summary.commands > 50);
    assert_eq!(summary.rejected_e22, 0);
    assert_eq!(report.rejected_e22, 0);
    assert!(summary.tracking_samples > 50);
    assert!(
        summary.tracking_error_mm_mean <= 5.0,
        "mean tracking error {:.3} mm",
        summary.tracking_error_mm_mean
    );
}

/// The same clip with `playback = "fit"`: the motion is slowed down until the speed limit can follow it, so the
/// tool traces the reachable mapped wrist itself, not only the speed-limited targets.
#[test]
fn with_playback_fit_the_tool_traces_the_reachable_mapped_wrist_within_5_mm() {
    if !Path::new(CLIP).exists() {
        crate::util::skip(&format!(
            "{CLIP} is missing; the tracking measurement did not run"
        ));
        return;
    }
    let (outcome, report) = follow_the_clip(&RunConfig {
        playback: esfp::pipeline::Playback::Fit,
        ..RunConfig::default()
    });
    let summary = &outcome.summary;
    assert_eq!(summary.end, EndReason::Finished, "{summary:?}");
    eprintln!(
        "MEASURED wave-right-hand_normal_001 with playback fit (speed {:.3}): {} ticks, {} commands; tool vs \
         reachable mapped wrist mean {:.3} mm, p95 {:.3} mm over {} samples; tool vs sent target mean {:.3} mm; \
         clipped ticks {:.1}%; E22 {}; twin replay: {} reach violations of {} judged moves",
        summary.playback_speed,
        summary.ticks,
        summary.commands,
        summary.follow_error_mm_mean,
        summary.follow_error_mm_p95,
        summary.follow_samples,
        summary.tracking_error_mm_mean,
        summary.clipped_share * 100.0,
        summary.rejected_e22,
        report.reach_violations,
        report.reach_checked,
    );
    assert!(
        summary.playback_speed < 1.0 && summary.playback_speed >= esfp::pipeline::SLOWEST_PLAYBACK
    );
    assert_eq!(summary.rejected_e22, 0);
    assert!(summary.follow_samples > 100);
    // The run's lead-in waits on the first frame until the arm has come from home, so every sample counts.
    let follow: Vec<f64> = outcome
        .tracking
        .iter()
        .filter_map(|s| s.follow_error_mm())
        .collect();
    let worst = follow.iter().copied().fold(0.0, f64::max);
    let within_5 = follow.iter().filter(|e| **e <= 5.0).count();
    eprintln!(
        "MEASURED with playback fit: lead-in {:.2} s; tool vs reachable mapped wrist worst {worst:.3} mm, {within_5} \
         of {} samples within 5 mm",
        summary.lead_in_s,
        follow.len()
    );
    assert!(summary.lead_in_s > 0.0);
    assert!(
        summary.follow_error_mm_mean <= 5.0,
        "tool vs reachable mapped wrist: mean {:.3} mm",
        summary.follow_error_mm_mean
    );
}
