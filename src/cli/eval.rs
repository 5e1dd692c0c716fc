//! `esfp eval`: the smoothing benchmark of [`esfp::metrics::benchmark`] — every requested method on the same clips
//! with the same noise draw, in one run — then its JSON report, markdown table and PNG chart written and printed.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use esfp::metrics::benchmark::{self, BenchmarkRequest};
use esfp::metrics::chart;
use esfp::motion::dataset::Split;
use esfp::noise::Profile;

/// The arguments of `esfp eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Dataset split to evaluate (ignored with --clips).
    #[arg(long, default_value = "test")]
    split: Split,
    /// BVH files or folders to evaluate instead of a split (any known rig).
    #[arg(long, num_args = 1..)]
    clips: Vec<PathBuf>,
    /// Evaluate the built-in demo motion (`esfp demo`'s clip, on the SMPL rest skeleton) instead of a split; with
    /// --clips, in addition to them.
    #[arg(long)]
    demo: bool,
    /// Joint files of real video (`esfp estimate --out`) to evaluate instead, without ground truth: per method the
    /// bone-length std, mean acceleration and jerk, and the deviation from the raw estimate, pooled and per file.
    #[arg(long, num_args = 1.., conflicts_with_all = ["clips", "tune"])]
    joints: Vec<PathBuf>,
    /// Threads that evaluate clips in parallel (default: one per core).
    #[arg(long, value_parser = crate::cli::count::<usize>)]
    threads: Option<usize>,
    /// Noise profile: train, complex, blazepose or none.
    #[arg(long, default_value = "complex")]
    profile: Profile,
    /// Comma-separated methods; `clean` is the ground truth, `noisy` the corrupted input.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "clean,noisy,savgol,one-euro,kalman-rts,kalman,particle"
    )]
    methods: Vec<String>,
    /// Where to write the JSON report.
    #[arg(long)]
    json: PathBuf,
    /// Also write a markdown table here.
    #[arg(long)]
    markdown: Option<PathBuf>,
    /// Also draw a PNG bar chart here.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Also write a report folder here: report.md with the method table and a PNG comparison chart.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Use at most N frames in total (clips in order, the last one cut).
    #[arg(long, value_name = "N", value_parser = crate::cli::count::<usize>)]
    max_frames: Option<usize>,
    /// Seed of the noise draw and of randomised methods.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Instead of the methods, search the tuning grid of `one-euro` or `kalman` on every 4th clip, print each
    /// setting's metrics (best MPJPE first) and the choice: the lowest accel error within 1 mm of the best MPJPE
    /// (use with --split validation).
    #[arg(long)]
    tune: Option<String>,
    /// Also write, per clip, the ground truth, the noisy input and every method's output (with its covariance) as
    /// joint files into DIR/<nnn>_<clip>/ (truth.json, noisy.json, <method>.json), to look at or analyse further.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["joints", "tune"])]
    outputs: Option<PathBuf>,
}

impl EvalArgs {
    fn request(&self) -> BenchmarkRequest {
        BenchmarkRequest {
            clips: self.clips.clone(),
            split: self.split,
            demo: self.demo,
            max_frames: self.max_frames,
            profile: self.profile,
            methods: self.methods.clone(),
            seed: self.seed,
            threads: self.threads,
            show_progress: true,
            outputs: self.outputs.clone(),
        }
    }
}

/// Runs `esfp eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    let mut outputs = vec![("--json", args.json.as_path())];
    outputs.extend(args.markdown.as_deref().map(|p| ("--markdown", p)));
    outputs.extend(args.plot.as_deref().map(|p| ("--plot", p)));
    let inputs: Vec<(&str, &std::path::Path)> = args
        .clips
        .iter()
        .map(|p| ("--clips", p.as_path()))
        .chain(args.joints.iter().map(|p| ("--joints", p.as_path())))
        .collect();
    super::exit::distinct_outputs(&inputs, &outputs)?;
    for (_, path) in &outputs {
        super::exit::check_writable(path)?;
    }
    if let Some(plot) = &args.plot
        && !plot
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return Err(super::exit::Classified::new(
            super::exit::Exit::Usage,
            format!(
                "--plot {}: the chart is a PNG; name a .png file",
                plot.display()
            ),
        )
        .into());
    }

    if let Some(dir) = &args.outputs {
        // Made now and probed, so that a folder that cannot hold the files is found before the evaluation runs.
        std::fs::create_dir_all(dir).with_context(|| super::exit::OutputPath(dir.clone()))?;
        super::exit::check_writable(&dir.join("truth.json"))?;
    }
    if let Some(method) = &args.tune {
        return tune(args, method);
    }
    if !args.joints.is_empty() {
        // Real video has no ground truth: `clean` (in the default list) would only be the raw estimate again.
        let methods: Vec<String> = args
            .methods
            .iter()
            .filter(|m| m.trim() != "clean")
            .cloned()
            .collect();
        let report =
            benchmark::evaluate_joints(&args.joints, &methods, args.seed, args.threads, true)?;
        super::exit::write_atomically(&args.json, &serde_json::to_string_pretty(&report)?)?;
        let table = report.markdown();
        print!("{table}");
        if let Some(path) = &args.markdown {
            super::exit::write_atomically(path, &table)?;
        }
        return Ok(());
    }
    let report = benchmark::run_benchmark(&args.request())?;
    super::exit::write_atomically(&args.json, &serde_json::to_string_pretty(&report)?)?;
    let table = report.markdown();
    print!("{table}");
    if let Some(path) = &args.markdown {
        super::exit::write_atomically(path, &table)?;
    }
    if let Some(path) = &args.plot {
        chart::draw(&report.methods, &report.chart_title(), path)?;
    }
    if let Some(dir) = &args.report {
        let path = esfp::record::report::write_comparison_report(
            dir,
            &report.comparison_title(),
            &report.comparison_rows(),
        )?;
        eprintln!("esfp eval: report {}", path.display());
    }
    Ok(())
}

fn tune(args: &EvalArgs, method: &str) -> Result<()> {
    let result = benchmark::tune(&args.request(), method)?;
    println!(
        "{method} grid on {} clips, {} frames, profile {}, {} threads:",
        result.clips,
        result.frames,
        args.profile.name(),
        result.threads
    );
    println!("setting | MPJPE | PA-MPJPE | accel err | MeanAccel | BoneStd");
    for r in &result.settings {
        println!(
            "{} | {:.2} | {:.2} | {:.2} | {:.4} | {:.2}",
            r.name, r.mpjpe_mm, r.pa_mpjpe_mm, r.accel_error_mm, r.mean_accel, r.bone_std_mm
        );
    }
    if let Some(r) = result.chosen.and_then(|k| result.settings.get(k)) {
        println!(
            "chosen (lowest accel error within {} mm of the best MPJPE): {} (MPJPE {:.2} mm, accel error {:.2} mm/frame²)",
            benchmark::TUNING_MPJPE_SLACK_MM,
            r.name,
            r.mpjpe_mm,
            r.accel_error_mm
        );
    }
    Ok(())
}
