//! `esfp bench --video FILE --json OUT [--realtime]`: [`esfp::metrics::throughput::bench_video`] — end-to-end
//! throughput and measured latency on a video, for the chosen smoother and for the Savitzky–Golay baseline in the
//! same invocation — then the report written and printed.

use std::path::PathBuf;

use clap::Args;
use esfp::config::Config;
use esfp::metrics::throughput::{BenchRequest, bench_video};

use crate::cli::run::{install_interrupt_handler, interrupted};

/// The arguments of `esfp bench`.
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
    #[command(flatten)]
    pub pacing: crate::cli::run_frames::PacingArgs,
}

/// Runs `esfp bench`.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    crate::cli::run::init_tracing(0);
    super::exit::check_writable(&args.json)?;
    let config = Config::load(args.config.as_deref())?;
    let request = BenchRequest {
        video: args.video.clone(),
        out_dir: args
            .json
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), PathBuf::from),
        stem: args
            .json
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("bench")
            .to_string(),
        smoother: args.smoother.clone(),
        realtime: args.pacing.realtime,
        max_frames: args.pacing.max_frames,
    };
    install_interrupt_handler();
    let report = bench_video(&request, &config, interrupted())?;
    let text = serde_json::to_string_pretty(&report)?;
    super::exit::write_atomically(&args.json, &format!("{text}\n"))?;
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
