//! The estimator profile `blazepose`: noise fitted to what the BlazePose estimator really does, not a textbook mix.
//!
//! The parameters live in `assets/models/noise_blazepose.json`, written by `training/fit_noise.py` from joint files
//! of real videos (the file also records how well the fitted model reproduces the measured statistics); the training
//! draws the same model (`training/noise.py`, `corrupt_estimator`). A clip is corrupted as follows:
//! 1. A camera: a horizontal line of sight at a uniform random azimuth around the body.
//! 2. For each axis class — image plane (the horizontal axis across the line of sight, and the vertical) and depth
//!    (along it) — one AR(1) process shared by all joints (the whole body moving) plus each joint's own: unit
//!    AR(1) processes with lag-1 correlation ρⱼ per 30 fps frame (e₀ ~ N(0, 1), eₜ = ρ·eₜ₋₁ + √(1−ρ²)·nₜ), with
//!    heavy tails (with probability `outlier_probability` an innovation gets an extra N(0, `outlier_scale`²)),
//!    mixed across joints by the fitted matrix M (`plane_mixing` / `ray_mixing`, the symmetric square root of
//!    the joints' correlation: limbs err together, which keeps bone lengths steadier than independent noise would)
//!    and scaled by σⱼ: ownⱼ = σⱼ·Σₖ Mⱼₖ·eₖ.
//! 3. (Outliers are the heavy tails of step 2.)
//! 4. Left/right swaps: per frame and limb (arm: shoulder to hand; leg: hip to foot) a swap starts with probability
//!    `swap_probability / L` and lasts L = round(`swap_mean_frames`) frames, exchanging the two sides' joints.
//! 5. Dropped frames: a drop starts with probability `drop_probability / L` (L = round(`drop_mean_frames`)) and the
//!    previous noisy frame is repeated over it (what a stream that holds its last estimate shows).

use std::sync::OnceLock;

use nalgebra::Vector3;
use rand::Rng;
use rand::rngs::StdRng;
use rand_distr::StandardNormal;
use serde::Deserialize;

use crate::skeleton::{JOINT_COUNT, Pose};

/// The fitted profile file, compiled in so the profile is always available and always the committed one.
const BLAZEPOSE_FILE: &str = include_str!("../../assets/models/noise_blazepose.json");

/// Limbs that a swap exchanges: (left joints, right joints), shoulder to hand and hip to foot.
pub const SWAP_CHAINS: [([usize; 4], [usize; 4]); 2] = [
    ([16, 18, 20, 22], [17, 19, 21, 23]),
    ([1, 4, 7, 10], [2, 5, 8, 11]),
];

/// σ and ρ of one AR(1) process per axis class.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct AxisNoise {
    /// Stationary σ of each of the two axes across the camera ray (the image plane), m.
    pub plane_sigma_m: f64,
    /// Frame-to-frame correlation ρ of those axes (AR(1) coefficient, 0..1).
    pub plane_rho: f64,
    /// Stationary σ along the camera ray (depth), m.
    pub ray_sigma_m: f64,
    /// Frame-to-frame correlation ρ along the ray.
    pub ray_rho: f64,
}

/// The fitted model (the file's `model` object).
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct EstimatorNoise {
    /// One process per SMPL joint, in joint order (24).
    pub joints: Vec<AxisNoise>,
    /// The process shared by every joint (the whole body moving).
    pub common: AxisNoise,
    /// 24 × 24 mixing matrix of the per-joint image-plane processes (rows: joints).
    pub plane_mixing: Vec<Vec<f64>>,
    /// 24 × 24 mixing matrix of the per-joint along-ray processes (rows: joints).
    pub ray_mixing: Vec<Vec<f64>>,
    /// Probability per (frame, joint) of a heavy-tail innovation.
    pub outlier_probability: f64,
    /// Size of a heavy-tail innovation, in units of the process's standard deviation.
    pub outlier_scale: f64,
    /// Share of (frame, limb) inside a left/right swap of [`SWAP_CHAINS`]: a swap starts with this over its length.
    pub swap_probability: f64,
    /// Length of a swap, frames (rounded).
    pub swap_mean_frames: f64,
    /// Share of frames dropped (the previous noisy frame repeated): a drop starts with this over its length.
    pub drop_probability: f64,
    /// Length of a drop, frames (rounded).
    pub drop_mean_frames: f64,
}

