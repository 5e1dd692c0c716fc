//! Bad and unusual inputs to `esfp estimate`: each gives a clear message and a documented exit code, or explicit
//! no-pose frames — never a panic. Also the joint file it writes reads back, and the ROMP backend's loading and
//! decoding path on a tiny synthetic model of the expected signature (scripts/make_romp_stub.py).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const VIDEO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/video/hybrik_taiji.mp4"
);

fn esfp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(args)
        .output()
        .expect("esfp starts")
}

fn text(output: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

fn assert_clean_failure(output: &Output, needle: &str) {
    let all = text(output);
    // 3: an input problem (docs/exit-codes.md).
    assert_eq!(output.status.code(), Some(3), "exit code; output: {all}");
    assert!(!all.contains("panicked"), "{all}");
    assert!(all.contains(needle), "expected {needle:?} in: {all}");
}

fn ffmpeg_available() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn path_str(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn a_file_that_is_not_a_video_is_refused_with_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("notes.mp4");
    std::fs::write(&fake, "this is text, not a video\n".repeat(100)).unwrap();
    let out = dir.path().join("j.json");
    let output = esfp(&[
        "estimate",
        "--video",
        path_str(&fake),
        "--out",
        path_str(&out),
        "--quiet",
    ]);
    assert_clean_failure(&output, "notes.mp4");
    assert!(!out.exists(), "no joint file for an unreadable input");

    let missing = dir.path().join("missing.mp4");
    let output = esfp(&[
        "estimate",
        "--video",
        path_str(&missing),
        "--out",
        path_str(&out),
        "--quiet",
    ]);
    assert_clean_failure(&output, "missing.mp4");
}

#[test]
fn an_empty_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("frames");
    std::fs::create_dir(&empty).unwrap();
    std::fs::write(empty.join("readme.txt"), "no images here").unwrap();
    let out = dir.path().join("j.json");
    let output = esfp(&[
        "estimate",
        "--images",
        path_str(&empty),
        "--out",
        path_str(&out),
        "--quiet",
    ]);
    assert_clean_failure(&output, "no .png/.jpg/.jpeg images");
}

#[test]
fn a_camera_without_camera_support_or_device_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("j.json");
    let output = esfp(&[
        "estimate",
        "--camera",
        "7",
        "--out",
        path_str(&out),
        "--quiet",
    ]);
    // Without the feature: "built without camera support"; with it, no /dev/video7 here: "camera 7: ...".
    let all = text(&output);
    // A missing device is the device's exit code (as for `esfp run`), a build without cameras the input's.
    let expected = if all.contains("/dev/video7") { 5 } else { 3 };
    assert_eq!(output.status.code(), Some(expected), "{all}");
    assert!(all.contains("camera"), "{all}");
    assert!(!all.contains("panicked"), "{all}");
}

#[test]
fn a_truncated_video_yields_the_decodable_frames_and_a_warning() {
    if !Path::new(VIDEO).exists() {
        crate::util::skip(&format!("{VIDEO} is missing"));
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let truncated = dir.path().join("truncated.mp4");
    // The moov atom of this file comes first, so the head holds the index and the first ~60 frames.
    let bytes = std::fs::read(VIDEO).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 7]).unwrap();
    let out = dir.path().join("j.json");
    let summary = dir.path().join("s.json");
    let output = esfp(&[
        "estimate",
        "--video",
        path_str(&truncated),
        "--out",
        path_str(&out),
        "--json",
        path_str(&summary),
        "--quiet",
    ]);
    let all = text(&output);
    assert!(!all.contains("panicked"), "{all}");
    match output.status.code() {
        Some(0) => {
            let summary: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
            let frames = summary["frames"].as_u64().unwrap();
            assert!(frames > 0 && frames < 412, "{summary}");
            assert!(
                all.contains("only") && all.contains("could be decoded"),
                "{all}"
            );
            let file = esfp::estimate::joints_file::read(&out).unwrap();
            assert_eq!(file.frames.len() as u64, frames);
        }
        Some(1) => assert!(all.contains("truncated.mp4"), "{all}"),
        other => panic!("exit {other:?}: {all}"),
    }
}

