//! `esfp eval`: every requested smoothing method on the same clips with the same noise draw, in one run;
//! a JSON report, a markdown table and a PNG bar chart.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;

use esfp::metrics::{MetricSums, Metrics};
use esfp::motion::{self, Clip, TARGET_FPS, dataset::Split};
use esfp::noise::Profile;
use esfp::skeleton::Pose;
use esfp::smooth::{self, SmoothedFrame, WHOLE_STREAM};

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
    #[arg(long)]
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
    #[arg(long)]
    max_frames: Option<usize>,
    /// Seed of the noise draw and of randomised methods.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Instead of the methods, search the tuning grid of `one-euro` or `kalman` on every 4th clip, print each
    /// setting's metrics (best MPJPE first) and the choice: the lowest accel error within 1 mm of the best MPJPE
    /// (use with --split validation).
    #[arg(long)]
    tune: Option<String>,
}

/// One method's row of the report.
#[derive(Serialize, Clone)]
pub struct MethodReport {
    pub name: String,
    /// The method's full setting.
    pub setting: String,
    /// Future frames needed; null for offline methods that need the whole clip.
    pub lookahead_frames: Option<usize>,
    pub mpjpe_mm: f64,
    pub pa_mpjpe_mm: f64,
    pub rr_mpjpe_mm: f64,
    /// m/frame² at `fps`.
    pub mean_accel: f64,
    /// m/frame³ at `fps`.
    pub mean_jerk: f64,
    /// mm/frame² at `fps`.
    pub accel_error_mm: f64,
    pub bone_mae_mm: f64,
    pub bone_std_mm: f64,
    pub ms_per_frame: f64,
    /// Calibration of the reported covariance, for methods that give one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub covariance: Option<CovarianceReport>,
}

#[derive(Serialize)]
struct Report {
    fps: f64,
    frames: usize,
    clips: usize,
    profile: &'static str,
    seed: u64,
    /// Threads that evaluated clips in parallel.
    threads: usize,
    methods: Vec<MethodReport>,
}

/// Calibration of per-joint covariances against the ground truth.
///
/// This is the hook for methods that report uncertainty: [`CovarianceSums::add`] sees every frame that carries a
/// covariance; richer calibration metrics go here.
#[derive(Serialize, Clone, Copy, Debug)]
pub struct CovarianceReport {
    /// Fraction of (frame, joint) whose true position lies inside the 95 % ellipsoid (ideal 0.95).
    pub coverage_95: f64,
    /// Mean Gaussian negative log-likelihood per joint of the true position (nats).
    pub mean_nll: f64,
    /// Fractions of joints inside the 1σ, 2σ, 3σ ellipsoids (calibrated 3-D Gaussian: 0.199, 0.739, 0.971).
    pub coverage_1sigma: f64,
    pub coverage_2sigma: f64,
    pub coverage_3sigma: f64,
    /// Frames that carried a covariance.
    pub frames: usize,
    /// The factor on every covariance that would put exactly a calibrated Gaussian's 73.9 % inside 2σ here:
    /// the 73.9 % quantile of the squared Mahalanobis distances over 4.
    pub scale_for_2sigma: f64,
    /// The retargeter's uncertainty measure per frame — the largest covariance trace over the right shoulder,
    /// elbow, wrist and hand, m² — at its median, 99th and 99.9th percentile: the distribution the slow/hold
    /// thresholds are derived from.
    pub right_arm_trace_p50_m2: f64,
    pub right_arm_trace_p99_m2: f64,
    pub right_arm_trace_p999_m2: f64,
}

#[derive(Default, Clone)]
pub struct CovarianceSums {
    inside: f64,
    nll: f64,
    joints: f64,
    frames: usize,
    shells: esfp::filter::CoverageSums,
    squared_mahalanobis: Vec<f32>,
    right_arm_traces: Vec<f32>,
}

/// The joints whose worst covariance trace the retargeter reads for the right arm.
const RIGHT_ARM: [usize; 4] = [
    esfp::skeleton::joint::RIGHT_SHOULDER,
    esfp::skeleton::joint::RIGHT_ELBOW,
    esfp::skeleton::joint::RIGHT_WRIST,
    esfp::skeleton::joint::RIGHT_HAND,
];

fn quantile(values: &[f32], q: f64) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f32::total_cmp);
    let at = ((sorted.len() as f64 * q) as usize).min(sorted.len().saturating_sub(1));
    sorted.get(at).map_or(f64::NAN, |v| f64::from(*v))
}

