//! The corruption model of SMOOTHING.md: what turns clean motion into the noisy input every smoother is tested
//! (and the learned smoother trained) on. This module is its only implementation.
//!
//! Four corruptions, applied in this order to a whole clip:
//! 1. Gaussian: i.i.d. N(0, σ²) per coordinate.
//! 2. Bone-length jitter: per frame and bone a multiplier U[1−s, 1+s]; joints are rebuilt root-outward as the
//!    rebuilt parent + the bone vector of the step's input × the multiplier.
//! 3. Temporal ("filtered") jitter: i.i.d. N(0, σ_t²) per coordinate and frame, smoothed by a centred moving
//!    average of width w along time with half-sample reflection at the ends (…b a | a b c … x y | y x …), then added.
//!    Its standard deviation after averaging is σ_t/√w.
//! 4. Outliers: each (frame, joint) with probability p gets a uniform offset in [−a, a]³.
//!
//! The `blazepose` profile is of another kind: the estimator's own noise, fitted to real BlazePose output (camera
//! ray vs image plane, temporal correlation, outliers, swaps, dropped frames); see [`estimator`].

use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use crate::skeleton::{JOINT_COUNT, Pose, bones};

pub mod estimator;

/// A named noise profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Profile {
    /// Stage-2 training noise.
    Train,
    /// The paper's Table I "mixed/complex" profile.
    Complex,
    /// No corruption.
    None,
    /// The BlazePose estimator's noise as measured on real video ([`estimator::blazepose`]).
    Blazepose,
}

/// The parameters of the four corruptions (metres, frames, probabilities).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoiseParams {
    /// σ of the i.i.d. Gaussian per coordinate (corruption 1), m.
    pub gaussian_sigma_m: f64,
    /// Half-width `s` of the bone-length multiplier U[1−s, 1+s] (corruption 2), dimensionless.
    pub bone_scale_jitter: f64,
    /// σ_t of the temporal jitter before its moving average (corruption 3), m.
    pub temporal_sigma_m: f64,
    /// Width `w` of that moving average, frames (1: no averaging).
    pub temporal_window_frames: usize,
    /// Probability `p` that a (frame, joint) becomes an outlier (corruption 4).
    pub outlier_probability: f64,
    /// Half-width `a` of an outlier's uniform offset per axis, m.
    pub outlier_amplitude_m: f64,
    /// Apply the fitted estimator model ([`estimator::blazepose`]) after the four corruptions.
    #[serde(default)]
    pub estimator_noise: bool,
}

impl Profile {
    /// The profile's corruption parameters (the one place their values are defined).
    pub fn params(self) -> NoiseParams {
        match self {
            Profile::Train => NoiseParams {
                gaussian_sigma_m: 0.01,
                bone_scale_jitter: 0.03,
                temporal_sigma_m: 0.015,
                temporal_window_frames: 7,
                outlier_probability: 0.005,
                outlier_amplitude_m: 0.25,
                estimator_noise: false,
            },
            Profile::Complex => NoiseParams {
                gaussian_sigma_m: 0.03,
                bone_scale_jitter: 0.08,
                temporal_sigma_m: 0.03,
                temporal_window_frames: 7,
                outlier_probability: 0.0025,
                outlier_amplitude_m: 0.25,
                estimator_noise: false,
            },
            Profile::None => NoiseParams {
                gaussian_sigma_m: 0.0,
                bone_scale_jitter: 0.0,
                temporal_sigma_m: 0.0,
                temporal_window_frames: 1,
                outlier_probability: 0.0,
                outlier_amplitude_m: 0.0,
                estimator_noise: false,
            },
            Profile::Blazepose => NoiseParams {
                estimator_noise: true,
                ..Profile::None.params()
            },
        }
    }

    /// The profile's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Train => "train",
            Profile::Complex => "complex",
            Profile::None => "none",
            Profile::Blazepose => "blazepose",
        }
    }

    /// The clip corrupted by this profile; the same seed gives the same noise.
    pub fn corrupt(self, frames: &[Pose], seed: u64) -> Vec<Pose> {
        corrupt(frames, &self.params(), seed)
    }
}

