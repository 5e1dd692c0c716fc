//! `esfp dataset export`: [`esfp::motion::export::export_split`] (or [`esfp::motion::export::export_clips`] for
//! given files and the demo), then what it wrote printed.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, Subcommand};

use esfp::motion::dataset::{Split, load_clips};
use esfp::motion::export::{export_clips, export_split};
use esfp::motion::procedural::demo_clip;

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
    #[arg(long, required_unless_present_any = ["clips", "demo"], conflicts_with_all = ["clips", "demo"])]
    split: Option<Split>,
    /// BVH files or folders to export instead of a split (any rig the loader maps), as DIR/<name>.npy.
    #[arg(long, num_args = 1..)]
    clips: Vec<PathBuf>,
    /// Export the built-in demo motion (`esfp demo`'s clip), after any --clips.
    #[arg(long)]
    demo: bool,
    /// Base name of the files written for --clips / --demo.
    #[arg(long, default_value = "clips", conflicts_with = "split")]
    name: String,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Also write the left/right mirror image of every clip, right after it.
    #[arg(long)]
    mirror: bool,
    /// Use only the first N clips of the split (for quick runs).
    #[arg(long, requires = "split", value_parser = crate::cli::count::<usize>)]
    max_clips: Option<usize>,
}

/// Runs `esfp dataset …`.
pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Export(args) => {
            let (summary, name) = match args.split {
                Some(split) => (
                    export_split(split, &args.out, args.mirror, args.max_clips, true)?,
                    split.name().to_string(),
                ),
                None => {
                    if args.name.is_empty() || args.name.contains(['/', '\\']) || args.name == ".."
                    {
                        bail!("--name {:?} is not a file name", args.name);
                    }
                    let mut clips = if args.clips.is_empty() {
                        Vec::new()
                    } else {
                        // The split argument is read only when no paths are given.
                        load_clips(&args.clips, Split::Test, None, true)?
                    };
                    if args.demo {
                        clips.push(demo_clip());
                    }
                    (
                        export_clips(&clips, &args.name, &args.out, args.mirror)?,
                        args.name,
                    )
                }
            };
            for warning in &summary.warnings {
                eprintln!("warning: {warning}");
            }
            println!(
                "{name}: {} clips, {} frames -> {} and {}",
                summary.clips,
                summary.frames,
                summary.npy.display(),
                summary.json.display()
            );
            Ok(())
        }
    }
}
