//! A temporal filter that knows the estimator's noise: the empirical Wiener filter of each joint and axis.
//!
//! Contract: fed every model input frame in order ([`NoiseWiener::push`]), it estimates a frame from the
//! `2h + 1` inputs centred on it ([`NoiseWiener::estimate`], so it needs `h` frames of look-ahead) and fuses that
//! estimate with a smoother's Gaussian ([`NoiseWiener::fuse`]). Causal in the stream's sense: it uses only frames
//! that have arrived. The input's frame must have z up (the human frame); the camera's line of sight is horizontal.
//!
//! Why: a smoother that filters in time has to tell motion from noise by their statistics. A fixed filter
//! (Savitzky–Golay, or a network trained on many people) assumes one motion spectrum; the best linear filter for
//! *this* stream depends on how this person moves. Per joint and axis, with x the input and n its noise, the
//! least-squares filter of the offsets dₖ = xₜ₊ₖ − xₜ (taps summing to one) solves G h = m with
//! G = E[dₖ dₗ] — a statistic of the input alone, measured on the stream — and mₖ = E[dₖ (sₜ − xₜ)] = γₙ(k), the
//! noise's semivariogram, if the noise is independent of the motion. So the only thing the filter must be told is
//! the estimator's noise, which `noise::estimator` models (fitted to the estimator's real output); its
//! semivariogram is measured once by drawing that model on a still pose, through the same input median as the
//! smoother's. The noise is much larger along the camera's line of sight than across it, so the axes are that
//! line (the horizontal direction in which the input's second differences are largest: noise dominates them), the
//! horizontal axis across it and the vertical.
//!
//! Until the stream has shown enough, G leans on a prior (the noise's own offsets plus a motion of random speed and
//! acceleration), weighted as `prior_frames` frames of evidence. A fused Gaussian takes the filter's estimate with
//! its error variance σₙ² − mᵀh, weighted down where the input is rougher than the noise model allows
//! ([`NoiseWienerConfig::gate_onset`]): another estimator's noise, or a limb the estimator cannot see, is not
//! what the filter was told, and the smoother's own covariance stands there.

use std::collections::VecDeque;
use std::sync::OnceLock;

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;

use crate::noise::estimator::{self, EstimatorNoise};
use crate::skeleton::{JOINT_COUNT, Pose};

/// Settings of [`NoiseWiener`]: the model card's `noise_wiener` section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseWienerConfig {
    /// h: the filter sees the frames t − h ..= t + h (and needs h frames of look-ahead).
    pub half_window_frames: usize,
    /// Memory of the input statistics (an exponential one of this many frames).
    pub horizon_frames: f64,
    /// Weight of the prior statistics, in frames of evidence.
    pub prior_frames: f64,
    /// Standard deviation of the prior motion's speed, m per frame.
    pub prior_speed_m: f64,
    /// Standard deviation of the prior motion's acceleration, m per frame².
    pub prior_accel_m: f64,
    /// Ratio of the input's second-difference energy to the noise model's at which the filter starts to count
    /// less (motion adds to the noise, so a stream that fits the model sits at 1 to a few).
    pub gate_onset: f64,
    /// Ratio at which it no longer counts.
    pub gate_full: f64,
    /// Memory of the per-joint roughness that the gate also reads over a short stretch (a limb lost for a moment).
    pub local_frames: f64,
}

/// Frames of the noise model drawn to measure its semivariogram.
const NOISE_FRAMES: usize = 20_000;
/// Seed of that draw (fixed: the statistics are part of the filter, not of a run).
const NOISE_SEED: u64 = 0x5eed_0f_7015e;
/// The noise model's axis classes: 0 across the line of sight and vertical (the image plane), 1 along it.
const PLANE: usize = 0;
const RAY: usize = 1;

/// The noise's semivariogram per joint and axis class, lags 0 ..= `max_lag`, and its variance, m².
#[derive(Clone, Debug)]
pub struct NoiseStatistics {
    semivariogram: Vec<[Vec<f64>; 2]>,
    variance: Vec<[f64; 2]>,
}