/// χ² quantile of 3 degrees of freedom at 0.95.
const CHI2_3_95: f64 = 7.814_727_903_251_178;

impl CovarianceSums {
    pub fn add(&mut self, frame: &SmoothedFrame, truth: &Pose) {
        let Some(covariances) = &frame.covariance else {
            return;
        };
        self.frames += 1;
        self.shells.add(&frame.pose, covariances, truth);
        let worst = RIGHT_ARM
            .iter()
            .map(|&j| covariances[j].trace())
            .fold(0.0, f64::max);
        self.right_arm_traces.push(worst as f32);
        for ((sigma, estimate), real) in covariances.iter().zip(&frame.pose).zip(truth) {
            let Some(inverse) = sigma.try_inverse() else {
                continue;
            };
            let error = real - estimate;
            let mahalanobis = (error.transpose() * inverse * error)[(0, 0)];
            self.inside += f64::from(u8::from(mahalanobis <= CHI2_3_95));
            self.squared_mahalanobis.push(mahalanobis as f32);
            let log_det = sigma.determinant().max(f64::MIN_POSITIVE).ln();
            self.nll += 0.5 * (mahalanobis + log_det + 3.0 * (2.0 * std::f64::consts::PI).ln());
            self.joints += 1.0;
        }
    }

    pub fn merge(&mut self, other: &CovarianceSums) {
        self.inside += other.inside;
        self.nll += other.nll;
        self.joints += other.joints;
        self.frames += other.frames;
        self.shells.merge(&other.shells);
        self.squared_mahalanobis
            .extend_from_slice(&other.squared_mahalanobis);
        self.right_arm_traces
            .extend_from_slice(&other.right_arm_traces);
    }

    pub fn report(&self) -> Option<CovarianceReport> {
        let [coverage_1sigma, coverage_2sigma, coverage_3sigma] =
            self.shells.fractions().unwrap_or([f64::NAN; 3]);
        (self.joints > 0.0).then(|| CovarianceReport {
            coverage_95: self.inside / self.joints,
            mean_nll: self.nll / self.joints,
            coverage_1sigma,
            coverage_2sigma,
            coverage_3sigma,
            frames: self.frames,
            scale_for_2sigma: quantile(&self.squared_mahalanobis, 0.739) / 4.0,
            right_arm_trace_p50_m2: quantile(&self.right_arm_traces, 0.5),
            right_arm_trace_p99_m2: quantile(&self.right_arm_traces, 0.99),
            right_arm_trace_p999_m2: quantile(&self.right_arm_traces, 0.999),
        })
    }
}

/// One method's sums over some clips.
#[derive(Default, Clone)]
struct MethodSums {
    sums: MetricSums,
    covariance: CovarianceSums,
    seconds: f64,
    frames: usize,
}

impl MethodSums {
    fn merge(&mut self, other: &MethodSums) {
        self.sums.merge(&other.sums);
        self.covariance.merge(&other.covariance);
        self.seconds += other.seconds;
        self.frames += other.frames;
    }
}

/// Named smoothers, built afresh for every thread.
type Methods = Vec<(String, Box<dyn smooth::Smoother>)>;

/// Threads for `--threads`, or one per core.
pub fn thread_count(requested: Option<usize>) -> usize {
    requested
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
}

/// Runs `work` on every item on up to `threads` threads, each with its own smoothers from `build`, and returns the
/// results in item order, so that pooled sums do not depend on scheduling (the report is the same for any thread
/// count but for the timings).
fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    build: &(dyn Fn() -> Result<Methods> + Sync),
    work: &(dyn Fn(usize, &T, &mut Methods) -> Result<R> + Sync),
    bar: &indicatif::ProgressBar,
) -> Result<Vec<R>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let threads = threads.clamp(1, items.len().max(1));
    let chunks: Vec<Result<Vec<(usize, R)>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| -> Result<Vec<(usize, R)>> {
                    let mut methods = build()?;
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= items.len() || failed.load(Ordering::Relaxed) {
                            return Ok(done);
                        }
                        match work(k, &items[k], &mut methods) {
                            Ok(result) => done.push((k, result)),
                            Err(e) => {
                                failed.store(true, Ordering::Relaxed);
                                return Err(e);
                            }
                        }
                        bar.inc(1);
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("an evaluation thread panicked")))
            })
            .collect()
    });
    let mut all = Vec::with_capacity(items.len());
    for chunk in chunks {
        all.extend(chunk?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, r)| r).collect())
}

