//! `esfp dataset export`: [`esfp::motion::export::export_split`], then what it wrote printed.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};

use esfp::motion::dataset::Split;
use esfp::motion::export::export_split;

/// The subcommands of `esfp dataset`.
#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Write DIR/<split>.npy (float32 [frames, 24, 3], body frame, metres, 30 fps) and DIR/<split>.json.
    Export(ExportArgs),
}

/// The arguments of `esfp dataset export`.
#[derive(Args)]
pub struct ExportArgs {
    /// train, validation or test.
    #[arg(long)]
    split: Split,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Also write the left/right mirror image of every clip, right after it.
    #[arg(long)]
    mirror: bool,
    /// Use only the first N clips of the split (for quick runs).
    #[arg(long)]
    max_clips: Option<usize>,
}

/// Runs `esfp dataset …`.
pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Export(args) => {
            let summary = export_split(args.split, &args.out, args.mirror, args.max_clips, true)?;
            for warning in &summary.warnings {
                eprintln!("warning: {warning}");
            }
            println!(
                "{}: {} clips, {} frames -> {} and {}",
                args.split.name(),
                summary.clips,
                summary.frames,
                summary.npy.display(),
                summary.json.display()
            );
            Ok(())
        }
    }
}
