//! A run's report from a real run: the retargeter and the MuJoCo twin follow a sweeping arm, the loop hands its
//! ticks to a `RunSeries`, and the report folder gets its table and plots. `ESFP_DOCS_IMAGES=DIR` also copies the
//! tracking plot there (how docs/images/report_tracking.png is made).

use std::path::Path;
use std::sync::atomic::AtomicBool;

use esfp::arm::session::{Clock, Session};
use esfp::pipeline::{HumanFrame, Motion, RunConfig, TickReport, run_motion_observed, twin_sink};
use esfp::record::report::{self, RunSeries};
use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::Vector3;

/// 3 s of a right arm waving sideways and reaching up, human frame, 30 fps.
fn wave() -> Motion {
    let fps = 30.0;
    let frames = (0..90)
        .map(|i| {
            let t = i as f64 / fps;
            let mut body = [Vector3::zeros(); JOINT_COUNT];
            for (j, p) in body.iter_mut().enumerate() {
                *p = Vector3::new(0.0, 0.0, 0.05 * j as f64);
            }
            body[joint::RIGHT_SHOULDER] = Vector3::new(0.0, -0.2, 1.4);
            body[joint::RIGHT_ELBOW] = Vector3::new(0.22, -0.3, 1.33);
            body[joint::RIGHT_WRIST] =
                Vector3::new(0.42, -0.25 + 0.15 * (2.0 * t).sin(), 1.4 + 0.12 * t / 3.0);
            body[joint::RIGHT_HAND] = body[joint::RIGHT_WRIST] + Vector3::new(0.07, 0.0, 0.0);
            Some(HumanFrame {
                joints_in_human: body,
                covariance_in_human_m2: None,
            })
        })
        .collect();
    Motion { fps, frames }
}

fn font_present() -> bool {
    let present = std::env::var_os("ESFP_FONT").is_some()
        || Path::new("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf").is_file();
    if !present {
        crate::util::skip("no DejaVu Sans (apt install fonts-dejavu-core, or scripts/setup)");
    }
    present
}

#[test]
fn a_twin_run_gives_a_report_with_its_plots() {
    if !font_present() {
        return;
    }
    let config = RunConfig::default();
    let twin = twin_sink().unwrap();
    let mut session = Session::new(config.session.clone(), twin, Vec::new(), Clock::simulated());
    let mut series = RunSeries::default();
    let mut collect = |tick: TickReport| series.push(&tick);
    let outcome = run_motion_observed(
        &wave(),
        &config,
        &mut session,
        &AtomicBool::new(false),
        Some(&mut collect),
    );
    assert_eq!(series.ticks.len() as u64, outcome.summary.ticks);
    // Every in-loop tracking sample reaches the series; the run adds one more after its settle time when the last
    // tick moved.
    let (in_series, in_run) = (series.tracking_error_mm.len(), outcome.tracking.len());
    assert!(
        in_run == in_series || in_run == in_series + 1,
        "series {in_series} vs run {in_run} tracking samples"
    );
    for (sample, (t, error)) in outcome.tracking.iter().zip(&series.tracking_error_mm) {
        assert_eq!(sample.t_s, *t);
        assert_eq!(sample.error_mm(), *error);
    }
    assert!(series.ticks.iter().all(|t| t.tool_in_robot_mm.is_some()));

    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("wave.rrd");
    let summary = serde_json::to_value(&outcome.summary).unwrap();
    let path = report::write_run_report(&recording, "twin wave", &summary, &series).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.contains(&format!("| `ticks` | {} |", outcome.summary.ticks)),
        "{text}"
    );
    let folder = report::report_dir(&recording);
    for plot in [report::TRACKING_PLOT, report::ERROR_HISTOGRAM] {
        let image = image::open(folder.join(plot)).unwrap().to_rgb8();
        let inked = image
            .pixels()
            .filter(|p| p.0.iter().any(|c| *c < 200))
            .count();
        assert!(inked > 5_000, "{plot}: {inked} inked pixels");
    }
    if let Some(docs) = std::env::var_os("ESFP_DOCS_IMAGES") {
        let docs = Path::new(&docs);
        std::fs::copy(
            folder.join(report::TRACKING_PLOT),
            docs.join("report_tracking.png"),
        )
        .unwrap();
        std::fs::copy(
            folder.join(report::ERROR_HISTOGRAM),
            docs.join("report_error.png"),
        )
        .unwrap();
    }
}
