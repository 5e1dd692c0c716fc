//! The smoothing benchmark behind `esfp eval`: every requested method on the same clips with the same noise draw,
//! in one run, pooled frame-weighted with the definitions of [`crate::metrics`]; the calibration of reported
//! covariances; the tuning search of the classical smoothers; and the ground-truth-free variant on real video
//! (joint files from `esfp estimate`).
//!
//! Clips run on several threads, each with its own smoothers; results are gathered in clip order, so every number
//! but the timings is the same for any thread count. Each clip gets its own noise seed ([`clip_seed`]), derived
//! from the run's seed and the clip's position.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::{GtFreeMetrics, GtFreeSums, MetricSums, Metrics};
use crate::filter::CoverageSums;
use crate::motion::{self, Clip, MotionError, TARGET_FPS, dataset::Split};
use crate::noise::Profile;
use crate::pipeline::{Motion, PipelineError};
use crate::record::report::MethodRow;
use crate::skeleton::{JOINT_COUNT, Pose, joint};
use crate::smooth::{self, SmoothError, SmoothedFrame, Smoother, WHOLE_STREAM};

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchmarkError {
    /// A motion file or the split's data could not be loaded.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// A method name the registry cannot build.
    #[error(transparent)]
    Smoother(#[from] SmoothError),
    /// The clips (after `max_frames`) hold no frame.
    #[error("no frames to evaluate")]
    NoFrames,
    /// No clip (or stretch of frames with a pose) is long enough for every measure to be defined.
    #[error(
        "too short to evaluate: the longest clip, or stretch of frames with a pose, has {longest} frame(s) (motion \
         files are resampled to 30 fps); the acceleration and jerk need at least {needed} in a row"
    )]
    TooShort {
        /// Frames of the longest clip or stretch.
        longest: usize,
        /// [`MIN_CLIP_FRAMES`].
        needed: usize,
    },
    /// A smoother broke its contract: not one output per input, in order.
    #[error(
        "method `{method}` returned {returned} frames for the {expected} of clip {clip}, or out of order"
    )]
    MethodOutput {
        /// The method's name.
        method: String,
        /// The clip's name.
        clip: String,
        /// Frames it emitted.
        returned: usize,
        /// Frames it was fed.
        expected: usize,
    },
    /// `--tune` names a method without a tuning grid.
    #[error("--tune takes one-euro or kalman, not `{method}`")]
    NoTuningGrid {
        /// The method as given.
        method: String,
    },
    /// A joint file of the ground-truth-free benchmark could not be read (the cause names the file).
    #[error("cannot read the joint file: {source}")]
    JointsFile {
        /// The joint file.
        path: PathBuf,
        /// Why.
        source: PipelineError,
    },
    /// A joint file without a single pose.
    #[error("{}: no frame holds a pose", path.display())]
    NoPose {
        /// The joint file.
        path: PathBuf,
    },
    /// A joint file of `--outputs` could not be written.
    #[error("cannot write the evaluated trajectories: {source}")]
    Outputs {
        /// Why (the cause names the file).
        source: crate::estimate::joints_file::JointsFileError,
    },
    /// An evaluation thread panicked (a bug in a smoother).
    #[error("an evaluation thread panicked")]
    ThreadPanicked,
}

/// The fewest consecutive frames for which every measure of a report is defined: the jerk is a third difference.
pub const MIN_CLIP_FRAMES: usize = 4;

/// [`BenchmarkError::TooShort`] unless the longest of `lengths` (frames) reaches [`MIN_CLIP_FRAMES`].
fn long_enough(lengths: impl Iterator<Item = usize>) -> Result<(), BenchmarkError> {
    let longest = lengths.max().unwrap_or(0);
    if longest < MIN_CLIP_FRAMES {
        return Err(BenchmarkError::TooShort {
            longest,
            needed: MIN_CLIP_FRAMES,
        });
    }
    Ok(())
}