#[test]
fn a_video_without_a_person_gives_explicit_no_pose_frames() {
    if !ffmpeg_available() {
        crate::util::skip(
            "the ffmpeg command line is not installed (needed to make the test pattern)",
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let pattern = dir.path().join("testsrc.mp4");
    let made = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=320x240:rate=10:duration=1",
            "-pix_fmt",
            "yuv420p",
        ])
        .arg(&pattern)
        .status()
        .unwrap();
    assert!(made.success());
    let out = dir.path().join("j.csv");
    let summary = dir.path().join("s.json");
    let output = esfp(&[
        "estimate",
        "--video",
        path_str(&pattern),
        "--out",
        path_str(&out),
        "--json",
        path_str(&summary),
        "--quiet",
    ]);
    assert_eq!(output.status.code(), Some(3), "{}", text(&output));
    assert!(
        text(&output).contains("no person was found"),
        "{}",
        text(&output)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(summary["frames"], 10, "{summary}");
    assert_eq!(summary["frames_with_pose"], 0, "{summary}");
    // Tracking never starts, so the detector runs on every frame.
    assert_eq!(summary["detector_calls"], 10, "{summary}");
    let file = esfp::estimate::joints_file::read(&out).unwrap();
    assert_eq!(file.frames.len(), 10);
    assert!(file.frames.iter().all(|f| f.pose.is_none()));
    assert!(file.frames.windows(2).all(|w| w[1].time_s > w[0].time_s));
}

#[test]
fn photos_in_a_folder_give_a_pose_in_the_camera_frame() {
    let Ok(photo) = esfp::native::cached_file("a test photo", "images/astronaut.png") else {
        panic!("run scripts/setup: the test photos are missing");
    };
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("photos");
    std::fs::create_dir(&folder).unwrap();
    std::fs::copy(&photo, folder.join("a.png")).unwrap();
    let out = dir.path().join("j.json");
    let output = esfp(&[
        "estimate",
        "--images",
        path_str(&folder),
        "--no-tracking",
        "--out",
        path_str(&out),
        "--quiet",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", text(&output));
    let file = esfp::estimate::joints_file::read(&out).unwrap();
    let pose = file.frames[0]
        .pose
        .as_ref()
        .expect("the astronaut is found");
    use esfp::skeleton::joint;
    let joints = &pose.joints_in_camera;
    // In front of the camera, head above (smaller y than) the pelvis, shoulders a plausible width apart.
    assert!(
        joints[joint::PELVIS].z > 0.3 && joints[joint::PELVIS].z < 10.0,
        "{:?}",
        joints[joint::PELVIS]
    );
    assert!(joints[joint::HEAD].y < joints[joint::PELVIS].y);
    let shoulders = (joints[joint::LEFT_SHOULDER] - joints[joint::RIGHT_SHOULDER]).norm();
    assert!(
        (0.2..0.6).contains(&shoulders),
        "shoulder width {shoulders} m"
    );
    // The lifted joints reproject near their image positions through the default intrinsics (the network's 3-D
    // and 2-D outputs are not exactly consistent, so a few percent of the picture is expected).
    let k = esfp::estimate::lifting::CameraModel::default().intrinsics_for(512, 512);
    let px = pose.joints_in_image_px.unwrap();
    let mut errors: Vec<f64> = (0..24)
        .filter(|&j| pose.visibility[j] > 0.5)
        .map(|j| {
            let projected = k.project(&joints[j]);
            (projected[0] - px[j][0]).hypot(projected[1] - px[j][1])
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    assert!(errors.len() >= 4, "visible joints: {}", errors.len());
    let median = errors[errors.len() / 2];
    assert!(
        median < 20.0,
        "median reprojection error {median} px of a 512 px photo"
    );
}

fn romp_stub() -> Option<PathBuf> {
    let home = esfp::native::shared_cache_dir();
    let python = std::fs::read_dir(&home)
        .ok()?
        .filter_map(Result::ok)
        .map(|e| e.path().join("bin/python"))
        .find(|p| {
            p.exists()
                && p.parent()
                    .and_then(Path::parent)
                    .and_then(Path::file_name)
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("venv-convert-"))
        })?;
    let target = home.join("romp-stub/romp_stub.onnx");
    if !target.exists() {
        std::fs::create_dir_all(target.parent()?).ok()?;
        let partial = target.with_extension("partial.onnx");
        let status = Command::new(python)
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/scripts/make_romp_stub.py"
            ))
            .arg(&partial)
            .status()
            .ok()?;
        if !status.success() {
            return None;
        }
        std::fs::rename(&partial, &target).ok()?;
    }
    Some(target)
}

#[test]
fn romp_backend_loads_and_decodes_a_model_of_the_expected_signature() {
    use esfp::estimate::FrameModel;
    use esfp::estimate::lifting::CameraModel;
    use esfp::estimate::romp::{RompConfig, RompModel};
    use esfp::estimate::source::Frame;
    let Some(stub) = romp_stub() else {
        crate::util::skip(
            "no convert venv with `onnx` (scripts/setup makes it) to build the ROMP stub",
        );
        return;
    };
    let camera = CameraModel::default();
    let mut model = RompModel::open(&stub, RompConfig::default(), camera).unwrap();
    let grey = Frame {
        index: 0,
        time_s: 0.0,
        width: 640,
        height: 480,
        rgb: vec![128; 640 * 480 * 3],
    };
    let pose = model
        .estimate_frame(&grey)
        .unwrap()
        .expect("the stub reports a person on a grey picture");
    // The stub's joints at its peak cell: joint j at (0.01 j, −0.02 j, 0.005 j) m relative to the pelvis.
    let root = pose.joints_in_camera[0];
    for j in 0..24 {
        let relative = pose.joints_in_camera[j] - root;
        let expected = nalgebra::Vector3::new(0.01 * j as f64, -0.02 * j as f64, 0.005 * j as f64);
        assert!(
            (relative - expected).norm() < 1e-5,
            "joint {j}: {relative:?}"
        );
    }
    // Weak-perspective camera (s 0.5, tx 0.1, ty −0.05) on the 512 square over the 640-wide picture:
    // tz ≈ 2·fx/(640·s), tx ≈ 0.1/s, ty ≈ −0.05/s (approximately: the stub's body has depth, and the root is
    // solved in full perspective), and the lifted joints reproject onto the weak-perspective pixels.
    let k = camera.intrinsics_for(640, 480);
    let expected_tz = 2.0 * k.fx / (640.0 * 0.5);
    assert!(
        (root.z - expected_tz).abs() < 0.08 * expected_tz,
        "root {root:?}, expected tz {expected_tz}"
    );
    assert!(
        (root.x - 0.2).abs() < 0.03 && (root.y + 0.1).abs() < 0.03,
        "root {root:?}"
    );
    let px = pose.joints_in_image_px.unwrap();
    for (j, (joint, pixel)) in pose.joints_in_camera.iter().zip(&px).enumerate() {
        let p = k.project(joint);
        assert!(
            (p[0] - pixel[0]).hypot(p[1] - pixel[1]) < 3.0,
            "joint {j}: {p:?} vs {pixel:?}"
        );
    }

    let black = Frame {
        rgb: vec![0; 640 * 480 * 3],
        ..grey
    };
    assert!(
        model.estimate_frame(&black).unwrap().is_none(),
        "black picture: no person"
    );

    // A model without the expected outputs is refused with its name.
    let wrong = esfp::native::model_file("pose_detection.onnx").unwrap();
    let Err(error) = RompModel::open(&wrong, RompConfig::default(), camera) else {
        panic!("the detector is not a ROMP model");
    };
    assert!(
        error.to_string().contains("pose_detection.onnx") && error.to_string().contains("image"),
        "{error}"
    );
}
