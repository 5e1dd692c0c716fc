//! `esfp bench --video FILE --json OUT [--realtime]`: end-to-end throughput and measured latency on a video, for
//! the chosen smoother and for the baseline (Savitzky–Golay) in the same invocation, so the ratio between them is
//! meaningful on a loaded machine.
//!
//! Each configuration is one full run of the streaming pipeline (`esfp::pipeline::run::execute`), estimation
//! included. Offline (default) the runs go as fast as the CPU allows on the simulated clock; with `--realtime`
//! the video plays at its own frame rate (newest frame wins), and the numbers are live latency and drops.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use esfp::config::Config;
use esfp::demo::pick_smoother;
use esfp::pipeline::input::RunInput;
use esfp::pipeline::run::{RunRequest, execute};
use esfp::pipeline::{RunConfig, RunSummary};
use serde::Serialize;

use crate::cli::run::{install_interrupt_handler, interrupted};

/// The baseline every bench compares against.
pub const BASELINE_SMOOTHER: &str = "savgol";

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// The video to run.
    #[arg(long, value_name = "FILE")]
    pub video: PathBuf,
    /// Where the report goes (the command logs go next to it).
    #[arg(long, value_name = "OUT.json")]
    pub json: PathBuf,
    /// The configuration file.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// The smoother to measure (default: the configured one, or the demo's best available for `auto`).
    #[arg(long, value_name = "NAME")]
    pub smoother: Option<String>,
    /// Play the video at its own frame rate (live latency and drops) instead of as fast as possible.
    #[arg(long)]
    pub realtime: bool,
    /// Only the first N frames.
    #[arg(long, value_name = "N")]
    pub max_frames: Option<u64>,
    /// Fewer messages.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Serialize)]
struct BenchReport {
    video: PathBuf,
    realtime: bool,
    /// 1-minute load average before and after, and the CPUs.
    load_average_1m: [Option<f64>; 2],
    cpus: usize,
    candidate: RunSummary,
    baseline: RunSummary,
    fps_ratio: f64,
    latency_p95_ratio: f64,
}

fn load_average_1m() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    crate::cli::run::init_tracing(0);
    let config = Config::load(args.config.as_deref())?;
    let candidate_name = match &args.smoother {
        Some(name) => name.clone(),
        None if config.smoother != "auto" => config.smoother.clone(),
        None => pick_smoother("auto", 0)?.0,
    };
    let candidate_config = RunConfig {
        smoother: candidate_name,
        ..config.run_config()
    };
    candidate_config
        .build_smoother()
        .context("the smoother to measure is not usable")?;
    let baseline_config = RunConfig {
        smoother: BASELINE_SMOOTHER.to_string(),
        ..config.run_config()
    };
    let out_dir = args
        .json
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), PathBuf::from);
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let stem = args
        .json
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("bench")
        .to_string();
    install_interrupt_handler();
    let load_before = load_average_1m();
    let one = |run_config: &RunConfig, label: &str| -> anyhow::Result<RunSummary> {
        let mut run_config = run_config.clone();
        let (speed, tick) = (
            run_config.retarget.max_speed_mm_s,
            run_config.retarget.tick_s(),
        );
        run_config.session.safety.cover_stream(speed, tick);
        let request = RunRequest {
            input: RunInput::Video {
                path: args.video.clone(),
                realtime: args.realtime,
            },
            real: None,
            log_path: out_dir.join(format!("{stem}.{label}.gcode")),
            max_frames: args.max_frames,
        };
        let result = execute(&request, &config, &run_config, None, interrupted(), None)
            .with_context(|| format!("the {label} run could not start"))?;
        Ok(result.outcome.summary)
    };
    let candidate = one(&candidate_config, "candidate")?;
    let baseline = one(&baseline_config, "baseline")?;
    let report = BenchReport {
        video: args.video.clone(),
        realtime: args.realtime,
        load_average_1m: [load_before, load_average_1m()],
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        fps_ratio: candidate.fps / baseline.fps.max(1e-9),
        latency_p95_ratio: candidate.latency_ms_p95 / baseline.latency_ms_p95.max(1e-9),
        candidate,
        baseline,
    };
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(&args.json, format!("{text}\n"))
        .with_context(|| format!("cannot write {}", args.json.display()))?;
    for (label, s) in [
        ("candidate", &report.candidate),
        ("baseline", &report.baseline),
    ] {
        println!(
            "{label:9} {:10} {:6.1} frames/s, latency p50 {:6.1} ms p95 {:6.1} ms max {:6.1} ms (look-ahead {:.0} ms, \
             {:?} clock), {} dropped, {}/{} commands while live, {} E22, {} reach violations, wall {:.1} s",
            s.smoother,
            s.fps,
            s.latency_ms_p50,
            s.latency_ms_p95,
            s.latency_ms_max,
            s.lookahead_ms,
            s.clock,
            s.frames_dropped,
            s.commands_while_live,
            s.commands,
            s.rejected_e22,
            s.reach_violations,
            s.wall_s
        );
    }
    println!(
        "{} frames ({} with a pose); load average {:?} on {} CPUs; wrote {}",
        report.candidate.frames,
        report.candidate.frames_with_pose,
        report.load_average_1m,
        report.cpus,
        args.json.display()
    );
    Ok(())
}