/// One method's row of the report.
#[derive(Serialize, Clone, Debug)]
pub struct MethodReport {
    /// The name the method was asked for by (`clean`, `noisy`, a registry name, a tuning label).
    pub name: String,
    /// The method's full setting.
    pub setting: String,
    /// Future frames needed; null for offline methods that need the whole clip.
    pub lookahead_frames: Option<usize>,
    /// MPJPE, mm.
    pub mpjpe_mm: f64,
    /// PA-MPJPE, mm.
    pub pa_mpjpe_mm: f64,
    /// Pelvis-relative MPJPE, mm.
    pub rr_mpjpe_mm: f64,
    /// m/frame² at `fps`.
    pub mean_accel: f64,
    /// m/frame³ at `fps`.
    pub mean_jerk: f64,
    /// mm/frame² at `fps`.
    pub accel_error_mm: f64,
    /// BoneMAE, mm.
    pub bone_mae_mm: f64,
    /// BoneStdDev, mm.
    pub bone_std_mm: f64,
    /// Wall time of the method per frame, ms (the thread's own; other threads run beside it).
    pub ms_per_frame: f64,
    /// Calibration of the reported covariance, for methods that give one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub covariance: Option<CovarianceReport>,
}

/// The report of one benchmark run (the JSON of `esfp eval`).
#[derive(Serialize, Clone, Debug)]
pub struct BenchmarkReport {
    /// Frame rate of every clip, frames/s.
    pub fps: f64,
    /// Frames over all clips.
    pub frames: usize,
    /// Clips evaluated.
    pub clips: usize,
    /// The noise profile's name.
    pub profile: &'static str,
    /// Seed of the noise draw and of randomised methods.
    pub seed: u64,
    /// Threads that evaluated clips in parallel.
    pub threads: usize,
    /// One row per method, in the order asked.
    pub methods: Vec<MethodReport>,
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
    /// Fraction of joints inside the 1σ ellipsoid (calibrated 3-D Gaussian: 0.199).
    pub coverage_1sigma: f64,
    /// Fraction of joints inside the 2σ ellipsoid (calibrated: 0.739).
    pub coverage_2sigma: f64,
    /// Fraction of joints inside the 3σ ellipsoid (calibrated: 0.971).
    pub coverage_3sigma: f64,
    /// Frames that carried a covariance.
    pub frames: usize,
    /// The factor on every covariance that would put exactly a calibrated Gaussian's 73.9 % inside 2σ here:
    /// the 73.9 % quantile of the squared Mahalanobis distances over 4.
    pub scale_for_2sigma: f64,
    /// The retargeter's uncertainty measure per frame — the largest covariance trace over the right shoulder,
    /// elbow, wrist and hand, m² — at its median: the distribution the slow/hold thresholds are derived from.
    pub right_arm_trace_p50_m2: f64,
    /// The same at its 99th percentile, m².
    pub right_arm_trace_p99_m2: f64,
    /// The same at its 99.9th percentile, m².
    pub right_arm_trace_p999_m2: f64,
}

/// Running sums behind [`CovarianceReport`], poolable over clips.
#[derive(Default, Clone, Debug)]
pub struct CovarianceSums {
    inside: f64,
    nll: f64,
    joints: f64,
    frames: usize,
    shells: CoverageSums,
    squared_mahalanobis: Vec<f32>,
    right_arm_traces: Vec<f32>,
}

/// The joints whose worst covariance trace the retargeter reads for the right arm.
const RIGHT_ARM: [usize; 4] = [
    joint::RIGHT_SHOULDER,
    joint::RIGHT_ELBOW,
    joint::RIGHT_WRIST,
    joint::RIGHT_HAND,
];

/// The value at quantile `q` (0..1) of `values` (nearest rank below); NaN when empty.
fn quantile(values: &[f32], q: f64) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f32::total_cmp);
    let at = ((sorted.len() as f64 * q) as usize).min(sorted.len().saturating_sub(1));
    sorted.get(at).map_or(f64::NAN, |v| f64::from(*v))
}

/// χ² quantile of 3 degrees of freedom at 0.95.
const CHI2_3_95: f64 = 7.814_727_903_251_178;

impl CovarianceSums {
    /// Adds one smoothed frame against its ground truth; a frame without a covariance is skipped, as is a joint
    /// whose covariance is singular.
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

    /// Pools another set of sums into this one.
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