impl std::str::FromStr for Profile {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "train" => Ok(Profile::Train),
            "complex" | "mixed" => Ok(Profile::Complex),
            "none" => Ok(Profile::None),
            "blazepose" => match estimator::blazepose() {
                Some(_) => Ok(Profile::Blazepose),
                None => Err("the compiled-in blazepose noise profile does not parse".to_string()),
            },
            other => Err(format!(
                "unknown noise profile `{other}` (train, complex, blazepose, none)"
            )),
        }
    }
}

fn gaussian_vector(rng: &mut StdRng, sigma: f64) -> Vector3<f64> {
    let mut draw = || -> f64 { rng.sample::<f64, _>(StandardNormal) * sigma };
    Vector3::new(draw(), draw(), draw())
}

/// The clip corrupted by `params`; the same seed gives the same noise.
pub fn corrupt(frames: &[Pose], params: &NoiseParams, seed: u64) -> Vec<Pose> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut noisy = frames.to_vec();
    if params.gaussian_sigma_m > 0.0 {
        for pose in &mut noisy {
            for joint in pose.iter_mut() {
                *joint += gaussian_vector(&mut rng, params.gaussian_sigma_m);
            }
        }
    }
    if params.bone_scale_jitter > 0.0 {
        let s = params.bone_scale_jitter;
        for pose in &mut noisy {
            let input = *pose;
            for (parent, child) in bones() {
                let multiplier = rng.random_range(1.0 - s..=1.0 + s);
                pose[child] = pose[parent] + (input[child] - input[parent]) * multiplier;
            }
        }
    }
    if params.temporal_sigma_m > 0.0 && !noisy.is_empty() {
        let raw: Vec<Pose> = (0..noisy.len())
            .map(|_| std::array::from_fn(|_| gaussian_vector(&mut rng, params.temporal_sigma_m)))
            .collect();
        let smoothed = moving_average_reflect(&raw, params.temporal_window_frames.max(1));
        for (pose, jitter) in noisy.iter_mut().zip(&smoothed) {
            for (joint, offset) in pose.iter_mut().zip(jitter) {
                *joint += offset;
            }
        }
    }
    if params.outlier_probability > 0.0 {
        let a = params.outlier_amplitude_m;
        for pose in &mut noisy {
            for joint in pose.iter_mut() {
                if rng.random_bool(params.outlier_probability.clamp(0.0, 1.0)) {
                    *joint += Vector3::new(
                        rng.random_range(-a..=a),
                        rng.random_range(-a..=a),
                        rng.random_range(-a..=a),
                    );
                }
            }
        }
    }
    if params.estimator_noise
        && let Some(model) = estimator::blazepose()
    {
        noisy = estimator::corrupt(&noisy, model, &mut rng);
    }
    noisy
}

