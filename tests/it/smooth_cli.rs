//! `esfp smooth` as users type it: a noisy joint file in, a smoothed one out (with the learned smoother's covariance,
//! which a run then reads back), gaps kept, clear failures.

use std::path::Path;

use esfp::estimate::joints_file;
use esfp::motion::procedural::demo_clip;
use esfp::noise::Profile;
use esfp::pipeline::{Motion, human_from_camera};
use esfp::skeleton::{Pose, joint};
use esfp::smooth::smooth_clip;

use crate::util::{esfp, read_json, succeeds, write_poses};

/// The frame written without a pose.
const GAP: usize = 45;

/// Three seconds of the demo motion with the estimator's noise, and one frame without a pose; returns the truth.
fn noisy_demo(path: &Path) -> Vec<Pose> {
    let clean: Vec<Pose> = demo_clip().frames.into_iter().take(90).collect();
    let noisy = Profile::Blazepose.corrupt(&clean, 3);
    write_poses(
        path,
        30.0,
        noisy
            .iter()
            .enumerate()
            .map(|(i, p)| (i != GAP).then_some(*p)),
    );
    clean
}

/// Mean joint error of a joint file's posed frames against `truth` (both as `write_poses` places them).
fn mean_error_m(path: &Path, truth: &[Pose]) -> f64 {
    let motion = Motion::from_joints_file(path).unwrap();
    let offset = human_from_camera() * nalgebra::Vector3::new(0.0, 0.9, 3.0);
    let (mut sum, mut count) = (0.0, 0);
    for (frame, truth) in motion.frames.iter().zip(truth) {
        let Some(frame) = frame else { continue };
        for (j, t) in frame.joints_in_human.iter().zip(truth) {
            sum += (j - offset - t).norm();
            count += 1;
        }
    }
    sum / count as f64
}

#[test]
fn hpstm_smooths_a_joint_file_and_its_covariance_reaches_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("noisy.json");
    let truth = noisy_demo(&input);
    let out = dir.path().join("smoothed.json");
    let summary_path = dir.path().join("summary.json");
    succeeds(
        esfp()
            .args(["smooth", "--smoother", "hpstm", "--joints"])
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .arg("--json")
            .arg(&summary_path),
    );
    let summary = read_json(&summary_path);
    assert_eq!(summary["frames"], 90);
    assert_eq!(summary["frames_with_pose"], 89);
    assert_eq!(summary["stretches"], 2);
    assert_eq!(summary["frames_with_covariance"], 89);
    assert_eq!(summary["lookahead_frames"], 31);

    // Frame for frame: the gap stays a gap, index and time are kept.
    let written = joints_file::read(&out).unwrap();
    assert_eq!(written.frames.len(), 90);
    for (k, frame) in written.frames.iter().enumerate() {
        assert_eq!(frame.index, k as u64);
        assert_eq!(frame.pose.is_none(), k == GAP, "frame {k}");
    }
    let (noisy_mm, smoothed_mm) = (
        mean_error_m(&input, &truth) * 1e3,
        mean_error_m(&out, &truth) * 1e3,
    );
    assert!(
        smoothed_mm < 0.8 * noisy_mm,
        "smoothed {smoothed_mm:.1} mm, noisy {noisy_mm:.1} mm"
    );

    // What a run reads back is the smoother's own covariance, in the human frame: the same as smoothing the
    // stretch after the gap in the library (within the file's 10 decimals).
    let motion = Motion::from_joints_file(&input).unwrap();
    let after_gap: Vec<Pose> = motion.frames[GAP + 1..]
        .iter()
        .map(|f| f.as_ref().unwrap().joints_in_human)
        .collect();
    let mut smoother = esfp::smooth::by_name("hpstm", 0).unwrap();
    let expected = smooth_clip(smoother.as_mut(), &after_gap);
    let read_back = Motion::from_joints_file(&out).unwrap();
    for (frame, expected) in read_back.frames[GAP + 1..].iter().zip(&expected) {
        let frame = frame.as_ref().unwrap();
        let covariance = frame.covariance_in_human_m2.as_ref().unwrap();
        let expected_covariance = expected.covariance.as_ref().unwrap();
        for (c, e) in covariance.iter().zip(expected_covariance.iter()) {
            assert!((c - e).abs().max() < 1e-9, "{c} vs {e}");
        }
        for (p, e) in frame.joints_in_human.iter().zip(&expected.pose) {
            assert!((p - e).norm() < 2e-5);
        }
    }
}

