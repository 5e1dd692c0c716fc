//! `esfp demo`: the built-in motion, corrupted like a monocular estimate, smoothed and followed by the arm in the
//! twin; writes the command log and a JSON summary under `recordings/` and prints a short summary.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use esfp::arm::session::EndReason;
use esfp::config::Config;
use esfp::demo::run_demo;
use esfp::record::{Recorder, RecorderSettings, SkeletonSource};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// A configuration file (see `esfp config default`); every key optional.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Output folder (default: the configuration's record.dir, `recordings`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Only the first N frames of the motion.
    #[arg(long, value_name = "N")]
    pub frames: Option<usize>,
    /// No rerun recording (by default `demo.rrd` and its report folder are written next to the log).
    #[arg(long)]
    pub no_record: bool,
}

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let config = Config::load(args.config.as_deref())?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| config.record.dir.clone());
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let log_path = dir.join("demo.gcode");
    let json_path = dir.join("demo.json");
    let recorder = if args.no_record {
        None
    } else {
        let settings = RecorderSettings {
            tick_skeleton: SkeletonSource::Smoothed,
            name: "esfp demo".to_string(),
            ..RecorderSettings::default()
        };
        Some(Recorder::create(&dir.join("demo.rrd"), settings)?)
    };
    let report = run_demo(&config, args.frames, &log_path, recorder.as_ref())?;
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(&json_path, format!("{text}\n"))
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let recording = match recorder {
        Some(recorder) => {
            let path = recorder.path().to_path_buf();
            let (_, report_path) = esfp::record::finish_run(
                recorder,
                "esfp demo",
                &serde_json::to_value(&report.run)?,
            )?;
            report_path.map(|report_path| (path, report_path))
        }
        None => None,
    };
    let run = &report.run;
    println!(
        "esfp demo: {} ({} frames at 30 fps)",
        report.clip, report.frames
    );
    println!(
        "  noise `{}` (seed {}): MPJPE noisy {:.1} mm -> smoothed ({}) {:.1} mm",
        report.noise_profile,
        report.seed,
        report.mpjpe_noisy_mm,
        report.smoother,
        report.mpjpe_smoothed_mm
    );
    println!(
        "  arm: {} commands, {} clipped ticks ({:.1}%), {} rejected (E22), {} reach violations (max {:.2} mm over {} checked moves)",
        run.commands,
        run.clipped,
        run.clipped_share * 100.0,
        run.rejected_e22,
        run.reach_violations,
        run.max_reach_error_mm,
        run.reach_checked.unwrap_or(0)
    );
    println!(
        "  {:.0} frames/s through the streaming pipeline (smoothing, mapping, twin) and the check ({:.1} s)",
        report.pipeline_fps, report.wall_s
    );
    println!(
        "  wrote {} (replay: esfp twin replay {}) and {}",
        log_path.display(),
        log_path.display(),
        json_path.display()
    );
    if let Some((recording, report_path)) = &recording {
        println!(
            "  recording {} (rerun {}), report {}",
            recording.display(),
            recording.display(),
            report_path.display()
        );
    }
    match &run.end {
        EndReason::Finished => Ok(()),
        other => bail!("the demo run ended early: {other:?}"),
    }
}