#[derive(Deserialize)]
struct ProfileFile {
    model: EstimatorNoise,
}

/// The committed `blazepose` model; None only if the compiled-in file does not parse or lacks a joint (a test
/// guards against that).
pub fn blazepose() -> Option<&'static EstimatorNoise> {
    static MODEL: OnceLock<Option<EstimatorNoise>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            serde_json::from_str::<ProfileFile>(BLAZEPOSE_FILE)
                .ok()
                .map(|f| f.model)
                .filter(|m| m.joints.len() == JOINT_COUNT && m.mixing_is_square())
        })
        .as_ref()
}

impl EstimatorNoise {
    fn mixing_is_square(&self) -> bool {
        [&self.plane_mixing, &self.ray_mixing]
            .iter()
            .all(|m| m.len() == JOINT_COUNT && m.iter().all(|row| row.len() == JOINT_COUNT))
    }
}

fn normal(rng: &mut StdRng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// One AR(1) series of `frames` values.
fn ar1(rng: &mut StdRng, frames: usize, sigma: f64, rho: f64) -> Vec<f64> {
    let rho = rho.clamp(0.0, 0.999);
    let innovation = (1.0 - rho * rho).sqrt() * sigma;
    let mut out = Vec::with_capacity(frames);
    let mut value = normal(rng) * sigma;
    for _ in 0..frames {
        out.push(value);
        value = rho * value + innovation * normal(rng);
    }
    out
}

/// Flags of `frames` frames: events start with probability `rate / length` and last `length` frames.
fn runs(rng: &mut StdRng, frames: usize, rate: f64, mean_frames: f64) -> Vec<bool> {
    let length = mean_frames.round().max(1.0) as usize;
    let start = (rate / length as f64).clamp(0.0, 1.0);
    let mut flags = vec![false; frames];
    for t in 0..frames {
        if start > 0.0 && rng.random_bool(start) {
            for flag in flags.iter_mut().skip(t).take(length) {
                *flag = true;
            }
        }
    }
    flags
}

/// `frames` corrupted by `model` with random draws from `rng`.
pub fn corrupt(frames: &[Pose], model: &EstimatorNoise, rng: &mut StdRng) -> Vec<Pose> {
    let n = frames.len();
    let mut noisy = frames.to_vec();
    if n == 0 || model.joints.len() != JOINT_COUNT {
        return noisy;
    }
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let ray = Vector3::new(azimuth.cos(), azimuth.sin(), 0.0);
    let across = Vector3::new(-azimuth.sin(), azimuth.cos(), 0.0);
    let up = Vector3::z();
    let tail = model.outlier_probability.clamp(0.0, 1.0);
    for (axis, is_ray) in [(across, false), (up, false), (ray, true)] {
        let pick = |a: &AxisNoise| {
            if is_ray {
                (a.ray_sigma_m, a.ray_rho)
            } else {
                (a.plane_sigma_m, a.plane_rho)
            }
        };
        let (sigma, rho) = pick(&model.common);
        let shared = ar1(rng, n, sigma, rho);
        let mut unit: Vec<Vec<f64>> = model
            .joints
            .iter()
            .map(|params| ar1(rng, n, 1.0, pick(params).1))
            .collect();
        if tail > 0.0 {
            for series in &mut unit {
                for value in series.iter_mut() {
                    if rng.random_bool(tail) {
                        *value += model.outlier_scale * normal(rng);
                    }
                }
            }
        }
        let mixing = if is_ray {
            &model.ray_mixing
        } else {
            &model.plane_mixing
        };
        for (j, params) in model.joints.iter().enumerate() {
            let sigma = pick(params).0;
            for t in 0..n {
                let own: f64 = mixing[j].iter().zip(&unit).map(|(m, e)| m * e[t]).sum();
                noisy[t][j] += axis * (sigma * own + shared[t]);
            }
        }
    }
    if model.swap_probability > 0.0 {
        for (left, right) in SWAP_CHAINS {
            let swapped = runs(rng, n, model.swap_probability, model.swap_mean_frames);
            for (pose, _) in noisy.iter_mut().zip(&swapped).filter(|(_, s)| **s) {
                for (l, r) in left.iter().zip(&right) {
                    pose.swap(*l, *r);
                }
            }
        }
    }
    if model.drop_probability > 0.0 {
        let dropped = runs(rng, n, model.drop_probability, model.drop_mean_frames);
        for t in 1..n {
            if dropped[t] {
                noisy[t] = noisy[t - 1];
            }
        }
    }
    noisy
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_committed_profile_parses_and_has_every_joint() {
        let model = blazepose().expect("assets/models/noise_blazepose.json parses");
        assert_eq!(model.joints.len(), JOINT_COUNT);
        assert!(model.joints.iter().all(|j| j.plane_sigma_m >= 0.0
            && j.ray_sigma_m >= 0.0
            && (0.0..1.0).contains(&j.plane_rho)
            && (0.0..1.0).contains(&j.ray_rho)));
    }

    #[test]
    fn depth_noise_lies_along_the_drawn_line_of_sight_and_has_its_sd() {
        // Identity mixing: each joint its own process.
        let axis = AxisNoise {
            plane_sigma_m: 0.0,
            plane_rho: 0.0,
            ray_sigma_m: 0.02,
            ray_rho: 0.5,
        };
        let identity: Vec<Vec<f64>> = (0..JOINT_COUNT)
            .map(|j| {
                (0..JOINT_COUNT)
                    .map(|k| f64::from(u8::from(j == k)))
                    .collect()
            })
            .collect();
        let model = EstimatorNoise {
            joints: vec![axis; JOINT_COUNT],
            common: AxisNoise {
                ray_sigma_m: 0.0,
                ..axis
            },
            plane_mixing: identity.clone(),
            ray_mixing: identity,
            outlier_probability: 0.0,
            outlier_scale: 0.0,
            swap_probability: 0.0,
            swap_mean_frames: 1.0,
            drop_probability: 0.0,
            drop_mean_frames: 1.0,
        };
        let clean = vec![[Vector3::zeros(); JOINT_COUNT]; 4000];
        let noisy = corrupt(&clean, &model, &mut StdRng::seed_from_u64(3));
        let values: Vec<Vector3<f64>> = noisy.iter().map(|p| p[5]).collect();
        // Horizontal only, and along one direction: the xy covariance has rank one.
        assert!(values.iter().all(|v| v.z.abs() < 1e-12));
        let (xx, yy, xy) = values.iter().fold((0.0, 0.0, 0.0), |(a, b, c), v| {
            (a + v.x * v.x, b + v.y * v.y, c + v.x * v.y)
        });
        let count = values.len() as f64;
        assert!((xx * yy - xy * xy).abs() < 1e-9 * count * count);
        let sd = ((xx + yy) / count).sqrt();
        assert!((sd - 0.02).abs() < 0.002, "depth sd {sd}");
        let longest =
            values.iter().copied().fold(
                Vector3::zeros(),
                |a, v| if v.norm() > a.norm() { v } else { a },
            );
        let direction = longest.normalize();
        let depth: Vec<f64> = values.iter().map(|v| v.dot(&direction)).collect();
        let lag1 = depth.windows(2).map(|w| w[0] * w[1]).sum::<f64>()
            / depth.iter().map(|v| v * v).sum::<f64>();
        assert!((lag1 - 0.5).abs() < 0.06, "lag-1 {lag1}");
    }

    #[test]
    fn with_the_committed_profile_neighbouring_joints_err_together() {
        let model = blazepose().expect("profile parses");
        let clean = vec![[Vector3::zeros(); JOINT_COUNT]; 3000];
        let noisy = corrupt(&clean, model, &mut StdRng::seed_from_u64(5));
        // Right elbow (19) and right wrist (21): their offsets correlate as the fit measured (0.7-0.8 between
        // neighbours), so the forearm's length varies much less than either joint's position.
        let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
        let mut bone = Vec::new();
        for pose in &noisy {
            let (a, b) = (pose[19], pose[21]);
            ab += a.dot(&b);
            aa += a.dot(&a);
            bb += b.dot(&b);
            bone.push((b - a).norm());
        }
        let correlation = ab / (aa * bb).sqrt();
        assert!(correlation > 0.4, "elbow-wrist correlation {correlation}");
        let position_sd = (bb / noisy.len() as f64).sqrt();
        let mean = bone.iter().sum::<f64>() / bone.len() as f64;
        assert!(
            position_sd > 0.005 && position_sd < 0.1,
            "wrist sd {position_sd}"
        );
        assert!(
            mean < 1.2 * position_sd,
            "the wrist-elbow offset {mean} vs wrist sd {position_sd}"
        );
    }
}