    /// The calibration report; `None` when no frame carried a covariance.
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
pub type Methods = Vec<(String, Box<dyn Smoother>)>;

/// Threads for a requested count, or one per core.
pub fn thread_count(requested: Option<usize>) -> usize {
    requested
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
}

/// Runs `work` on every item on up to `threads` threads, each with its own smoothers from `build`, and returns the
/// results in item order, so that pooled sums do not depend on scheduling.
fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    build: &(dyn Fn() -> Result<Methods, BenchmarkError> + Sync),
    work: &(dyn Fn(usize, &T, &mut Methods) -> Result<R, BenchmarkError> + Sync),
    bar: &indicatif::ProgressBar,
) -> Result<Vec<R>, BenchmarkError> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let threads = threads.clamp(1, items.len().max(1));
    let chunks: Vec<Result<Vec<(usize, R)>, BenchmarkError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| -> Result<Vec<(usize, R)>, BenchmarkError> {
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
            .map(|h| h.join().unwrap_or(Err(BenchmarkError::ThreadPanicked)))
            .collect()
    });
    let mut all = Vec::with_capacity(items.len());
    for chunk in chunks {
        all.extend(chunk?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, r)| r).collect())
}

/// Builds the smoothers named in `methods` with [`smooth::by_name`] (names trimmed).
pub fn build_named(methods: &[String], seed: u64) -> Result<Methods, BenchmarkError> {
    methods
        .iter()
        .map(|name| {
            let name = name.trim().to_string();
            let smoother = smooth::by_name(&name, seed)?;
            Ok((name, smoother))
        })
        .collect()
}

