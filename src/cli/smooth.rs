//! `esfp smooth`: a joint file through the smoothing stage alone ([`esfp::pipeline::smooth_file`]) into a joint
//! file, and a one-line summary (also as JSON with `--json`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use esfp::estimate::joints_file;
use esfp::pipeline::smooth_file::{SmoothFileError, smooth_joints};

use super::exit::{Classified, Exit, OutputPath};

/// The arguments of `esfp smooth`.
#[derive(Args)]
pub struct SmoothArgs {
    /// The joint file to smooth (`esfp estimate --out`; .json or .csv).
    #[arg(long, value_name = "FILE")]
    joints: PathBuf,
    /// The joint file to write (.json keeps the covariance of a method that predicts one; .csv cannot hold it).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// The smoother (savgol, one-euro, kalman, kalman-rts, particle, or the learned hpstm and its variants);
    /// default: the configuration's `smoother` (hpstm without --config). hpstm and the Kalman filters give a
    /// covariance.
    #[arg(long, value_name = "NAME")]
    smoother: Option<String>,
    /// The configuration file whose `smoother` is the default.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Also write the summary as JSON here.
    #[arg(long, value_name = "SUMMARY.json")]
    json: Option<PathBuf>,
}

pub fn run(args: &SmoothArgs) -> Result<()> {
    let mut outputs = vec![("--out", args.out.as_path())];
    outputs.extend(args.json.as_deref().map(|json| ("--json", json)));
    super::exit::distinct_outputs(&[("--joints", args.joints.as_path())], &outputs)?;
    for (_, output) in &outputs {
        super::exit::check_writable(output)?;
    }
    let name = match &args.smoother {
        Some(name) => name.clone(),
        None => esfp::config::Config::load(args.config.as_deref())?.smoother,
    };
    if matches!(name.as_str(), "none" | "noisy" | "identity" | "clean") {
        return Err(Classified::new(
            Exit::Input,
            format!("the smoother `{name}` would write the input unchanged; name a smoother with --smoother"),
        )
        .into());
    }
    let mut smoother = esfp::smooth::by_name(&name, 0)?;
    let input = joints_file::read(&args.joints)?;
    let (smoothed, summary) = smooth_joints(&input, smoother.as_mut()).map_err(|error| {
        let exit = match error {
            SmoothFileError::NoPose { .. } => Exit::Input,
            _ => Exit::Failure,
        };
        Classified::new(exit, format!("{}: {error}", args.joints.display()))
    })?;
    joints_file::write(&args.out, &smoothed).with_context(|| OutputPath(args.out.clone()))?;
    let csv = args
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if csv && summary.frames_with_covariance > 0 {
        eprintln!(
            "esfp smooth: warning: a .csv joint file holds no covariance; the {} frames' covariances were not \
             written (write .json to keep them)",
            summary.frames_with_covariance
        );
    }
    let lookahead = summary
        .lookahead_frames
        .map_or("the whole stream".to_string(), |n| format!("{n} frames"));
    println!(
        "esfp smooth: {} frames ({} with a pose, in {} stretch{}) through {} (look-ahead {lookahead}), {:.3} ms per \
         frame; {} frames with a covariance -> {}",
        summary.frames,
        summary.frames_with_pose,
        summary.stretches,
        if summary.stretches == 1 { "" } else { "es" },
        summary.smoother,
        summary.ms_per_frame,
        summary.frames_with_covariance,
        args.out.display()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary)?;
        super::exit::write_atomically(path, &text)?;
    }
    Ok(())
}