/// Builds the smoothers named in `methods` with [`smooth::by_name`].
fn build_named(methods: &[String], seed: u64) -> Result<Methods> {
    methods
        .iter()
        .map(|name| {
            let name = name.trim().to_string();
            let smoother = smooth::by_name(&name, seed)?;
            Ok((name, smoother))
        })
        .collect()
}

pub fn run(args: &EvalArgs) -> Result<()> {
    if let Some(method) = &args.tune {
        return tune(args, method);
    }
    if !args.joints.is_empty() {
        return run_joints(args);
    }
    let mut clips = if args.demo && args.clips.is_empty() {
        Vec::new()
    } else {
        load_clips(&args.clips, args.split, args.max_frames)?
    };
    if args.demo {
        clips.push(motion::procedural::demo_clip());
    }
    let frames: usize = clips.iter().map(|c| c.frames.len()).sum();
    if frames == 0 {
        bail!("no frames to evaluate");
    }
    let threads = thread_count(args.threads);
    let reports = evaluate(
        &clips,
        &args.methods,
        args.profile,
        args.seed,
        true,
        threads,
    )?;
    let report = Report {
        fps: TARGET_FPS,
        frames,
        clips: clips.len(),
        profile: args.profile.name(),
        seed: args.seed,
        threads,
        methods: reports,
    };
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(&args.json, json)
        .with_context(|| format!("cannot write {}", args.json.display()))?;
    let table = markdown(&report);
    print!("{table}");
    if let Some(path) = &args.markdown {
        std::fs::write(path, &table).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        plot::draw(
            &report.methods,
            &format!(
                "{} profile, {} clips, {} frames at 30 fps",
                report.profile, report.clips, report.frames
            ),
            path,
        )?;
    }
    if let Some(dir) = &args.report {
        let rows: Vec<esfp::record::report::MethodRow> = report
            .methods
            .iter()
            .map(|m| esfp::record::report::MethodRow {
                method: m.name.clone(),
                metrics: vec![
                    ("MPJPE (mm)".into(), m.mpjpe_mm),
                    ("PA-MPJPE (mm)".into(), m.pa_mpjpe_mm),
                    ("accel error (mm/frame²)".into(), m.accel_error_mm),
                    ("bone std (mm)".into(), m.bone_std_mm),
                    ("ms/frame".into(), m.ms_per_frame),
                ],
            })
            .collect();
        let title = format!(
            "esfp eval, {} profile, {} frames",
            report.profile, report.frames
        );
        let path = esfp::record::report::write_comparison_report(dir, &title, &rows)?;
        eprintln!("esfp eval: report {}", path.display());
    }
    Ok(())
}

fn tune(args: &EvalArgs, method: &str) -> Result<()> {
    let clips: Vec<Clip> = load_clips(&args.clips, args.split, args.max_frames)?
        .into_iter()
        .step_by(4)
        .collect();
    if method != "one-euro" && method != "kalman" {
        bail!("--tune takes one-euro or kalman, not `{method}`");
    }
    let build = || -> Result<Methods> { Ok(tuning_grid(method)) };
    let frames: usize = clips.iter().map(|c| c.frames.len()).sum();
    let threads = thread_count(args.threads);
    let mut reports = evaluate_smoothers(&clips, &build, args.profile, args.seed, true, threads)?;
    reports.sort_by(|a, b| a.mpjpe_mm.total_cmp(&b.mpjpe_mm));
    println!(
        "{method} grid on {} clips, {frames} frames, profile {}, {threads} threads:",
        clips.len(),
        args.profile.name()
    );
    println!("setting | MPJPE | PA-MPJPE | accel err | MeanAccel | BoneStd");
    for r in &reports {
        println!(
            "{} | {:.2} | {:.2} | {:.2} | {:.4} | {:.2}",
            r.name, r.mpjpe_mm, r.pa_mpjpe_mm, r.accel_error_mm, r.mean_accel, r.bone_std_mm
        );
    }
    // MPJPE is flat near its optimum, so among the settings within 1 mm of the best take the smoothest one.
    let best = reports.first().map_or(f64::NAN, |r| r.mpjpe_mm);
    let chosen = reports
        .iter()
        .filter(|r| r.mpjpe_mm <= best + 1.0)
        .min_by(|a, b| a.accel_error_mm.total_cmp(&b.accel_error_mm));
    if let Some(r) = chosen {
        println!(
            "chosen (lowest accel error within 1 mm of the best MPJPE): {} (MPJPE {:.2} mm, accel error {:.2} mm/frame²)",
            r.name, r.mpjpe_mm, r.accel_error_mm
        );
    }
    Ok(())
}

