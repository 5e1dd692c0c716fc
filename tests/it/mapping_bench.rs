//! The mapping benchmark: every mapping mode on the same inputs (the built-in demo motion and, when the shared
//! data is there, the Bandai Namco `wave-right-hand` clip), one row each with the clipped fraction, the per-axis
//! correlation between the performer's wrist (robot frame) and the twin's tool, the visited share of the reachable
//! volume, the follow error and the amplitude gain (definitions: `retarget::metrics`). Run it with
//! `cargo test --release --test it mapping_bench -- --nocapture`; it prints the rows and checks the default mode's
//! promises (no clipping to speak of, nothing refused, the motion not shrunk below half its size) and prints the
//! keep-up targets it does not meet yet.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use esfp::arm::link::{RecorderSink, Sink};
use esfp::arm::session::{Clock, EndReason, Session, SessionConfig};
use esfp::config::Config;
use esfp::pipeline::{
    HumanFrame, Motion, RunConfig, RunSummary, check_log_with_twin, run_motion, twin_sink,
};
use esfp::retarget::MappingMode;

const CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/mocap/bandai_namco/ds2_normal_subset/dataset-2_wave-right-hand_normal_001.bvh"
);

const MODES: [(MappingMode, &str); 2] = [
    (MappingMode::Workspace, "workspace"),
    (MappingMode::Affine, "affine"),
];

fn demo(mode: MappingMode) -> RunSummary {
    let mut config = Config::default();
    config.retarget.mapping = mode;
    let dir = tempfile::tempdir().unwrap();
    let report = esfp::demo::run_demo(&config, None, &dir.path().join("demo.gcode"), None).unwrap();
    report.run
}

fn wave_clip(mode: MappingMode) -> Option<RunSummary> {
    if !Path::new(CLIP).exists() {
        crate::util::skip(&format!(
            "{CLIP} is missing; the benchmark rows of the wave clip did not run"
        ));
        return None;
    }
    let clip = esfp::motion::load_bvh(Path::new(CLIP)).unwrap();
    // The BVH loader's body frame is the mapping's human frame.
    let motion = Motion {
        fps: clip.fps,
        frames: clip
            .frames
            .iter()
            .map(|joints| {
                Some(HumanFrame {
                    joints_in_human: *joints,
                    covariance_in_human_m2: None,
                })
            })
            .collect(),
    };
    let mut config = RunConfig::default();
    config.retarget.mapping = mode;
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("wave.gcode");
    let recorder = RecorderSink::create(&log_path).unwrap();
    let mut session = Session::new(
        SessionConfig::default(),
        twin_sink().unwrap(),
        vec![Box::new(recorder) as Box<dyn Sink>],
        Clock::simulated(),
    );
    let mut outcome = run_motion(&motion, &config, &mut session, &AtomicBool::new(false));
    drop(session);
    let report = check_log_with_twin(&log_path).unwrap();
    outcome.summary.apply_twin_check(&report);
    assert_eq!(outcome.summary.end, EndReason::Finished);
    Some(outcome.summary)
}

fn row(input: &str, mode: &str, s: &RunSummary) -> String {
    let c = &s.mapping.wrist_tool_correlation;
    let axis = |a: &esfp::retarget::metrics::AxisCorrelation| {
        format!(
            "{:.3}{} ({:.0} cm)",
            a.correlation,
            if a.judged { "" } else { "*" },
            a.wrist_range_m * 100.0
        )
    };
    format!(
        "| {input} | {mode} | {:.1} % | {} | {} | {} | {:.1} % | {:.1} / {:.1} | {:.2} | {} | {} |",
        s.mapping.clipped_fraction * 100.0,
        axis(&c.x),
        axis(&c.y),
        axis(&c.z),
        s.mapping.visited_volume_fraction * 100.0,
        s.follow_error_mm_mean,
        s.follow_error_mm_p95,
        s.mapping.amplitude_gain_mean,
        s.rejected_e22,
        s.reach_violations,
    )
}

/// The default mode's promises on one input: no clipping to speak of, nothing refused, and the motion not shrunk
/// below half its size to keep up.
fn check_workspace(input: &str, s: &RunSummary) {
    assert!(
        s.mapping.clipped_fraction <= 0.02,
        "{input}: clipped {}",
        s.mapping.clipped_fraction
    );
    assert_eq!(s.rejected_e22, 0, "{input}");
    assert_eq!(s.rejected_e26, 0, "{input}");
    assert_eq!(s.reach_violations, 0, "{input}");
    assert!(
        s.mapping.amplitude_gain_mean >= 0.5,
        "{input}: gain {}",
        s.mapping.amplitude_gain_mean
    );
}

/// The keep-up targets (per-axis correlation ≥ 0.9 within 150 ms, follow error ≤ 30 mm mean and 80 mm p95) are
/// not met while the firmware's planner streams the tool at 44 mm/s at most (`arm` module docs: its 12-block
/// look-ahead over 100 segments per second): a person's wrist, even at half size, moves faster than that. They
/// are printed, not asserted, so the table shows where they stand.
fn keep_up_shortfalls(input: &str, s: &RunSummary) -> Vec<String> {
    let mut missed = Vec::new();
    for (name, axis) in s.mapping.wrist_tool_correlation.axes() {
        if axis.judged && axis.correlation < 0.9 {
            missed.push(format!(
                "{input}: axis {name} correlation {:.3}",
                axis.correlation
            ));
        }
    }
    if s.follow_error_mm_mean > 30.0 || s.follow_error_mm_p95 > 80.0 {
        missed.push(format!(
            "{input}: follow error {:.1} / {:.1} mm (mean / p95)",
            s.follow_error_mm_mean, s.follow_error_mm_p95
        ));
    }
    missed
}

#[test]
fn mapping_modes_side_by_side() {
    let mut rows = vec![
        "| input | mapping | clipped | corr x (range) | corr y (range) | corr z (range) | visited volume | follow \
         mean / p95 (mm) | gain mean | E22 | reach violations |"
            .to_string(),
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |".to_string(),
    ];
    let mut checks = Vec::new();
    for (mode, name) in MODES {
        let summary = demo(mode);
        rows.push(row("demo", name, &summary));
        checks.push(("demo", mode, summary));
        if let Some(summary) = wave_clip(mode) {
            rows.push(row("wave-right-hand_normal_001", name, &summary));
            checks.push(("wave-right-hand_normal_001", mode, summary));
        }
    }
    eprintln!(
        "MEASURED mapping benchmark (* = the wrist moves ≤ 5 cm along that axis, not judged):"
    );
    for line in &rows {
        eprintln!("{line}");
    }
    for (input, mode, summary) in &checks {
        if *mode == MappingMode::Workspace {
            for line in keep_up_shortfalls(input, summary) {
                eprintln!("NOT MET (keep-up target): {line}");
            }
            check_workspace(input, summary);
        }
    }
}
