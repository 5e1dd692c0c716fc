//! `esfp demo`'s library function on a shortened clip: smoothing helps, and the arm reaches every accepted target.

use esfp::config::Config;
use esfp::demo::run_demo;

#[test]
fn the_demo_smooths_and_the_twin_reaches_its_targets() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("demo.gcode");
    // 6 s: the reach forward and the start of the wave.
    let report = run_demo(&Config::default(), Some(180), &log, None).unwrap();
    assert_eq!(report.frames, 180);
    assert!(
        report.mpjpe_smoothed_mm < 0.7 * report.mpjpe_noisy_mm,
        "noisy {} mm, smoothed {} mm",
        report.mpjpe_noisy_mm,
        report.mpjpe_smoothed_mm
    );
    let run = &report.run;
    assert!(
        run.commands > 50,
        "the arm should move: {} commands",
        run.commands
    );
    assert_eq!(
        run.reach_violations, 0,
        "max error {} mm",
        run.max_reach_error_mm
    );
    assert!(
        run.reach_checked.is_some(),
        "the twin's check of the log ran"
    );
    assert!(log.exists());
    // Same seed, same demo.
    let again = run_demo(
        &Config::default(),
        Some(180),
        &dir.path().join("again.gcode"),
        None,
    )
    .unwrap();
    assert_eq!(again.mpjpe_noisy_mm, report.mpjpe_noisy_mm);
    assert_eq!(again.run.commands, run.commands);
}

#[test]
fn the_whole_demo_sends_nothing_the_firmware_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let report = run_demo(
        &Config::default(),
        None,
        &dir.path().join("demo.gcode"),
        None,
    )
    .unwrap();
    // The end of the clip lowers the arm past the base's dead zone: every step's straight path must avoid it.
    assert_eq!(report.run.rejected_e22, 0);
    assert_eq!(report.run.reach_violations, 0);
    assert!(report.mpjpe_smoothed_mm < 0.7 * report.mpjpe_noisy_mm);
}