/// The tuning grid of `method` (one-euro or kalman; anything else gives an empty grid).
fn tuning_grid(method: &str) -> Methods {
    use esfp::smooth::{kalman, one_euro};
    let mut grid: Methods = Vec::new();
    match method {
        "one-euro" => {
            for &min_cutoff_hz in one_euro::TUNING_MIN_CUTOFFS_HZ {
                for &beta in one_euro::TUNING_BETAS {
                    let config = one_euro::OneEuroConfig {
                        min_cutoff_hz,
                        beta,
                        ..Default::default()
                    };
                    grid.push((
                        format!("{min_cutoff_hz}/{beta}"),
                        Box::new(one_euro::OneEuro::new(config)),
                    ));
                }
            }
        }
        "kalman" => {
            for &measurement_sigma_m in kalman::TUNING_MEASUREMENT_SIGMAS_M {
                for &acceleration_sigma in kalman::TUNING_ACCELERATION_SIGMAS {
                    let config = kalman::KalmanConfig {
                        measurement_sigma_m,
                        acceleration_sigma,
                    };
                    let label = format!("{measurement_sigma_m}/{acceleration_sigma}");
                    grid.push((
                        format!("causal {label}"),
                        Box::new(kalman::Kalman::causal(config)),
                    ));
                    grid.push((
                        format!("rts {label}"),
                        Box::new(kalman::Kalman::rts(config)),
                    ));
                }
            }
        }
        _ => {}
    }
    grid
}

/// The clips of `paths` (files or folders) or else of `split`, cut to `max_frames` frames in total.
pub fn load_clips(paths: &[PathBuf], split: Split, max_frames: Option<usize>) -> Result<Vec<Clip>> {
    let files = if paths.is_empty() {
        motion::dataset::split_files(split)?
    } else {
        let mut files = Vec::new();
        for path in paths {
            let found = motion::bvh_files(path)?;
            if found.is_empty() {
                bail!("{} holds no .bvh files", path.display());
            }
            files.extend(found);
        }
        files
    };
    let mut clips = Vec::new();
    let mut total = 0;
    let bar = progress(files.len(), "loading");
    for file in &files {
        if max_frames.is_some_and(|limit| total >= limit) {
            break;
        }
        let mut clip = motion::load_bvh(file)?;
        if let Some(limit) = max_frames {
            clip.truncate(limit - total);
        }
        total += clip.frames.len();
        clips.push(clip);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(clips)
}

fn progress(length: usize, what: &str) -> indicatif::ProgressBar {
    let template = format!("{what} {{bar:40}} {{pos}}/{{len}} {{msg}} {{elapsed}}");
    indicatif::ProgressBar::new(length as u64).with_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    )
}

