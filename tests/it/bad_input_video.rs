//! Bad-input matrix, the video side (`esfp estimate`): a missing or empty video, a truncated video (MP4, and
//! Matroska/WebM remuxed or encoded by the ffmpeg command line), frames with no person, two people side by side (one
//! pose per frame; tracking stays on the person it had), an unwritable joint file. Needs the BlazePose models of
//! scripts/setup and ../shared/data/video; skips loudly without them.
use std::path::Path;
use std::process::Command;

use esfp::estimate::source::{Frame, FrameSource, VideoSource};

const VIDEO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/video/hybrik_taiji.mp4"
);

fn ready() -> bool {
    if !Path::new(VIDEO).exists() {
        crate::util::skip(&format!("{VIDEO} is missing"));
        return false;
    }
    if esfp::native::model_file("pose_landmark_full.onnx").is_err() {
        crate::util::skip("the BlazePose models are missing (run scripts/setup)");
        return false;
    }
    true
}

fn estimate(args: &[&str], dir: &Path) -> (i32, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .arg("estimate")
        .args(args)
        .arg("--quiet")
        .current_dir(dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    eprintln!("$ esfp estimate {}\n{stderr}", args.join(" "));
    assert!(!stderr.contains("panicked"), "{stderr}");
    (output.status.code().unwrap_or(-1), stderr)
}

#[test]
fn a_missing_or_empty_video_is_named() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = estimate(&["--video", "missing.mp4", "--out", "j.json"], dir.path());
    assert_eq!(code, 3);
    assert!(stderr.contains("missing.mp4"), "{stderr}");
    std::fs::write(dir.path().join("empty.mp4"), b"").unwrap();
    let (code, stderr) = estimate(&["--video", "empty.mp4", "--out", "j.json"], dir.path());
    assert_eq!(code, 3);
    assert!(stderr.contains("empty.mp4"), "{stderr}");
    assert!(!dir.path().join("j.json").exists());
    crate::util::no_partial_files(dir.path());
}

#[test]
fn a_truncated_video_gives_the_frames_that_decode_or_a_clear_refusal() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(VIDEO).unwrap();
    // The first tenth of the file: a few dozen frames if the index comes first, nothing if it comes last.
    std::fs::write(dir.path().join("cut.mp4"), &bytes[..bytes.len() / 10]).unwrap();
    let (code, stderr) = estimate(&["--video", "cut.mp4", "--out", "cut.json"], dir.path());
    if code == 0 {
        assert!(
            stderr.contains("could be decoded"),
            "no truncation warning: {stderr}"
        );
        let file = esfp::estimate::joints_file::read(dir.path().join("cut.json")).unwrap();
        assert!(!file.frames.is_empty() && file.frames.len() < 412);
    } else {
        assert_eq!(code, 3, "{stderr}");
        assert!(stderr.contains("cut.mp4"), "{stderr}");
        assert!(!dir.path().join("cut.json").exists());
    }
    crate::util::no_partial_files(dir.path());
}

/// Makes `out` with the ffmpeg command line; `false` (after a loud skip) where it is not installed.
fn ffmpeg(args: &[&str], out: &Path) -> bool {
    let made = Command::new("ffmpeg")
        .args(["-v", "error", "-y"])
        .args(args)
        .arg(out)
        .status();
    match made {
        Ok(status) => {
            assert!(status.success(), "ffmpeg could not make {}", out.display());
            true
        }
        Err(error) => {
            crate::util::skip(&format!(
                "the ffmpeg command line is not available ({error}); it makes the Matroska files"
            ));
            false
        }
    }
}

/// Writes the first half of `file`'s bytes next to it as `cut_<name>`: a download that stopped mid-way.
fn cut_in_half(file: &Path) -> std::path::PathBuf {
    let bytes = std::fs::read(file).unwrap();
    let name = file.file_name().unwrap().to_string_lossy();
    let cut = file.with_file_name(format!("cut_{name}"));
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    cut
}

