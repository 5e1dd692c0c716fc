//! `esfp demo`: [`esfp::demo::run_demo_in`] — the built-in motion, corrupted like a monocular estimate, smoothed and
//! followed by the arm in the twin — then a short summary printed.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use esfp::arm::session::EndReason;
use esfp::config::Config;
use esfp::demo::run_demo_in;

/// The arguments of `esfp demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// A configuration file (see `esfp config default`); every key optional.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Output folder (default: the configuration's record.dir, `recordings`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Only the first N frames of the motion.
    #[arg(long, value_name = "N", value_parser = crate::cli::count::<usize>)]
    pub frames: Option<usize>,
    /// No rerun recording (by default `demo.rrd` and its report folder are written next to the log).
    #[arg(long)]
    pub no_record: bool,
}

/// Runs `esfp demo`.
pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let config = Config::load(args.config.as_deref())?;
    let dir = args.out.unwrap_or_else(|| config.record.dir.clone());
    let output = run_demo_in(&config, &dir, args.frames, !args.no_record)?;
    let (report, run) = (&output.report, &output.report.run);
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
        "  arm: {} commands ({} superseded by a newer target before they were sent; {} lines sent), {} clipped ticks ({:.1}%), {} rejected (E22), {} reach violations (max {:.2} mm over {} checked moves)",
        run.commands,
        run.superseded,
        run.lines_sent,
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
    let log = report.command_log.display();
    println!(
        "  wrote {log} (replay: esfp twin replay {log}) and {}",
        output.json_path.display()
    );
    if let Some((recording, report_path)) = &output.recording {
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