/// Centred moving average of odd or even width `window` with half-sample reflection at both ends.
fn moving_average_reflect(frames: &[Pose], window: usize) -> Vec<Pose> {
    let n = frames.len() as i64;
    let before = (window as i64 - 1) / 2;
    let reflect = |mut i: i64| -> usize {
        // Fold repeatedly so that windows longer than the clip still land inside it.
        loop {
            if i < 0 {
                i = -i - 1;
            } else if i >= n {
                i = 2 * n - 1 - i;
            } else {
                return i as usize;
            }
        }
    };
    (0..n)
        .map(|t| {
            let mut sum = [Vector3::zeros(); JOINT_COUNT];
            for k in 0..window as i64 {
                let source = &frames[reflect(t - before + k)];
                for (s, v) in sum.iter_mut().zip(source) {
                    *s += v;
                }
            }
            sum.map(|s| s / window as f64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::bone_lengths;

    fn still_clip(frames: usize) -> Vec<Pose> {
        let pose: Pose = std::array::from_fn(|j| Vector3::new(0.0, 0.0, 1.0 + 0.1 * j as f64));
        vec![pose; frames]
    }

    fn zero() -> NoiseParams {
        Profile::None.params()
    }

    fn residuals(clean: &[Pose], noisy: &[Pose]) -> Vec<f64> {
        clean
            .iter()
            .zip(noisy)
            .flat_map(|(c, n)| {
                c.iter()
                    .zip(n)
                    .flat_map(|(a, b)| (b - a).iter().copied().collect::<Vec<_>>())
            })
            .collect()
    }

    fn std_dev(values: &[f64]) -> f64 {
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt()
    }

    #[test]
    fn each_corruption_has_the_statistics_of_its_profile() {
        let clean = still_clip(2000);
        let complex = Profile::Complex.params();

        let gaussian = corrupt(
            &clean,
            &NoiseParams {
                gaussian_sigma_m: 0.03,
                ..zero()
            },
            1,
        );
        let sd = std_dev(&residuals(&clean, &gaussian));
        assert!((sd - 0.03).abs() < 0.0005, "gaussian sd {sd}");

        let bones_only = corrupt(
            &clean,
            &NoiseParams {
                bone_scale_jitter: 0.08,
                ..zero()
            },
            2,
        );
        let reference = bone_lengths(&clean[0]);
        let ratios: Vec<f64> = bones_only
            .iter()
            .flat_map(|p| {
                bone_lengths(p)
                    .iter()
                    .zip(&reference)
                    .map(|(l, r)| l / r)
                    .collect::<Vec<_>>()
            })
            .collect();
        let (lo, hi) = ratios
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), r| (a.min(*r), b.max(*r)));
        assert!(lo >= 0.92 - 1e-12 && hi <= 1.08 + 1e-12 && lo < 0.921 && hi > 1.079);
        // Uniform on [1-s, 1+s] has sd s/√3.
        assert!((std_dev(&ratios) - 0.08 / 3f64.sqrt()).abs() < 0.002);

        let temporal = corrupt(
            &clean,
            &NoiseParams {
                temporal_sigma_m: 0.03,
                temporal_window_frames: 7,
                ..zero()
            },
            3,
        );
        let x: Vec<f64> = temporal
            .iter()
            .zip(&clean)
            .map(|(n, c)| n[5].x - c[5].x)
            .collect();
        let sd = std_dev(&x);
        assert!((sd - 0.03 / 7f64.sqrt()).abs() < 0.0015, "temporal sd {sd}");
        // A width-7 moving average of white noise has lag-1 autocorrelation 6/7.
        let lag1 =
            x.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / x.iter().map(|v| v * v).sum::<f64>();
        assert!((lag1 - 6.0 / 7.0).abs() < 0.05, "lag-1 correlation {lag1}");

        let outliers = corrupt(
            &clean,
            &NoiseParams {
                outlier_probability: 0.0025,
                outlier_amplitude_m: 0.25,
                ..zero()
            },
            4,
        );
        let hit: Vec<Vector3<f64>> = outliers
            .iter()
            .zip(&clean)
            .flat_map(|(n, c)| n.iter().zip(c).map(|(a, b)| a - b).collect::<Vec<_>>())
            .filter(|d| d.norm() > 0.0)
            .collect();
        let rate = hit.len() as f64 / (2000.0 * JOINT_COUNT as f64);
        assert!((rate - 0.0025).abs() < 0.0008, "outlier rate {rate}");
        assert!(hit.iter().all(|d| d.amax() <= 0.25));

        // The whole profile is reproducible and differs between seeds.
        assert_eq!(
            corrupt(&clean[..50], &complex, 9),
            corrupt(&clean[..50], &complex, 9)
        );
        assert_ne!(
            corrupt(&clean[..50], &complex, 9),
            corrupt(&clean[..50], &complex, 10)
        );
        assert_eq!(
            corrupt(&clean[..50], &Profile::None.params(), 9),
            clean[..50].to_vec()
        );
    }
}