impl NoiseStatistics {
    /// Measures `model` drawn on a still pose (line of sight along x), through a median of three frames when
    /// `median`, at lags up to `max_lag`.
    pub fn measure(model: &EstimatorNoise, median: bool, max_lag: usize) -> Self {
        let still = vec![[Vector3::zeros(); JOINT_COUNT]; NOISE_FRAMES];
        let mut rng = StdRng::seed_from_u64(NOISE_SEED);
        let mut noise = estimator::corrupt_seen_from(&still, model, 0.0, &mut rng);
        if median {
            noise = median_filtered(&noise);
        }
        // Axes of the draw: x along the ray; y (across) and z (vertical) are both image-plane axes of the model.
        let series = |joint: usize, axis: usize| -> Vec<f64> {
            noise.iter().map(|p| p[joint][axis]).collect()
        };
        let mut semivariogram = Vec::with_capacity(JOINT_COUNT);
        let mut variance = Vec::with_capacity(JOINT_COUNT);
        for joint in 0..JOINT_COUNT {
            let ray = series(joint, 0);
            let plane = [series(joint, 1), series(joint, 2)];
            let gamma = |values: &[f64], lag: usize| -> f64 {
                let count = values.len().saturating_sub(lag).max(1);
                values
                    .windows(lag + 1)
                    .map(|w| (w[lag] - w[0]).powi(2))
                    .sum::<f64>()
                    / (2.0 * count as f64)
            };
            let var = |values: &[f64]| -> f64 {
                let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
                values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len().max(1) as f64
            };
            let plane_gamma: Vec<f64> = (0..=max_lag)
                .map(|lag| 0.5 * (gamma(&plane[0], lag) + gamma(&plane[1], lag)))
                .collect();
            let ray_gamma: Vec<f64> = (0..=max_lag).map(|lag| gamma(&ray, lag)).collect();
            semivariogram.push([plane_gamma, ray_gamma]);
            variance.push([0.5 * (var(&plane[0]) + var(&plane[1])), var(&ray)]);
        }
        NoiseStatistics {
            semivariogram,
            variance,
        }
    }

    /// The committed `blazepose` model's statistics (measured once per process), none if that model is absent.
    pub fn blazepose(median: bool, max_lag: usize) -> Option<&'static NoiseStatistics> {
        static WITH_MEDIAN: OnceLock<Option<NoiseStatistics>> = OnceLock::new();
        static WITHOUT: OnceLock<Option<NoiseStatistics>> = OnceLock::new();
        let cell = if median { &WITH_MEDIAN } else { &WITHOUT };
        cell.get_or_init(|| {
            estimator::blazepose().map(|model| Self::measure(model, median, MAX_LAG))
        })
        .as_ref()
        .filter(|stats| {
            stats
                .semivariogram
                .first()
                .is_some_and(|g| g[0].len() > max_lag)
        })
    }

    fn gamma(&self, joint: usize, class: usize, lag: usize) -> f64 {
        self.semivariogram[joint][class][lag]
    }

    /// The expected energy of the noise's second difference, E[(nₜ₊₁ − 2nₜ + nₜ₋₁)²] = 8γ(1) − 2γ(2).
    fn second_difference_energy(&self, joint: usize, class: usize) -> f64 {
        8.0 * self.gamma(joint, class, 1) - 2.0 * self.gamma(joint, class, 2)
    }
}

/// The largest lag the shared statistics hold (a half window of up to 30 frames).
const MAX_LAG: usize = 60;

fn median_filtered(frames: &[Pose]) -> Vec<Pose> {
    let mut out = frames.to_vec();
    for t in 1..frames.len().saturating_sub(1) {
        out[t] = crate::smooth::hpstm::median_of_three(&frames[t - 1], &frames[t], &frames[t + 1]);
    }
    out
}

