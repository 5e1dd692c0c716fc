//! The frame inputs of `esfp run` (`--video FILE`, `--images DIR`, `--camera N`, `--realtime`). The run itself is
//! the library's streaming pipeline (`esfp::pipeline::run`), the same for every input.

use std::path::PathBuf;

use clap::Args;

/// Where frames come from (`esfp run` and `esfp estimate`; each command's argument group asks for one).
#[derive(Debug, Args)]
pub struct FrameSourceArgs {
    /// A video file (anything FFmpeg reads).
    #[arg(long, value_name = "FILE")]
    pub video: Option<PathBuf>,
    /// A folder of .png/.jpg images, in file-name order.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// A camera index (needs the `camera` feature, on by default); always live.
    #[arg(long, value_name = "N")]
    pub camera: Option<u32>,
}

/// How a run takes its frames (`esfp run` and `esfp bench`).
#[derive(Debug, Args)]
pub struct PacingArgs {
    /// Play a video at its own frame rate, dropping frames the estimator cannot keep up with (as a camera would).
    #[arg(long)]
    pub realtime: bool,
    /// Stop after this many frames (a camera runs until Ctrl-C otherwise).
    #[arg(long, value_name = "N", value_parser = crate::cli::count::<u64>)]
    pub max_frames: Option<u64>,
    /// No live status line, fewer messages.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct FrameInputArgs {
    #[command(flatten)]
    pub source: FrameSourceArgs,
    #[command(flatten)]
    pub pacing: PacingArgs,
}