/// A per-clip seed that differs between clips and seeds (SplitMix64 of both).
pub fn clip_seed(seed: u64, clip: usize) -> u64 {
    let mut z = seed ^ (clip as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The look-ahead as reports write it: `None` for a method that needs the whole stream.
fn reported_lookahead(smoother: &dyn Smoother) -> Option<usize> {
    let lookahead = smoother.lookahead_frames();
    (lookahead != WHOLE_STREAM).then_some(lookahead)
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
) -> Result<Vec<MethodReport>, BenchmarkError> {
    let build = || build_named(methods, seed);
    evaluate_smoothers(clips, &build, profile, seed, show_progress, threads, None)
}

/// [`evaluate`] for smoothers built by the caller (e.g. a tuning grid): `build` is called once per thread. The name
/// `clean` feeds the ground truth. With `outputs`, every clip's truth, noisy input and method outputs are also
/// written there as joint files ([`write_trajectories`]).
pub fn evaluate_smoothers(
    clips: &[Clip],
    build: &(dyn Fn() -> Result<Methods, BenchmarkError> + Sync),
    profile: Profile,
    seed: u64,
    show_progress: bool,
    threads: usize,
    outputs: Option<&Path>,
) -> Result<Vec<MethodReport>, BenchmarkError> {
    let described = build()?;
    let outputs_dir = outputs;
    let bar = crate::progress::bar(clips.len() as u64, "evaluating", show_progress);
    let work = |k: usize, clip: &Clip, methods: &mut Methods| {
        let noisy = profile.corrupt(&clip.frames, clip_seed(seed, k));
        let mut per_method = Vec::with_capacity(methods.len());
        let mut trajectories = Vec::new();
        for (name, smoother) in methods.iter_mut() {
            let input = if name == "clean" {
                &clip.frames
            } else {
                &noisy
            };
            let started = Instant::now();
            let outputs = smooth::smooth_clip(smoother.as_mut(), input);
            let mut sums = MethodSums {
                seconds: started.elapsed().as_secs_f64(),
                frames: input.len(),
                ..MethodSums::default()
            };
            if outputs.len() != input.len()
                || outputs.iter().enumerate().any(|(i, f)| f.index != i as u64)
            {
                return Err(BenchmarkError::MethodOutput {
                    method: name.clone(),
                    clip: clip.name.clone(),
                    returned: outputs.len(),
                    expected: input.len(),
                });
            }
            let predicted: Vec<Pose> = outputs.iter().map(|f| f.pose).collect();
            sums.sums.add_clip(&predicted, &clip.frames);
            for (frame, truth) in outputs.iter().zip(&clip.frames) {
                sums.covariance.add(frame, truth);
            }
            per_method.push(sums);
            if outputs_dir.is_some() {
                trajectories.push((name.clone(), outputs));
            }
        }
        if let Some(dir) = outputs_dir {
            write_trajectories(
                &dir.join(trajectory_folder(k, &clip.name)),
                clip,
                &noisy,
                &trajectories,
            )?;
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
            MethodReport {
                name: name.clone(),
                setting: if name == "clean" {
                    "ground truth".into()
                } else {
                    smoother.name()
                },
                lookahead_frames: reported_lookahead(smoother.as_ref()),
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

/// `name` with anything but letters, digits, `-`, `_` and `.` replaced and no leading dot, so that it names a file
/// inside its folder and nothing else.
fn file_safe(name: &str) -> String {
    let safe: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    safe.trim_start_matches('.').to_string()
}

/// The folder of clip `k`'s trajectories: its position (so two clips never share one) and its name.
pub fn trajectory_folder(k: usize, clip_name: &str) -> String {
    format!("{k:03}_{}", file_safe(clip_name))
}

/// Writes one clip's ground truth (`truth.json`), the noisy input the methods saw (`noisy.json`) and each method's
/// output (`<method>.json`, with its covariance when it gives one) into `dir` as joint files at the clip's 30 fps.
/// The clip's frame is the performer's, so the joints are written as a camera standing at its origin would see
/// them (`human_from_camera`'s inverse): `esfp eval --joints`, `esfp run --joints` and
/// `pipeline::Motion::from_joints_file` read back exactly the poses that were evaluated.
pub fn write_trajectories(
    dir: &Path,
    clip: &Clip,
    noisy: &[Pose],
    methods: &[(String, Vec<SmoothedFrame>)],
) -> Result<(), BenchmarkError> {
    use crate::estimate::joints_file::{self, JointsFile, JointsFileError, JointsMeta};
    use crate::estimate::{EstimatedFrame, PoseEstimate};
    let camera_from_human = crate::pipeline::human_from_camera().transpose();
    std::fs::create_dir_all(dir).map_err(|e| BenchmarkError::Outputs {
        source: JointsFileError::Io {
            path: dir.to_path_buf(),
            message: e.to_string(),
        },
    })?;
    let write = |name: &str,
                 frames: &mut dyn Iterator<
        Item = (Pose, Option<&[nalgebra::Matrix3<f64>; JOINT_COUNT]>),
    >| {
        let file = JointsFile {
            meta: JointsMeta {
                fps: Some(TARGET_FPS),
                source: Some(format!("esfp eval: {} ({name})", clip.name)),
            },
            frames: frames
                .enumerate()
                .map(|(i, (pose, covariance))| EstimatedFrame {
                    index: i as u64,
                    time_s: i as f64 / TARGET_FPS,
                    pose: Some(PoseEstimate {
                        joints_in_camera: pose.map(|j| camera_from_human * j),
                        visibility: [1.0; JOINT_COUNT],
                        joints_in_image_px: None,
                        score: 1.0,
                        covariance_in_camera_m2: covariance.map(|c| {
                            Box::new(
                                c.map(|c| camera_from_human * c * camera_from_human.transpose()),
                            )
                        }),
                    }),
                })
                .collect(),
        };
        joints_file::write(dir.join(format!("{name}.json")), &file)
            .map_err(|source| BenchmarkError::Outputs { source })
    };
    write("truth", &mut clip.frames.iter().map(|p| (*p, None)))?;
    write("noisy", &mut noisy.iter().map(|p| (*p, None)))?;
    for (name, frames) in methods {
        write(
            &file_safe(name),
            &mut frames.iter().map(|f| (f.pose, f.covariance.as_deref())),
        )?;
    }
    Ok(())
}

/// What a benchmark run evaluates.
#[derive(Clone, Debug)]
pub struct BenchmarkRequest {
    /// BVH files or folders; empty: the `split`.
    pub clips: Vec<PathBuf>,
    /// The dataset split used when `clips` is empty (and `demo` alone is not asked for).
    pub split: Split,
    /// Add the built-in demo motion; alone (no `clips`) it replaces the split.
    pub demo: bool,
    /// At most this many frames over all loaded clips (clips in order, the last one cut).
    pub max_frames: Option<usize>,
    /// The noise profile.
    pub profile: Profile,
    /// Method names; `clean` is the ground truth, `noisy` the corrupted input.
    pub methods: Vec<String>,
    /// Seed of the noise draw and of randomised methods.
    pub seed: u64,
    /// Threads (`None`: one per core).
    pub threads: Option<usize>,
    /// Progress bars on stderr.
    pub show_progress: bool,
    /// Also write every clip's trajectories here ([`write_trajectories`]).
    pub outputs: Option<PathBuf>,
}

/// Loads what `request` names and evaluates every method on it: the report of `esfp eval`.
pub fn run_benchmark(request: &BenchmarkRequest) -> Result<BenchmarkReport, BenchmarkError> {
    let mut clips = if request.demo && request.clips.is_empty() {
        Vec::new()
    } else {
        motion::dataset::load_clips(
            &request.clips,
            request.split,
            request.max_frames,
            request.show_progress,
        )?
    };
    if request.demo {
        clips.push(motion::procedural::demo_clip());
        // The demo comes last, so the frame budget applies to it as to the clip that ends a split.
        if let Some(budget) = request.max_frames {
            let mut left = budget;
            clips.retain_mut(|clip| {
                clip.frames.truncate(left);
                left -= clip.frames.len();
                !clip.frames.is_empty()
            });
        }
    }
    let frames: usize = clips.iter().map(|c| c.frames.len()).sum();
    if frames == 0 {
        return Err(BenchmarkError::NoFrames);
    }
    long_enough(clips.iter().map(|c| c.frames.len()))?;
    let threads = thread_count(request.threads);
    let build = || build_named(&request.methods, request.seed);
    let methods = evaluate_smoothers(
        &clips,
        &build,
        request.profile,
        request.seed,
        request.show_progress,
        threads,
        request.outputs.as_deref(),
    )?;
    Ok(BenchmarkReport {
        fps: TARGET_FPS,
        frames,
        clips: clips.len(),
        profile: request.profile.name(),
        seed: request.seed,
        threads,
        methods,
    })
}

impl BenchmarkReport {
    /// The report as a markdown table, with each method's setting and covariance calibration below it.
    pub fn markdown(&self) -> String {
        let mut text = format!(
            "Profile `{}`, {} clips, {} frames at {} fps, seed {}. MeanAccel in m/frame², MeanJerk in m/frame³, \
             accel error in mm/frame².\n\n",
            self.profile, self.clips, self.frames, self.fps, self.seed
        );
        text.push_str(
            "| method | look-ahead | MPJPE (mm) | PA-MPJPE (mm) | RR-MPJPE (mm) | MeanAccel | MeanJerk | accel err | \
             BoneMAE (mm) | BoneStd (mm) | ms/frame |\n",
        );
        text.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
        for m in &self.methods {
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
        let settings: Vec<String> = self
            .methods
            .iter()
            .map(|m| format!("`{}`: {}", m.name, m.setting))
            .collect();
        text.push_str(&format!("\nSettings: {}.\n", settings.join("; ")));
        for m in &self.methods {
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

    /// The chart's title: profile, clips and frames.
    pub fn chart_title(&self) -> String {
        format!(
            "{} profile, {} clips, {} frames at 30 fps",
            self.profile, self.clips, self.frames
        )
    }

    /// The rows of the report folder's comparison table (`record::report::write_comparison_report`).
    pub fn comparison_rows(&self) -> Vec<MethodRow> {
        self.methods
            .iter()
            .map(|m| MethodRow {
                method: m.name.clone(),
                metrics: vec![
                    ("MPJPE (mm)".into(), m.mpjpe_mm),
                    ("PA-MPJPE (mm)".into(), m.pa_mpjpe_mm),
                    ("accel error (mm/frame²)".into(), m.accel_error_mm),
                    ("bone std (mm)".into(), m.bone_std_mm),
                    ("ms/frame".into(), m.ms_per_frame),
                ],
            })
            .collect()
    }

    /// The report folder's title.
    pub fn comparison_title(&self) -> String {
        format!(
            "esfp eval, {} profile, {} frames",
            self.profile, self.frames
        )
    }
}

/// The tuning grid of `method` (`one-euro` or `kalman`), labelled by setting; `None` for any other method.
pub fn tuning_grid(method: &str) -> Option<Methods> {
    use crate::smooth::{kalman, one_euro};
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
        _ => return None,
    }
    Some(grid)
}

/// What a tuning search found.
#[derive(Clone, Debug)]
pub struct TuningResult {
    /// Every setting of the grid, best MPJPE first.
    pub settings: Vec<MethodReport>,
    /// Index into `settings` of the choice: the lowest accel error within [`TUNING_MPJPE_SLACK_MM`] of the best
    /// MPJPE.
    pub chosen: Option<usize>,
    /// Clips searched.
    pub clips: usize,
    /// Frames over those clips.
    pub frames: usize,
    /// Threads used.
    pub threads: usize,
}

/// MPJPE is flat near its optimum, so among the settings this close to the best the smoothest one is chosen, mm.
pub const TUNING_MPJPE_SLACK_MM: f64 = 1.0;

/// Searches the tuning grid of `method` on every 4th clip of what `request` names (its `methods` are ignored).
pub fn tune(request: &BenchmarkRequest, method: &str) -> Result<TuningResult, BenchmarkError> {
    if tuning_grid(method).is_none() {
        return Err(BenchmarkError::NoTuningGrid {
            method: method.to_string(),
        });
    }
    let clips: Vec<Clip> = motion::dataset::load_clips(
        &request.clips,
        request.split,
        request.max_frames,
        request.show_progress,
    )?
    .into_iter()
    .step_by(4)
    .collect();
    let build =
        || -> Result<Methods, BenchmarkError> { Ok(tuning_grid(method).unwrap_or_default()) };
    let frames: usize = clips.iter().map(|c| c.frames.len()).sum();
    let threads = thread_count(request.threads);
    let mut settings = evaluate_smoothers(
        &clips,
        &build,
        request.profile,
        request.seed,
        request.show_progress,
        threads,
        None,
    )?;
    settings.sort_by(|a, b| a.mpjpe_mm.total_cmp(&b.mpjpe_mm));
    let best = settings.first().map_or(f64::NAN, |r| r.mpjpe_mm);
    let chosen = settings
        .iter()
        .enumerate()
        .filter(|(_, r)| r.mpjpe_mm <= best + TUNING_MPJPE_SLACK_MM)
        .min_by(|a, b| a.1.accel_error_mm.total_cmp(&b.1.accel_error_mm))
        .map(|(k, _)| k);
    Ok(TuningResult {
        settings,
        chosen,
        clips: clips.len(),
        frames,
        threads,
    })
}

/// One method's row of a ground-truth-free report.
#[derive(Serialize, Clone, Debug)]
pub struct GtFreeMethodReport {
    /// The name the method was asked for by.
    pub name: String,
    /// The method's full setting.
    pub setting: String,
    /// Future frames needed; null for offline methods.
    pub lookahead_frames: Option<usize>,
    /// Per bone, the standard deviation of its length over time, averaged over bones, mm.
    pub bone_std_mm: f64,
    /// m/frame² at the file's rate.
    pub mean_accel: f64,
    /// m/frame³ at the file's rate.
    pub mean_jerk: f64,
    /// Mean distance from the raw estimate, mm.
    pub raw_deviation_mm: f64,
    /// 95th percentile of that distance, mm.
    pub raw_deviation_p95_mm: f64,
    /// Wall time per frame, ms.
    pub ms_per_frame: f64,
}

/// One joint file's part of a ground-truth-free report.
#[derive(Serialize, Clone, Debug)]
pub struct GtFreeFileReport {
    /// The joint file.
    pub file: String,
    /// Its frame rate, frames/s.
    pub fps: f64,
    /// Its frames, with and without a pose.
    pub frames: usize,
    /// Frames with a pose.
    pub frames_with_pose: usize,
    /// The stretches of consecutive poses they form (each smoothed from a fresh state).
    pub stretches: usize,
    /// One row per method, on this file alone.
    pub methods: Vec<GtFreeMethodReport>,
}

/// The report of `esfp eval --joints`.
#[derive(Serialize, Clone, Debug)]
pub struct GtFreeReport {
    /// "joints": real video without ground truth; accelerations per frame at each file's own rate.
    pub mode: &'static str,
    /// Joint files evaluated.
    pub files: usize,
    /// Frames with a pose over all files.
    pub frames_with_pose: usize,
    /// Threads used.
    pub threads: usize,
    /// Pooled over every file, frame-weighted.
    pub methods: Vec<GtFreeMethodReport>,
    /// Per file.
    pub per_file: Vec<GtFreeFileReport>,
}

/// A stretch of consecutive poses of one joint file.
struct Stretch {
    file: usize,
    /// The file's frame rate.
    fps: f64,
    frames: Vec<Pose>,
}

/// Every method on the raw estimates of real videos (joint files), at their own frame rate and in the human frame,
/// each stretch of consecutive poses from a fresh state (as `esfp run` smooths them).
pub fn evaluate_joints(
    paths: &[PathBuf],
    methods: &[String],
    seed: u64,
    threads: Option<usize>,
    show_progress: bool,
) -> Result<GtFreeReport, BenchmarkError> {
    let mut stretches = Vec::new();
    let mut files = Vec::new();
    for (f, path) in paths.iter().enumerate() {
        let motion =
            Motion::from_joints_file(path).map_err(|source| BenchmarkError::JointsFile {
                path: path.clone(),
                source,
            })?;
        let mut current = Vec::new();
        let (mut with_pose, mut count) = (0, 0);
        for frame in motion.frames.iter().chain(std::iter::once(&None)) {
            match frame {
                Some(frame) => {
                    current.push(frame.joints_in_human);
                    with_pose += 1;
                }
                None if !current.is_empty() => {
                    stretches.push(Stretch {
                        file: f,
                        fps: motion.fps,
                        frames: std::mem::take(&mut current),
                    });
                    count += 1;
                }
                None => {}
            }
        }
        if with_pose == 0 {
            return Err(BenchmarkError::NoPose { path: path.clone() });
        }
        files.push(GtFreeFileReport {
            file: path.display().to_string(),
            fps: motion.fps,
            frames: motion.frames.len(),
            frames_with_pose: with_pose,
            stretches: count,
            methods: Vec::new(),
        });
    }
    long_enough(stretches.iter().map(|s| s.frames.len()))?;
    let threads = thread_count(threads);
    let build = || build_named(methods, seed);
    let described = build()?;
    let bar = crate::progress::bar(stretches.len() as u64, "evaluating", show_progress);
    let work = |_: usize, stretch: &Stretch, methods: &mut Methods| {
        let mut per_method = Vec::with_capacity(methods.len());
        for (_, smoother) in methods.iter_mut() {
            let started = Instant::now();
            // At the file's rate, as a run would smooth it (a faster file is resampled: smooth::rate).
            let out = smooth::rate::smooth_clip_at(smoother.as_mut(), &stretch.frames, stretch.fps);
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
                GtFreeMethodReport {
                    name: name.clone(),
                    setting: smoother.name(),
                    lookahead_frames: reported_lookahead(smoother.as_ref()),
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
    for (f, file) in files.iter_mut().enumerate() {
        file.methods = rows(&|of| of == f);
    }
    Ok(GtFreeReport {
        mode: "joints",
        files: files.len(),
        frames_with_pose: files.iter().map(|f| f.frames_with_pose).sum(),
        threads,
        methods: rows(&|_| true),
        per_file: files,
    })
}

impl GtFreeReport {
    /// The report as one markdown table: every method per file, then pooled (`all`).
    pub fn markdown(&self) -> String {
        let mut table = format!(
            "Real video without ground truth: {} files, {} frames with a pose, {} threads. MeanAccel m/frame², \
             MeanJerk m/frame³ at each file's rate.\n\n| file | method | BoneStd (mm) | MeanAccel | MeanJerk | \
             raw dev (mm) | raw dev p95 (mm) |\n| --- | --- | --- | --- | --- | --- | --- |\n",
            self.files, self.frames_with_pose, self.threads
        );
        let all = ("all".to_string(), &self.methods);
        for (file, methods) in self
            .per_file
            .iter()
            .map(|f| (f.file.clone(), &f.methods))
            .chain(std::iter::once(all))
        {
            let short = Path::new(&file)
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
        table
    }
}