#[test]
fn a_truncated_matroska_video_warns_like_a_truncated_mp4_and_a_complete_one_does_not() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Matroska states no frame count (an MP4 does): the warning must come from the file ending before its
    // declared end. 120 frames of the clip keep the test short; the remux is the clip's own H.264, not re-encoded.
    let mkv = dir.path().join("taiji.mkv");
    if !ffmpeg(
        &["-i", VIDEO, "-map", "0:v", "-c", "copy", "-frames:v", "120"],
        &mkv,
    ) {
        return;
    }
    let (code, stderr) = estimate(&["--video", "taiji.mkv", "--out", "full.json"], dir.path());
    assert_eq!(code, 0, "{stderr}");
    assert!(
        !stderr.contains("could be decoded"),
        "a warning for a complete file: {stderr}"
    );
    let full = esfp::estimate::joints_file::read(dir.path().join("full.json")).unwrap();
    assert_eq!(full.frames.len(), 120);

    cut_in_half(&mkv);
    let (code, stderr) = estimate(
        &["--video", "cut_taiji.mkv", "--out", "cut.json"],
        dir.path(),
    );
    assert_eq!(code, 0, "{stderr}");
    let cut = esfp::estimate::joints_file::read(dir.path().join("cut.json")).unwrap();
    let decoded = cut.frames.len();
    assert!(decoded > 0 && decoded < 120, "{decoded} frames");
    assert!(
        stderr.contains(&format!(
            "cut_taiji.mkv announces 120 frames but only {decoded} could be decoded"
        )),
        "no truncation warning: {stderr}"
    );

    // `esfp run` warns too, through its log.
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args([
            "run",
            "--video",
            "cut_taiji.mkv",
            "--log",
            "run.gcode",
            "--quiet",
        ])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("cut_taiji.mkv: announces 120 frames but only"),
        "no truncation warning from run: {stderr}"
    );

    // WebM is Matroska too; a 3-s test pattern at 10 frames/s has no person, so both runs end with exit code 3,
    // after the warning for the cut one only.
    let webm = dir.path().join("pattern.webm");
    if !ffmpeg(
        &[
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=320x240:rate=10:duration=3",
            "-c:v",
            "libvpx",
            "-b:v",
            "200k",
        ],
        &webm,
    ) {
        return;
    }
    let (code, stderr) = estimate(&["--video", "pattern.webm", "--out", "p.json"], dir.path());
    assert_eq!(code, 3, "{stderr}");
    assert!(stderr.contains("in any of the 30 frames"), "{stderr}");
    assert!(!stderr.contains("could be decoded"), "{stderr}");
    cut_in_half(&webm);
    let (code, stderr) = estimate(
        &["--video", "cut_pattern.webm", "--out", "p.json"],
        dir.path(),
    );
    assert_eq!(code, 3, "{stderr}");
    assert!(
        stderr.contains("cut_pattern.webm announces 30 frames but only"),
        "no truncation warning: {stderr}"
    );
    crate::util::no_partial_files(dir.path());
}

#[test]
fn frames_with_no_person_are_written_as_no_pose() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("blank");
    std::fs::create_dir(&images).unwrap();
    for n in 0..3 {
        image::RgbImage::from_pixel(320, 240, image::Rgb([90, 90, 90]))
            .save(images.join(format!("{n:03}.png")))
            .unwrap();
    }
    let (code, stderr) = estimate(
        &[
            "--images",
            "blank",
            "--out",
            "nobody.json",
            "--json",
            "s.json",
        ],
        dir.path(),
    );
    // The file is written in full, and the run that found nobody says so with the input's exit code.
    assert_eq!(code, 3, "{stderr}");
    assert!(
        stderr.contains("no person was found in any of the 3 frames"),
        "{stderr}"
    );
    let file = esfp::estimate::joints_file::read(dir.path().join("nobody.json")).unwrap();
    assert_eq!(file.frames.len(), 3);
    assert!(file.frames.iter().all(|f| f.pose.is_none()));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("s.json")).unwrap()).unwrap();
    assert_eq!(summary["frames_with_pose"], 0);
}

