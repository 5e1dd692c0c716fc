//! `esfp-fuzz [TARGET|all] [--count N]`: runs the structure-aware fuzz targets of `fuzz/structured` and reports
//! inputs, time and failures (the failing inputs are written under `--failures`). `scripts/fuzz` builds and runs it
//! in release.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
// Shared with the integration tests, which use what this runner does not.
#[path = "../../fuzz/structured/mod.rs"]
#[allow(dead_code)]
mod fuzz;

use fuzz::{FuzzConfig, TARGETS, run, target};

#[derive(Parser)]
#[command(
    name = "esfp-fuzz",
    about = "Mutation fuzzing of every parser that reads outside input"
)]
struct Args {
    /// A target name, or `all` (default). `--list` shows them.
    target: Option<String>,
    /// Inputs per target.
    #[arg(long, default_value_t = 1_000_000)]
    count: u64,
    /// Random seed (the same seed gives the same inputs).
    #[arg(long, default_value_t = 0x00E5_F9F0)]
    seed: u64,
    /// Where failing inputs are written.
    #[arg(long, default_value = "fuzz/failures")]
    failures: PathBuf,
    /// Also write the report as JSON lines (one object per target).
    #[arg(long)]
    json: Option<PathBuf>,
    /// List the targets and exit.
    #[arg(long)]
    list: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.list {
        for t in TARGETS {
            println!("{:<12} {}", t.name, t.about);
        }
        return ExitCode::SUCCESS;
    }
    let selected: Vec<_> = match args.target.as_deref() {
        None | Some("all") => TARGETS.iter().collect(),
        Some(name) => match target(name) {
            Some(t) => vec![t],
            None => {
                let names: Vec<_> = TARGETS.iter().map(|t| t.name).collect();
                eprintln!(
                    "esfp-fuzz: error: no target `{name}`; the targets are {}",
                    names.join(", ")
                );
                return ExitCode::from(2);
            }
        },
    };
    let config = FuzzConfig {
        inputs: args.count,
        seed: args.seed,
        failures_dir: Some(args.failures.clone()),
        ..FuzzConfig::default()
    };
    let mut json_lines = String::new();
    let mut failed = false;
    println!(
        "{:<12} {:>10} {:>9} {:>10} {:>6} {:>7} {:>9} {:>8}",
        "target", "inputs", "time_s", "inputs/s", "seeds", "corpus", "outcomes", "failures"
    );
    for t in selected {
        let report = run(t, &config);
        println!(
            "{:<12} {:>10} {:>9.1} {:>10.0} {:>6} {:>7} {:>9} {:>8}",
            report.target,
            report.inputs,
            report.elapsed.as_secs_f64(),
            report.inputs_per_s(),
            report.seeds,
            report.corpus,
            report.distinct_outcomes,
            report.failures.len()
        );
        for failure in report.failures.iter().take(5) {
            println!(
                "  FAILURE input #{}: {} (saved to {})",
                failure.index,
                failure.message,
                failure
                    .saved_to
                    .as_ref()
                    .map_or_else(|| "nowhere".to_string(), |p| p.display().to_string())
            );
        }
        failed |= !report.failures.is_empty();
        json_lines.push_str(&format!(
            "{{\"target\":\"{}\",\"inputs\":{},\"time_s\":{:.3},\"seeds\":{},\"corpus\":{},\"outcomes\":{},\"failures\":{}}}\n",
            report.target,
            report.inputs,
            report.elapsed.as_secs_f64(),
            report.seeds,
            report.corpus,
            report.distinct_outcomes,
            report.failures.len()
        ));
    }
    if let Some(path) = &args.json
        && let Err(error) = std::fs::write(path, &json_lines)
    {
        eprintln!("esfp-fuzz: error: cannot write {}: {error}", path.display());
        return ExitCode::from(1);
    }
    if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
