//! `esfp run --video` on a video with nobody in it (an FFmpeg test pattern): no motion beyond going home, and it
//! says so with the input's exit code.

use std::process::Command;

#[test]
fn a_video_without_a_person_only_goes_home() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("pattern.mp4");
    let made = Command::new("ffmpeg")
        .args([
            "-loglevel",
            "error",
            "-y",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=320x240:rate=30",
            "-t",
            "1",
        ])
        .args(["-pix_fmt", "yuv420p"])
        .arg(&video)
        .status();
    if !made.is_ok_and(|s| s.success()) {
        crate::util::skip("the ffmpeg command-line tool is needed to make the test pattern");
        return;
    }
    let json = dir.path().join("run.json");
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .arg("run")
        .arg("--video")
        .arg(&video)
        .arg("--json")
        .arg(&json)
        .arg("--quiet")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    if stderr.contains("scripts/setup") {
        crate::util::skip(&format!("the BlazePose models are not installed: {stderr}"));
        return;
    }
    // Nobody in the whole video is the user's mistake: a non-zero exit naming it, after a run that stayed safe.
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("no person was found"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in esfp::pipeline::SUMMARY_KEYS {
        assert!(summary.get(key).is_some(), "missing {key}");
    }
    assert_eq!(summary["frames"], 30);
    assert_eq!(summary["frames_with_pose"], 0);
    assert_eq!(summary["commands"], 0);
    // The only moves in the command log are the session's own, to home.
    let log = std::fs::read_to_string(json.with_extension("gcode")).unwrap();
    let moves: Vec<&str> = log.lines().filter(|l| l.contains(" G0 ")).collect();
    assert!(!moves.is_empty());
    for line in moves {
        assert!(line.contains("G0 X200 Y0 Z150 "), "{line}");
    }
}
