//! `esfp soak [--minutes N] [--json OUT]`: [`esfp::arm::soak::soak`], then the report printed and written.
use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use esfp::arm::soak::{SoakSettings, soak};

/// The arguments of `esfp soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Simulated minutes of streaming.
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// Commands per second (the runs' default `retarget.command_rate_hz`).
    #[arg(long, default_value_t = 40.0)]
    pub rate: f64,
    /// Write the report as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// A BVH clip to loop (default: the Bandai Namco wave-right-hand clip of ../shared/data, else the demo motion).
    #[arg(long, value_name = "FILE.bvh")]
    pub clip: Option<PathBuf>,
    /// Give up when the run takes longer than this in wall time, s (it stops by itself either way).
    #[arg(long, default_value_t = 1800.0)]
    pub wall_limit_s: f64,
}

pub fn run(args: SoakArgs) -> anyhow::Result<()> {
    // A soak runs for half an hour: an unwritable report is found now, not at the end.
    if let Some(path) = &args.json {
        super::exit::check_writable(path)?;
    }
    let report = soak(&SoakSettings {
        minutes: args.minutes,
        rate: args.rate,
        clip: args.clip,
        wall_limit_s: args.wall_limit_s,
    })?;
    let text = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.json {
        super::exit::write_atomically(path, &format!("{text}\n"))?;
    }
    println!("{text}");
    if !report.passed {
        bail!("the soak run failed: {}", report.problems.join("; "));
    }
    eprintln!(
        "esfp soak: passed: {} simulated minutes of {} in {:.0} s, {} lines, every id answered once, RSS growth \
         {:.2}%, drift {:.2} -> {:.2} mm",
        report.minutes,
        report.motion,
        report.wall_s,
        report.lines_sent,
        report.rss_growth_percent,
        report.drift_first_minute_mean_mm,
        report.drift_last_minute_mean_mm
    );
    Ok(())
}