/// The smoother's covariance reaches the arm through a smoothed file: following it with no smoother slows and holds
/// the arm on the same ticks as smoothing during the run, here over a second in which the right arm is guessed.
#[test]
fn a_smoothed_file_slows_and_holds_the_arm_where_the_run_would() {
    let dir = tempfile::tempdir().unwrap();
    let clean: Vec<Pose> = demo_clip().frames.into_iter().take(120).collect();
    let mut noisy = Profile::Blazepose.corrupt(&clean, 5);
    let arm = [
        joint::RIGHT_SHOULDER,
        joint::RIGHT_ELBOW,
        joint::RIGHT_WRIST,
        joint::RIGHT_HAND,
    ];
    for (i, pose) in noisy.iter_mut().enumerate().skip(50).take(30) {
        for (depth, &j) in arm.iter().enumerate() {
            // Jumps of 10-20 cm from frame to frame, as an estimator's guesses of a hidden arm.
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            pose[j] +=
                nalgebra::Vector3::new(1.0, -1.0, 0.5) * (sign * 0.05 * (depth as f64 + 1.0));
        }
    }
    let input = dir.path().join("occluded.json");
    write_poses(&input, 30.0, noisy.into_iter().map(Some));
    let smoothed = dir.path().join("smoothed.json");
    succeeds(
        esfp()
            .args(["smooth", "--smoother", "hpstm", "--joints"])
            .arg(&input)
            .arg("--out")
            .arg(&smoothed),
    );
    let run = |joints: &Path, smoother: &str, name: &str| {
        let summary = dir.path().join(format!("{name}.json"));
        succeeds(
            esfp()
                .args(["run", "--smoother", smoother, "--joints"])
                .arg(joints)
                .arg("--json")
                .arg(&summary),
        );
        let summary = read_json(&summary);
        (
            summary["uncertain_slowed"].as_u64().unwrap(),
            summary["uncertain_held"].as_u64().unwrap(),
        )
    };
    let during = run(&input, "hpstm", "during");
    let before = run(&smoothed, "none", "before");
    assert!(
        during.0 + during.1 > 0,
        "the guessed arm never slowed the arm: {during:?}"
    );
    assert_eq!(before, during);
}

#[test]
fn csv_output_warns_that_the_covariance_is_left_out_and_errors_have_their_codes() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("noisy.json");
    noisy_demo(&input);
    let smooth = |extra: &[&str]| esfp().arg("smooth").args(extra).output().unwrap();
    let input_arg = input.to_str().unwrap();
    let csv = dir.path().join("smoothed.csv");
    let output = smooth(&[
        "--joints",
        input_arg,
        "--out",
        csv.to_str().unwrap(),
        "--smoother",
        "hpstm",
    ]);
    assert!(output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("holds no covariance"), "{stderr}");
    assert_eq!(joints_file::read(&csv).unwrap().frames.len(), 90);

    let out = dir.path().join("x.json");
    let out_arg = out.to_str().unwrap();
    let nobody = dir.path().join("nobody.json");
    crate::util::demo_joints(&nobody, 1.0, false);
    let nobody_arg = nobody.to_str().unwrap();
    let bad_out = "/proc/esfp/out.json";
    // (input, output, smoother, exit code, what the message says)
    for (joints, to, smoother, code, says) in [
        (
            input_arg,
            out_arg,
            "bogus",
            3,
            "unknown smoothing method `bogus`",
        ),
        (
            input_arg,
            out_arg,
            "none",
            3,
            "would write the input unchanged",
        ),
        (nobody_arg, out_arg, "savgol", 3, "nothing to smooth"),
        (
            "/nonexistent/in.json",
            out_arg,
            "savgol",
            3,
            "/nonexistent/in.json",
        ),
        (
            input_arg,
            bad_out,
            "savgol",
            4,
            "cannot write /proc/esfp/out.json",
        ),
    ] {
        let args = ["--joints", joints, "--out", to, "--smoother", smoother];
        let output = smooth(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(code), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    assert!(!out.exists());
}

/// A 60 fps file is smoothed on a 30 fps resampling (the smoothers count frames), in `esfp smooth` and in a run:
/// the look-ahead is the same time as at 30 fps, twice the frames.
#[test]
fn a_60_fps_file_is_smoothed_at_30_fps_and_waits_as_long() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("fast.json");
    let clean: Vec<Pose> = demo_clip().frames.into_iter().take(120).collect();
    write_poses(
        &input,
        60.0,
        Profile::Complex.corrupt(&clean, 2).into_iter().map(Some),
    );
    let summary = dir.path().join("smooth.json");
    succeeds(
        esfp()
            .args(["smooth", "--smoother", "savgol", "--joints"])
            .arg(&input)
            .arg("--out")
            .arg(dir.path().join("smoothed.json"))
            .arg("--json")
            .arg(&summary),
    );
    let summary = read_json(&summary);
    assert!(
        summary["smoother"]
            .as_str()
            .unwrap()
            .contains("at 30 fps (resampled from 60"),
        "{summary}"
    );
    // savgol waits 7 frames at 30 fps: 14 at 60.
    assert_eq!(summary["lookahead_frames"], 14);
    let run = dir.path().join("run.json");
    succeeds(
        esfp()
            .args(["run", "--smoother", "savgol", "--joints"])
            .arg(&input)
            .arg("--json")
            .arg(&run),
    );
    let run = read_json(&run);
    assert_eq!(run["lookahead_frames"], 14);
    assert!(
        (run["lookahead_ms"].as_f64().unwrap() - 7.0 / 30.0 * 1e3).abs() < 1e-6,
        "{run}"
    );
}