/// A per-clip seed that differs between clips and seeds (SplitMix64 of both).
fn clip_seed(seed: u64, clip: usize) -> u64 {
    let mut z = seed ^ (clip as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Runs the methods named in `methods` (looked up with [`smooth::by_name`]) on every clip with one noise draw
/// per clip and pools the metrics frame-weighted; clips run on `threads` threads, each with its own smoothers.
pub fn evaluate(
    clips: &[Clip],
    methods: &[String],
    profile: Profile,
    seed: u64,
    show_progress: bool,
    threads: usize,
) -> Result<Vec<MethodReport>> {
    let build = || build_named(methods, seed);
    evaluate_smoothers(clips, &build, profile, seed, show_progress, threads)
}

/// [`evaluate`] for smoothers built by the caller (e.g. a tuning grid): `build` is called once per thread. The name
/// `clean` feeds the ground truth.
pub fn evaluate_smoothers(
    clips: &[Clip],
    build: &(dyn Fn() -> Result<Methods> + Sync),
    profile: Profile,
    seed: u64,
    show_progress: bool,
    threads: usize,
) -> Result<Vec<MethodReport>> {
    let described = build()?;
    let bar = if show_progress {
        progress(clips.len(), "evaluating")
    } else {
        indicatif::ProgressBar::hidden()
    };
    let work = |k: usize, clip: &Clip, methods: &mut Methods| -> Result<Vec<MethodSums>> {
        let noisy = profile.corrupt(&clip.frames, clip_seed(seed, k));
        let mut per_method = Vec::with_capacity(methods.len());
        let mut outputs = Vec::new();
        for (name, smoother) in methods.iter_mut() {
            let input = if name == "clean" {
                &clip.frames
            } else {
                &noisy
            };
            let mut sums = MethodSums::default();
            outputs.clear();
            let started = Instant::now();
            smoother.reset();
            for pose in input {
                smoother.push(pose, &mut outputs);
            }
            smoother.flush(&mut outputs);
            sums.seconds = started.elapsed().as_secs_f64();
            sums.frames = input.len();
            if outputs.len() != input.len()
                || outputs.iter().enumerate().any(|(i, f)| f.index != i as u64)
            {
                bail!(
                    "method `{name}` returned {} frames for the {} of clip {}, or out of order",
                    outputs.len(),
                    input.len(),
                    clip.name
                );
            }
            let predicted: Vec<Pose> = outputs.iter().map(|f| f.pose).collect();
            sums.sums.add_clip(&predicted, &clip.frames);
            for (frame, truth) in outputs.iter().zip(&clip.frames) {
                sums.covariance.add(frame, truth);
            }
            per_method.push(sums);
        }
        Ok(per_method)
    };
    let per_clip = parallel_map(clips, threads, build, &work, &bar)?;
    bar.finish_and_clear();
    let mut totals = vec![MethodSums::default(); described.len()];
    for clip in &per_clip {
        for (total, sums) in totals.iter_mut().zip(clip) {
            total.merge(sums);
        }
    }
    Ok(described
        .iter()
        .zip(&totals)
        .map(|((name, smoother), total)| {
            let m: Metrics = total.sums.means();
            let lookahead = smoother.lookahead_frames();
            MethodReport {
                name: name.clone(),
                setting: if name == "clean" {
                    "ground truth".into()
                } else {
                    smoother.name()
                },
                lookahead_frames: (lookahead != WHOLE_STREAM).then_some(lookahead),
                mpjpe_mm: m.mpjpe * 1e3,
                pa_mpjpe_mm: m.pa_mpjpe * 1e3,
                rr_mpjpe_mm: m.rr_mpjpe * 1e3,
                mean_accel: m.mean_accel,
                mean_jerk: m.mean_jerk,
                accel_error_mm: m.accel_error * 1e3,
                bone_mae_mm: m.bone_mae * 1e3,
                bone_std_mm: m.bone_std * 1e3,
                ms_per_frame: total.seconds * 1e3 / total.frames.max(1) as f64,
                covariance: total.covariance.report(),
            }
        })
        .collect())
}

/// One method's row of a ground-truth-free report.
#[derive(Serialize, Clone)]
pub struct GtFreeMethodReport {
    pub name: String,
    pub setting: String,
    pub lookahead_frames: Option<usize>,
    /// Per bone, the standard deviation of its length over time, averaged over bones.
    pub bone_std_mm: f64,
    /// m/frame² at the file's rate.
    pub mean_accel: f64,
    /// m/frame³ at the file's rate.
    pub mean_jerk: f64,
    /// Mean distance from the raw estimate.
    pub raw_deviation_mm: f64,
    pub raw_deviation_p95_mm: f64,
    pub ms_per_frame: f64,
}

#[derive(Serialize)]
struct GtFreeFileReport {
    file: String,
    fps: f64,
    frames: usize,
    /// Frames with a pose, and the stretches of consecutive poses they form (each smoothed from a fresh state).
    frames_with_pose: usize,
    stretches: usize,
    methods: Vec<GtFreeMethodReport>,
}

#[derive(Serialize)]
struct GtFreeReport {
    /// "joints": real video without ground truth; accelerations per frame at each file's own rate.
    mode: &'static str,
    files: usize,
    frames_with_pose: usize,
    threads: usize,
    /// Pooled over every file, frame-weighted.
    methods: Vec<GtFreeMethodReport>,
    per_file: Vec<GtFreeFileReport>,
}

/// `esfp eval --joints`: every method on the raw estimates of real videos, at their own frame rate and in the
/// human frame, each stretch of consecutive poses from a fresh state (as `esfp run` smooths them).
fn run_joints(args: &EvalArgs) -> Result<()> {
    use esfp::metrics::{GtFreeMetrics, GtFreeSums};
    struct Stretch {
        file: usize,
        frames: Vec<Pose>,
    }
    let mut stretches = Vec::new();
    let mut files = Vec::new();
    for (f, path) in args.joints.iter().enumerate() {
        let motion = esfp::pipeline::Motion::from_joints_file(path)
            .with_context(|| format!("cannot read the joint file {}", path.display()))?;
        let mut current = Vec::new();
        let mut with_pose = 0;
        let mut count = 0;
        for frame in motion.frames.iter().chain(std::iter::once(&None)) {
            match frame {
                Some(frame) => {
                    current.push(frame.joints_in_human);
                    with_pose += 1;
                }
                None if !current.is_empty() => {
                    stretches.push(Stretch {
                        file: f,
                        frames: std::mem::take(&mut current),
                    });
                    count += 1;
                }
                None => {}
            }
        }
        if with_pose == 0 {
            bail!("{}: no frame holds a pose", path.display());
        }
        files.push((
            path.clone(),
            motion.fps,
            motion.frames.len(),
            with_pose,
            count,
        ));
    }
    let threads = thread_count(args.threads);
    let build = || build_named(&args.methods, args.seed);
    let described = build()?;
    let bar = progress(stretches.len(), "evaluating");
    let work =
        |_: usize, stretch: &Stretch, methods: &mut Methods| -> Result<Vec<(GtFreeSums, f64)>> {
            let mut per_method = Vec::with_capacity(methods.len());
            for (_, smoother) in methods.iter_mut() {
                let started = Instant::now();
                let out = smooth::smooth_clip(smoother.as_mut(), &stretch.frames);
                let seconds = started.elapsed().as_secs_f64();
                let predicted: Vec<Pose> = out.iter().map(|f| f.pose).collect();
                let mut sums = GtFreeSums::default();
                sums.add_clip(&predicted, &stretch.frames);
                per_method.push((sums, seconds));
            }
            Ok(per_method)
        };
    let results = parallel_map(&stretches, threads, &build, &work, &bar)?;
    bar.finish_and_clear();
    let rows = |pick: &dyn Fn(usize) -> bool| -> Vec<GtFreeMethodReport> {
        described
            .iter()
            .enumerate()
            .map(|(m, (name, smoother))| {
                let mut sums = GtFreeSums::default();
                let (mut seconds, mut frames) = (0.0, 0usize);
                for (stretch, result) in stretches.iter().zip(&results) {
                    if pick(stretch.file) {
                        sums.merge(&result[m].0);
                        seconds += result[m].1;
                        frames += stretch.frames.len();
                    }
                }
                let g: GtFreeMetrics = sums.means();
                let lookahead = smoother.lookahead_frames();
                GtFreeMethodReport {
                    name: name.clone(),
                    setting: smoother.name(),
                    lookahead_frames: (lookahead != WHOLE_STREAM).then_some(lookahead),
                    bone_std_mm: g.bone_std * 1e3,
                    mean_accel: g.mean_accel,
                    mean_jerk: g.mean_jerk,
                    raw_deviation_mm: g.raw_deviation * 1e3,
                    raw_deviation_p95_mm: g.raw_deviation_p95 * 1e3,
                    ms_per_frame: seconds * 1e3 / frames.max(1) as f64,
                }
            })
            .collect()
    };
    let per_file: Vec<GtFreeFileReport> = files
        .iter()
        .enumerate()
        .map(
            |(f, (path, fps, frames, with_pose, count))| GtFreeFileReport {
                file: path.display().to_string(),
                fps: *fps,
                frames: *frames,
                frames_with_pose: *with_pose,
                stretches: *count,
                methods: rows(&|file| file == f),
            },
        )
        .collect();
    let report = GtFreeReport {
        mode: "joints",
        files: files.len(),
        frames_with_pose: files.iter().map(|f| f.3).sum(),
        threads,
        methods: rows(&|_| true),
        per_file,
    };
    std::fs::write(&args.json, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", args.json.display()))?;
    let mut table = format!(
        "Real video without ground truth: {} files, {} frames with a pose, {threads} threads. MeanAccel m/frame², \
         MeanJerk m/frame³ at each file's rate.\n\n| file | method | BoneStd (mm) | MeanAccel | MeanJerk | \
         raw dev (mm) | raw dev p95 (mm) |\n| --- | --- | --- | --- | --- | --- | --- |\n",
        report.files, report.frames_with_pose
    );
    let all = ("all".to_string(), &report.methods);
    for (file, methods) in report
        .per_file
        .iter()
        .map(|f| (f.file.clone(), &f.methods))
        .chain(std::iter::once(all))
    {
        let short = std::path::Path::new(&file)
            .file_name()
            .map_or(file.clone(), |n| n.to_string_lossy().into_owned());
        for m in methods {
            table.push_str(&format!(
                "| {short} | {} | {:.2} | {:.5} | {:.5} | {:.2} | {:.2} |\n",
                m.name,
                m.bone_std_mm,
                m.mean_accel,
                m.mean_jerk,
                m.raw_deviation_mm,
                m.raw_deviation_p95_mm
            ));
        }
    }
    print!("{table}");
    if let Some(path) = &args.markdown {
        std::fs::write(path, &table).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn markdown(report: &Report) -> String {
    let mut text = format!(
        "Profile `{}`, {} clips, {} frames at {} fps, seed {}. MeanAccel in m/frame², MeanJerk in m/frame³, \
         accel error in mm/frame².\n\n",
        report.profile, report.clips, report.frames, report.fps, report.seed
    );
    text.push_str(
        "| method | look-ahead | MPJPE (mm) | PA-MPJPE (mm) | RR-MPJPE (mm) | MeanAccel | MeanJerk | accel err | \
         BoneMAE (mm) | BoneStd (mm) | ms/frame |\n",
    );
    text.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for m in &report.methods {
        let lookahead = m
            .lookahead_frames
            .map_or("clip".to_string(), |l| l.to_string());
        text.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:.4} | {:.4} | {:.2} | {:.2} | {:.2} | {:.4} |\n",
            m.name,
            lookahead,
            m.mpjpe_mm,
            m.pa_mpjpe_mm,
            m.rr_mpjpe_mm,
            m.mean_accel,
            m.mean_jerk,
            m.accel_error_mm,
            m.bone_mae_mm,
            m.bone_std_mm,
            m.ms_per_frame
        ));
    }
    let settings: Vec<String> = report
        .methods
        .iter()
        .map(|m| format!("`{}`: {}", m.name, m.setting))
        .collect();
    text.push_str(&format!("\nSettings: {}.\n", settings.join("; ")));
    for m in &report.methods {
        if let Some(c) = &m.covariance {
            text.push_str(&format!(
                "Covariance of `{}`: coverage 1σ {:.3} / 2σ {:.3} / 3σ {:.3} (calibrated: 0.199 / 0.739 / 0.971), \
                 95 % coverage {:.3}, mean NLL {:.2} nats/joint.\n",
                m.name, c.coverage_1sigma, c.coverage_2sigma, c.coverage_3sigma, c.coverage_95, c.mean_nll
            ));
        }
    }
    text
}

/// Pixel-font bar charts with the `image` crate: one panel per metric, one horizontal bar per method.
mod plot {
    use std::path::Path;

    use anyhow::{Context, Result};
    use image::{Rgb, RgbImage};

    use super::MethodReport;

    /// 3×5 glyphs, one row of three bits per line, top first.
    fn glyph(c: char) -> [u8; 5] {
        match c.to_ascii_uppercase() {
            'A' => [2, 5, 7, 5, 5],
            'B' => [6, 5, 6, 5, 6],
            'C' => [3, 4, 4, 4, 3],
            'D' => [6, 5, 5, 5, 6],
            'E' => [7, 4, 6, 4, 7],
            'F' => [7, 4, 6, 4, 4],
            'G' => [3, 4, 5, 5, 3],
            'H' => [5, 5, 7, 5, 5],
            'I' => [7, 2, 2, 2, 7],
            'J' => [1, 1, 1, 5, 2],
            'K' => [5, 5, 6, 5, 5],
            'L' => [4, 4, 4, 4, 7],
            'M' => [5, 7, 7, 5, 5],
            'N' => [6, 5, 5, 5, 5],
            'O' => [2, 5, 5, 5, 2],
            'P' => [6, 5, 6, 4, 4],
            'Q' => [2, 5, 5, 6, 3],
            'R' => [6, 5, 6, 5, 5],
            'S' => [3, 4, 2, 1, 6],
            'T' => [7, 2, 2, 2, 2],
            'U' => [5, 5, 5, 5, 7],
            'V' => [5, 5, 5, 5, 2],
            'W' => [5, 5, 7, 7, 5],
            'X' => [5, 5, 2, 5, 5],
            'Y' => [5, 5, 2, 2, 2],
            'Z' => [7, 1, 2, 4, 7],
            '0' => [7, 5, 5, 5, 7],
            '1' => [2, 6, 2, 2, 7],
            '2' => [6, 1, 2, 4, 7],
            '3' => [6, 1, 2, 1, 6],
            '4' => [5, 5, 7, 1, 1],
            '5' => [7, 4, 6, 1, 6],
            '6' => [3, 4, 7, 5, 7],
            '7' => [7, 1, 1, 2, 2],
            '8' => [7, 5, 7, 5, 7],
            '9' => [7, 5, 7, 1, 6],
            '-' => [0, 0, 7, 0, 0],
            '.' => [0, 0, 0, 0, 2],
            ',' => [0, 0, 0, 2, 4],
            '(' => [1, 2, 2, 2, 1],
            ')' => [4, 2, 2, 2, 4],
            '/' => [1, 1, 2, 4, 4],
            '_' => [0, 0, 0, 0, 7],
            ':' => [0, 2, 0, 2, 0],
            _ => [0, 0, 0, 0, 0],
        }
    }

    const SCALE: u32 = 2;
    const CHAR_W: u32 = 4 * SCALE;

    fn text(image: &mut RgbImage, x: u32, y: u32, content: &str, color: Rgb<u8>) {
        for (i, c) in content.chars().enumerate() {
            let rows = glyph(c);
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..3u32 {
                    if bits & (4 >> col) != 0 {
                        for dy in 0..SCALE {
                            for dx in 0..SCALE {
                                let px = x + i as u32 * CHAR_W + col * SCALE + dx;
                                let py = y + r as u32 * SCALE + dy;
                                if px < image.width() && py < image.height() {
                                    image.put_pixel(px, py, color);
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    fn fill(image: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, color: Rgb<u8>) {
        for py in y..(y + h).min(image.height()) {
            for px in x..(x + w).min(image.width()) {
                image.put_pixel(px, py, color);
            }
        }
    }

    const PALETTE: [Rgb<u8>; 8] = [
        Rgb([90, 90, 90]),
        Rgb([214, 39, 40]),
        Rgb([31, 119, 180]),
        Rgb([44, 160, 44]),
        Rgb([148, 103, 189]),
        Rgb([255, 127, 14]),
        Rgb([140, 86, 75]),
        Rgb([23, 190, 207]),
    ];

    pub fn draw(methods: &[MethodReport], title: &str, path: &Path) -> Result<()> {
        let panels: [(&str, fn(&MethodReport) -> f64); 6] = [
            ("MPJPE (mm)", |m| m.mpjpe_mm),
            ("PA-MPJPE (mm)", |m| m.pa_mpjpe_mm),
            ("RR-MPJPE (mm)", |m| m.rr_mpjpe_mm),
            ("accel error (mm/frame2)", |m| m.accel_error_mm),
            ("BoneMAE (mm)", |m| m.bone_mae_mm),
            ("BoneStdDev (mm)", |m| m.bone_std_mm),
        ];
        let label_w = 12 * CHAR_W;
        let bar_w = 260;
        let row_h = 16;
        let panel_w = label_w + bar_w + 9 * CHAR_W + 20;
        let panel_h = 30 + row_h * methods.len() as u32 + 10;
        let columns = 2;
        let rows = panels.len().div_ceil(columns) as u32;
        let width = panel_w * columns as u32 + 20;
        let height = 40 + panel_h * rows + 10;
        let mut image = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
        let ink = Rgb([20, 20, 20]);
        text(&mut image, 10, 12, title, ink);
        for (p, (label, value)) in panels.iter().enumerate() {
            let x0 = 10 + (p % columns) as u32 * panel_w;
            let y0 = 40 + (p / columns) as u32 * panel_h;
            text(&mut image, x0, y0 + 6, label, ink);
            let values: Vec<f64> = methods.iter().map(value).collect();
            // Scale to 1.5 × the noisy input where there is one, so that one diverging method does not squash
            // the rest; longer bars are cut at the edge and their printed value keeps the truth.
            let largest = values
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            let noisy_cap = methods
                .iter()
                .zip(&values)
                .find(|(m, _)| m.name == "noisy")
                .map(|(_, v)| 1.5 * v);
            let top = noisy_cap.map_or(largest, |cap| largest.min(cap)).max(1e-12);
            for (k, (method, v)) in methods.iter().zip(&values).enumerate() {
                let y = y0 + 26 + k as u32 * row_h;
                text(&mut image, x0, y + 2, &method.name, ink);
                let length = if v.is_finite() {
                    (v.min(top) / top * bar_w as f64).round() as u32
                } else {
                    0
                };
                fill(
                    &mut image,
                    x0 + label_w,
                    y,
                    length.max(1),
                    row_h - 4,
                    PALETTE[k % PALETTE.len()],
                );
                text(
                    &mut image,
                    x0 + label_w + length + 4,
                    y + 2,
                    &format!("{v:.1}"),
                    ink,
                );
            }
        }
        image
            .save(path)
            .with_context(|| format!("cannot write {}", path.display()))
    }
}