#[test]
fn a_damaged_image_mid_run_ends_it_with_the_input_exit_code_after_the_safe_stop() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("frames");
    std::fs::create_dir(&images).unwrap();
    image::RgbImage::from_pixel(320, 240, image::Rgb([90, 90, 90]))
        .save(images.join("000.png"))
        .unwrap();
    std::fs::write(images.join("001.png"), "not a picture").unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(["run", "--images", "frames", "--log", "run.gcode", "--quiet"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("001.png") && !stderr.contains("panicked"),
        "{stderr}"
    );
    // The safe stop ran: the log ends with the way home.
    let log = std::fs::read_to_string(dir.path().join("run.gcode")).unwrap();
    assert!(log.contains("M2000"), "{log}");
}

/// Mean x (pixels) of a pose's image joints.
fn mean_x_px(pose: &esfp::estimate::PoseEstimate) -> f64 {
    let joints = pose
        .joints_in_image_px
        .expect("BlazePose gives image joints");
    joints.iter().map(|j| j[0]).sum::<f64>() / joints.len() as f64
}

#[test]
fn two_people_side_by_side_give_one_pose_per_frame_and_tracking_keeps_the_first() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut source = VideoSource::open(VIDEO, 1).unwrap();
    let mut frame = Frame {
        index: 0,
        time_s: 0.0,
        width: 0,
        height: 0,
        rgb: Vec::new(),
    };
    assert!(source.next_frame(&mut frame).unwrap());
    let picture = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone()).unwrap();
    // The performer of the first frame stands within x = 520..800 px: a 640-px-wide cut around them, twice side
    // by side, is a picture of the video's size with two people at the video's scale.
    let (cut_x, half) = (335u32, frame.width / 2);
    let person = image::imageops::crop_imm(&picture, cut_x, 0, half, frame.height).to_image();
    let mut alone = image::RgbImage::new(frame.width, frame.height);
    image::imageops::replace(&mut alone, &person, i64::from(half), 0);
    let mut two = alone.clone();
    image::imageops::replace(&mut two, &person, 0, 0);
    let images = dir.path().join("two");
    std::fs::create_dir(&images).unwrap();
    // Frame 0: the right person alone; frames 1-3: both. Tracking must stay on the right one (a fresh detection
    // of frames 1-3 is free to take either).
    alone.save(images.join("000.png")).unwrap();
    for i in 1..4 {
        two.save(images.join(format!("{i:03}.png"))).unwrap();
    }
    let (code, stderr) = estimate(&["--images", "two", "--out", "tracked.json"], dir.path());
    assert_eq!(code, 0, "{stderr}");
    let tracked = esfp::estimate::joints_file::read(dir.path().join("tracked.json")).unwrap();
    assert_eq!(tracked.frames.len(), 4);
    for (i, frame) in tracked.frames.iter().enumerate() {
        let pose = frame
            .pose
            .as_ref()
            .unwrap_or_else(|| panic!("frame {i}: no pose"));
        let x = mean_x_px(pose);
        eprintln!("tracked frame {i}: one pose, mean joint x {x:.0} px");
        assert!(
            x > f64::from(half),
            "frame {i}: the track jumped to the left person (x {x:.0})"
        );
    }
    // Without tracking every frame is a fresh detection: still exactly one finite pose per frame.
    let (code, stderr) = estimate(
        &["--images", "two", "--out", "fresh.json", "--no-tracking"],
        dir.path(),
    );
    assert_eq!(code, 0, "{stderr}");
    let fresh = esfp::estimate::joints_file::read(dir.path().join("fresh.json")).unwrap();
    for (i, frame) in fresh.frames.iter().enumerate() {
        let pose = frame
            .pose
            .as_ref()
            .unwrap_or_else(|| panic!("frame {i}: no pose without tracking"));
        assert!(
            pose.joints_in_camera
                .iter()
                .all(|j| j.iter().all(|v| v.is_finite()))
        );
        eprintln!(
            "fresh frame {i}: one pose, mean joint x {:.0} px",
            mean_x_px(pose)
        );
    }
}

#[test]
fn an_unwritable_joint_file_is_named_before_decoding() {
    if !ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = estimate(
        &["--video", VIDEO, "--out", "/proc/esfp-test/j.json"],
        dir.path(),
    );
    assert_eq!(code, 4, "{stderr}");
    assert!(stderr.contains("/proc/esfp-test/j.json"), "{stderr}");
}
