//! The `esfp` command line. Each subcommand lives in `src/cli/`; this file only dispatches.
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(
    name = "esfp",
    version,
    about = "Monocular video of a person -> verified uArm Swift Pro trajectories"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check that MuJoCo, ONNX Runtime and the converted models that scripts/setup installs are usable.
    Doctor,
    /// Serve the firmware emulator on a pseudo-terminal (prints `pty: /dev/pts/N`) until interrupted.
    Emulate(cli::emulate::EmulateArgs),
    /// Export motion-capture splits for training.
    #[command(subcommand)]
    Dataset(cli::dataset::DatasetCommand),
    /// The MuJoCo twin: export its model, replay a G-code log through emulator + twin, render pictures.
    Twin(cli::twin::TwinArgs),
    /// Estimate 24 SMPL joints per frame (camera frame, metres) from a video, image folder or camera.
    Estimate(cli::estimate::EstimateArgs),
    /// Smooth a joint file (the smoothing stage alone): smoothed joints, and their covariance where the method gives one.
    Smooth(cli::smooth::SmoothArgs),
    /// Follow a joint file with the arm: retarget the right arm, stream to the twin (and the real arm with --real).
    Run(cli::run::RunArgs),
    /// End-to-end throughput and latency on a video, against the Savitzky-Golay baseline in the same run.
    Bench(cli::bench::BenchArgs),
    /// The built-in demo: a procedural motion, corrupted like a monocular estimate, through the whole chain.
    Demo(cli::demo::DemoArgs),
    /// The configuration file: print the commented defaults, or check a file.
    #[command(subcommand)]
    Config(cli::config::ConfigCommand),
    /// Benchmark smoothing methods on noisy motion capture: JSON, markdown table, PNG chart.
    Eval(cli::eval::EvalArgs),
    /// A long live session through a pseudo-terminal emulator: lost or duplicated commands, memory, drift.
    Soak(cli::soak::SoakArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Doctor => doctor(),
        Command::Emulate(args) => cli::emulate::run(args),
        Command::Dataset(command) => cli::dataset::run(command),
        Command::Twin(args) => cli::twin::run(args),
        Command::Estimate(args) => cli::estimate::run(args),
        Command::Smooth(args) => cli::smooth::run(&args),
        Command::Run(args) => cli::run::run(args),
        Command::Demo(args) => cli::demo::run(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Config(command) => cli::config::run(command),
        Command::Eval(args) => cli::eval::run(&args),
        Command::Soak(args) => cli::soak::run(args),
    };
    match outcome {
        Ok(()) => cli::exit::Exit::Success.code(),
        Err(error) => {
            eprintln!("esfp: error: {}", cli::exit::message(&error));
            cli::exit::code_for(&error).code()
        }
    }
}

fn doctor() -> anyhow::Result<()> {
    let version = mujoco_rs::mujoco_version();
    println!("MuJoCo {version}");
    esfp::native::onnxruntime()?;
    println!(
        "ONNX Runtime loaded from {}",
        esfp::native::onnxruntime_library()?.display()
    );
    for model in ["pose_detection.onnx", "pose_landmark_full.onnx"] {
        println!("model {}", esfp::native::model_file(model)?.display());
    }
    Ok(())
}
