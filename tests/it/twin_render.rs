//! Offscreen frames of the twin: `esfp twin render` writes PNGs in which the (white) arm is visible and moves.
#![cfg(feature = "render")]

use std::process::Command;

fn light_pixels(image: &image::RgbImage) -> usize {
    image
        .pixels()
        .filter(|pixel| pixel.0.iter().all(|c| *c > 200))
        .count()
}

#[test]
fn render_writes_frames_that_show_the_arm_in_each_pose() {
    let folder = tempfile::tempdir().unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args([
            "twin", "render", "--pose", "home", "--pose", "reach", "--width", "320", "--height",
            "240", "--out",
        ])
        .arg(folder.path())
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let home = image::open(folder.path().join("twin_home.png"))
        .unwrap()
        .to_rgb8();
    let reach = image::open(folder.path().join("twin_reach.png"))
        .unwrap()
        .to_rgb8();
    assert_eq!(home.dimensions(), (320, 240));
    // The arm's links are the only near-white things in the scene: a few hundred pixels at this size.
    for (name, frame) in [("home", &home), ("reach", &reach)] {
        let light = light_pixels(frame);
        assert!(
            light > 300,
            "{name}: only {light} light pixels, is the arm in view?"
        );
    }
    let changed = home
        .pixels()
        .zip(reach.pixels())
        .filter(|(a, b)| a.0.iter().zip(b.0).any(|(x, y)| x.abs_diff(y) > 30))
        .count();
    assert!(
        changed > 1000,
        "home and reach frames differ in only {changed} pixels"
    );
}

#[test]
fn render_refuses_an_unknown_pose_without_panicking() {
    let folder = tempfile::tempdir().unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(["twin", "render", "--pose", "cartwheel", "--out"])
        .arg(folder.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("unknown pose `cartwheel`") && !stderr.contains("panicked"),
        "{stderr}"
    );
}