/// The filter's state for one stream; see the module documentation.
#[derive(Clone, Debug)]
pub struct NoiseWiener {
    config: NoiseWienerConfig,
    noise: &'static NoiseStatistics,
    /// The newest inputs, oldest first, and the stream index of the oldest.
    inputs: VecDeque<Pose>,
    first_index: u64,
    capacity: usize,
    /// Per joint: decayed Σ d dᵀ of the stacked 3-D offsets of every window seen (3·2h rows), and the weight.
    offset_sums: Vec<DMatrix<f64>>,
    weight: f64,
    /// Decayed scatter of the input's horizontal second differences (all joints): its main axis is the ray.
    scatter: Matrix2<f64>,
    /// Decayed second-difference energy per joint along (x, y, z), long and short memory, and their weights.
    roughness: [Matrix3<f64>; JOINT_COUNT],
    local_roughness: [Matrix3<f64>; JOINT_COUNT],
    local_weight: f64,
}

impl NoiseWiener {
    /// A filter for a stream whose noise `noise` describes, keeping `extra_frames` more inputs than its window
    /// (the look-ahead a frame waits beyond h before it is estimated).
    pub fn new(
        config: NoiseWienerConfig,
        noise: &'static NoiseStatistics,
        extra_frames: usize,
    ) -> Self {
        let h = config.half_window_frames.max(1);
        let dim = 3 * 2 * h;
        NoiseWiener {
            config: NoiseWienerConfig {
                half_window_frames: h,
                ..config
            },
            noise,
            inputs: VecDeque::new(),
            first_index: 0,
            capacity: 2 * h + 1 + extra_frames,
            offset_sums: vec![DMatrix::zeros(dim, dim); JOINT_COUNT],
            weight: 0.0,
            scatter: Matrix2::zeros(),
            roughness: [Matrix3::zeros(); JOINT_COUNT],
            local_roughness: [Matrix3::zeros(); JOINT_COUNT],
            local_weight: 0.0,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &NoiseWienerConfig {
        &self.config
    }

    /// The look-ahead the filter needs, frames.
    pub fn lookahead_frames(&self) -> usize {
        self.config.half_window_frames
    }

    /// Forgets the stream.
    pub fn clear(&mut self) {
        *self = Self::new(
            self.config,
            self.noise,
            self.capacity - 2 * self.config.half_window_frames - 1,
        );
    }

    fn input(&self, index: u64) -> Option<&Pose> {
        index
            .checked_sub(self.first_index)
            .and_then(|slot| self.inputs.get(slot as usize))
    }

    /// The next input frame (the smoother's own input, after its input filter).
    pub fn push(&mut self, pose: &Pose) {
        if !pose.iter().all(|v| v.iter().all(|c| c.is_finite())) {
            // A frame that is not finite would poison every sum; the stream starts over after it.
            self.clear();
            return;
        }
        if self.inputs.len() == self.capacity {
            self.inputs.pop_front();
            self.first_index += 1;
        }
        self.inputs.push_back(*pose);
        let newest = self.first_index + self.inputs.len() as u64 - 1;
        let decay = 1.0 - 1.0 / self.config.horizon_frames.max(1.0);
        let local_decay = 1.0 - 1.0 / self.config.local_frames.max(1.0);
        if newest >= 2 {
            let (Some(a), Some(b), Some(c)) = (
                self.input(newest - 2).copied(),
                self.input(newest - 1).copied(),
                self.input(newest).copied(),
            ) else {
                return;
            };
            self.scatter *= decay;
            self.local_weight = self.local_weight * local_decay + 1.0;
            for j in 0..JOINT_COUNT {
                let d = c[j] - 2.0 * b[j] + a[j];
                self.scatter += Matrix2::new(d.x * d.x, d.x * d.y, d.y * d.x, d.y * d.y);
                let outer = d * d.transpose();
                self.roughness[j] = self.roughness[j] * decay + outer;
                self.local_roughness[j] = self.local_roughness[j] * local_decay + outer;
            }
        }
        let h = self.config.half_window_frames as u64;
        if newest >= 2 * h {
            let centre = newest - h;
            let Some(offsets) = self.offsets(centre) else {
                return;
            };
            self.weight = self.weight * decay + 1.0;
            for (sums, d) in self.offset_sums.iter_mut().zip(&offsets) {
                *sums *= decay;
                sums.ger(1.0, d, d, 1.0);
            }
        }
    }

    /// Per joint, the stacked offsets x_{c+k} − x_c (k = −h ..= h, k ≠ 0) of the window centred at `centre`.
    fn offsets(&self, centre: u64) -> Option<Vec<DVector<f64>>> {
        let h = self.config.half_window_frames as i64;
        let middle = self.input(centre)?;
        let mut stacked = vec![DVector::zeros(3 * 2 * h as usize); JOINT_COUNT];
        let mut row = 0;
        for k in -h..=h {
            if k == 0 {
                continue;
            }
            let other = self.input(centre.checked_add_signed(k)?)?;
            for (j, d) in stacked.iter_mut().enumerate() {
                let offset = other[j] - middle[j];
                d[row] = offset.x;
                d[row + 1] = offset.y;
                d[row + 2] = offset.z;
            }
            row += 3;
        }
        Some(stacked)
    }

    /// The axes (across, vertical, along the line of sight) and each one's noise class.
    fn axes(&self) -> [(Vector3<f64>, usize); 3] {
        let eigen = self.scatter.symmetric_eigen();
        let main = if eigen.eigenvalues[0] >= eigen.eigenvalues[1] {
            0
        } else {
            1
        };
        let column = eigen.eigenvectors.column(main);
        let ray = Vector3::new(column[0], column[1], 0.0)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::x);
        let ray = if std::env::var_os("ESFP_NW_RAYX").is_some() {
            Vector3::x()
        } else {
            ray
        };
        let up = Vector3::z();
        [(up.cross(&ray), PLANE), (up, PLANE), (ray, RAY)]
    }

    /// How much the filter's estimate counts for `joint` along `axis`: 1 where the input is as rough as the noise
    /// model (plus motion) allows, falling to 0 at [`NoiseWienerConfig::gate_full`] times that, over the long and
    /// the short memory.
    fn gate(&self, joint: usize, axis: &Vector3<f64>, class: usize) -> f64 {
        let expected = self.noise.second_difference_energy(joint, class).max(1e-12);
        let weights = [self.weight.max(1.0), self.local_weight.max(1.0)];
        let (onset, full) = (
            self.config.gate_onset,
            self.config.gate_full.max(self.config.gate_onset + 1e-9),
        );
        [&self.roughness[joint], &self.local_roughness[joint]]
            .iter()
            .zip(weights)
            .map(|(energy, weight)| {
                let ratio = (axis.transpose() * **energy * axis)[0] / weight / expected;
                ((full - ratio) / (full - onset)).clamp(0.0, 1.0)
            })
            .fold(1.0, f64::min)
    }

    /// The filter's estimate of frame `index` and its per-joint covariance (m²; a covariance of zero weight is
    /// infinite and left out: None for that joint), none until the window around the frame has arrived.
    pub fn estimate(&self, index: u64) -> Option<(Pose, [Option<Matrix3<f64>>; JOINT_COUNT])> {
        let h = self.config.half_window_frames;
        let offsets = self.offsets(index)?;
        let middle = *self.input(index)?;
        let axes = self.axes();
        let lags: Vec<i64> = (-(h as i64)..=h as i64).filter(|k| *k != 0).collect();
        let prior = self.config.prior_frames.max(0.0);
        let total = self.weight + prior;
        if total <= 0.0 {
            return None;
        }
        let (speed2, accel2) = (
            self.config.prior_speed_m.powi(2),
            self.config.prior_accel_m.powi(2),
        );
        let mut pose = middle;
        let mut covariance = [None; JOINT_COUNT];
        if std::env::var("ESFP_NW_DEBUG").as_deref() == Ok("q") && index % 100 == 50 {
            let mut line = format!("q@{index}:");
            for (axis, class) in axes {
                let mean: f64 = (0..JOINT_COUNT)
                    .map(|j| {
                        (axis.transpose() * self.roughness[j] * axis)[0]
                            / self.weight.max(1.0)
                            / self.noise.second_difference_energy(j, class)
                    })
                    .sum::<f64>()
                    / 24.0;
                line += &format!(" {mean:.2}");
            }
            eprintln!("{line}");
        }
        let mut gram = DMatrix::<f64>::zeros(lags.len(), lags.len());
        let mut moment = DVector::<f64>::zeros(lags.len());
        let dbg_scale: f64 = std::env::var("ESFP_NW_SCALE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1.0);
        let dbg_axes = std::env::var("ESFP_NW_AXES").unwrap_or_default();
        for j in 0..JOINT_COUNT {
            let mut sigma = Matrix3::zeros();
            let mut counted = false;
            for (axis, class) in axes {
                if (dbg_axes == "ray" && class != RAY) || (dbg_axes == "plane" && class != PLANE) {
                    continue;
                }
                let gate = self.gate(j, &axis, class);
                if gate <= 0.0 {
                    continue;
                }
                let gamma =
                    |lag: i64| dbg_scale * self.noise.gamma(j, class, lag.unsigned_abs() as usize);
                for (p, &kp) in lags.iter().enumerate() {
                    moment[p] = gamma(kp);
                    for (q, &kq) in lags.iter().enumerate().skip(p) {
                        let block = self.offset_sums[j].fixed_view::<3, 3>(3 * p, 3 * q);
                        let measured = (axis.transpose() * block * axis)[0];
                        let noise = gamma(kp) + gamma(kq) - gamma(kp - kq);
                        let (a, b) = (kp as f64, kq as f64);
                        let motion = speed2 * a * b + accel2 / 4.0 * a * a * b * b;
                        let value = (measured + prior * (noise + motion)) / total;
                        gram[(p, q)] = value;
                        gram[(q, p)] = value;
                    }
                }
                let Some(cholesky) = gram.clone().cholesky() else {
                    continue;
                };
                let taps = cholesky.solve(&moment);
                let along: f64 = taps
                    .iter()
                    .enumerate()
                    .map(|(p, tap)| {
                        let d = Vector3::new(
                            offsets[j][3 * p],
                            offsets[j][3 * p + 1],
                            offsets[j][3 * p + 2],
                        );
                        tap * d.dot(&axis)
                    })
                    .sum();
                let error =
                    (dbg_scale * self.noise.variance[j][class] - moment.dot(&taps)).max(1e-8);
                pose[j] += axis * along;
                sigma += axis * axis.transpose() * (error / gate);
                counted = true;
            }
            if counted {
                covariance[j] = Some(sigma);
            }
        }
        Some((pose, covariance))
    }

    /// `pose` with covariance `covariance` (a smoother's fused Gaussian for frame `index`) fused with the filter's
    /// estimate by precision weighting; both are updated. Joints the filter leaves out, and frames it cannot see
    /// around yet, stay as they are.
    pub fn fuse(&self, index: u64, pose: &mut Pose, covariance: &mut [Matrix3<f64>; JOINT_COUNT]) {
        let Some((estimate, filter_covariance)) = self.estimate(index) else {
            return;
        };
        let only = std::env::var("ESFP_NW_DEBUG").ok();
        for j in 0..JOINT_COUNT {
            if only.as_deref() == Some("only") {
                pose[j] = estimate[j];
                continue;
            }
            let Some(theirs) = filter_covariance[j] else {
                continue;
            };
            // Axes the gate closed are absent from `theirs`: its pseudo-inverse gives them no weight.
            let (Some(ours_inverse), Some(theirs_inverse)) =
                (covariance[j].try_inverse(), pseudo_inverse(&theirs))
            else {
                continue;
            };
            let Some(fused) = (ours_inverse + theirs_inverse).try_inverse() else {
                continue;
            };
            pose[j] = fused * (ours_inverse * pose[j] + theirs_inverse * estimate[j]);
            covariance[j] = fused;
        }
    }
}

/// The inverse on the directions a covariance constrains (eigenvalues above a micrometre² floor), zero elsewhere.
fn pseudo_inverse(covariance: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let eigen = covariance.symmetric_eigen();
    let mut inverse = Matrix3::zeros();
    for k in 0..3 {
        let value = eigen.eigenvalues[k];
        if value > 1e-10 {
            let v = eigen.eigenvectors.column(k).into_owned();
            inverse += v * v.transpose() / value;
        }
    }
    Some(inverse)
}
