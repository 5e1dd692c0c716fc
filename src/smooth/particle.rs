//! The paper's particle-filter baseline: one joint state of all 24 joints' positions and velocities
//! (144 numbers) per particle, a constant-velocity motion model with Gaussian process noise, a Gaussian
//! likelihood of all 72 measured coordinates at once, systematic resampling when the effective sample size drops
//! below half the particles, and the weighted mean as output. Causal, no look-ahead; seeded.
//!
//! Every particle starts at the first measurement, at rest unless `initial_velocity_sigma_m` spreads the
//! velocities. Why the paper's filter diverges: 100 particles cannot cover a 144-dimensional state, so the weights
//! collapse onto one or two particles every frame and selection barely constrains the 72 velocities, each of
//! which random-walks (σ_v·√t), so the estimate drifts like σ_v·t^1.5 — metres within a few seconds. The
//! `per_joint` layout (24 independent 6-dimensional filters, same model and parameters) removes that failure; what
//! is left is the model itself: process noise of 5 mm / 2 mm per frame is too stiff for 30 fps motion and the
//! filter lags. The implementation is checked against the exact Kalman mean of the same linear-Gaussian model,
//! which it approaches as the particle count grows.

use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use super::{SmoothedFrame, Smoother};
use crate::skeleton::{JOINT_COUNT, Pose};

const COORDINATES: usize = JOINT_COUNT * 3;

/// Particle-filter settings (metres, per frame).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ParticleConfig {
    /// Particles per filter (per body, or per joint with the per-joint layout).
    pub particles: usize,
    /// Process noise on every position coordinate, m per frame.
    pub position_sigma_m: f64,
    /// Process noise on every velocity coordinate, m/frame per frame.
    pub velocity_sigma_m: f64,
    /// Measurement noise of the likelihood per coordinate, m.
    pub measurement_sigma_m: f64,
    /// Resample when the effective sample size falls below this fraction of the particle count.
    pub resample_below: f64,
    /// Spread of the particles' initial velocities, m/frame (0: every particle starts at rest).
    pub initial_velocity_sigma_m: f64,
    /// One independent filter per joint (a 6-number state, 3 measured coordinates) instead of the paper's single
    /// filter over the whole skeleton. Same model and parameters, far fewer dimensions per particle cloud.
    pub per_joint: bool,
}

impl Default for ParticleConfig {
    /// The paper's settings.
    fn default() -> Self {
        ParticleConfig {
            particles: 100,
            position_sigma_m: 0.005,
            velocity_sigma_m: 0.002,
            measurement_sigma_m: 0.05,
            resample_below: 0.5,
            initial_velocity_sigma_m: 0.0,
            per_joint: false,
        }
    }
}

/// One particle cloud over `dims` measured coordinates starting at `first`.
struct Cloud {
    first: usize,
    dims: usize,
    /// Per particle: `dims` positions then `dims` velocities.
    states: Vec<f64>,
    scratch: Vec<f64>,
    log_weights: Vec<f64>,
    weights: Vec<f64>,
}

/// The constant-velocity particle filter.
pub struct ParticleFilter {
    config: ParticleConfig,
    seed: u64,
    rng: StdRng,
    clouds: Vec<Cloud>,
    next: u64,
    /// How often any cloud resampled in this stream (for the report).
    pub resamples: u64,
}

impl Cloud {
    fn new(first: usize, dims: usize, c: &ParticleConfig, z: &[f64], rng: &mut StdRng) -> Cloud {
        let particles = c.particles;
        let mut states = Vec::with_capacity(particles * 2 * dims);
        for _ in 0..particles {
            states.extend_from_slice(&z[first..first + dims]);
            for _ in 0..dims {
                states.push(c.initial_velocity_sigma_m * rng.sample::<f64, _>(StandardNormal));
            }
        }
        Cloud {
            first,
            dims,
            states,
            scratch: Vec::new(),
            log_weights: vec![0.0; particles],
            weights: vec![1.0 / particles as f64; particles],
        }
    }

    fn predict(&mut self, c: &ParticleConfig, rng: &mut StdRng) {
        for particle in self.states.chunks_exact_mut(2 * self.dims) {
            let (positions, velocities) = particle.split_at_mut(self.dims);
            for (p, v) in positions.iter_mut().zip(velocities.iter_mut()) {
                *p += *v + c.position_sigma_m * rng.sample::<f64, _>(StandardNormal);
                *v += c.velocity_sigma_m * rng.sample::<f64, _>(StandardNormal);
            }
        }
    }

    /// Reweights by the likelihood of `z`, writes the weighted mean, and says whether to resample.
    fn update(&mut self, c: &ParticleConfig, z: &[f64], mean: &mut [f64]) -> bool {
        let measured = &z[self.first..self.first + self.dims];
        let inverse_variance = 1.0 / (c.measurement_sigma_m * c.measurement_sigma_m);
        // In logs: 72 coordinates underflow otherwise.
        for (k, particle) in self.states.chunks_exact(2 * self.dims).enumerate() {
            let squared: f64 = particle[..self.dims]
                .iter()
                .zip(measured)
                .map(|(p, m)| (p - m) * (p - m))
                .sum();
            self.log_weights[k] =
                self.weights[k].max(f64::MIN_POSITIVE).ln() - 0.5 * squared * inverse_variance;
        }
        let peak = self
            .log_weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let mut total = 0.0;
        for (w, l) in self.weights.iter_mut().zip(&self.log_weights) {
            *w = (l - peak).exp();
            total += *w;
        }
        for w in &mut self.weights {
            *w /= total;
        }
        let out = &mut mean[self.first..self.first + self.dims];
        out.fill(0.0);
        for (particle, w) in self.states.chunks_exact(2 * self.dims).zip(&self.weights) {
            for (m, p) in out.iter_mut().zip(&particle[..self.dims]) {
                *m += w * p;
            }
        }
        let effective = 1.0 / self.weights.iter().map(|w| w * w).sum::<f64>();
        effective < c.resample_below * self.weights.len() as f64
    }

    /// Systematic resampling.
    fn resample(&mut self, rng: &mut StdRng) {
        let n = self.weights.len();
        let stride = 2 * self.dims;
        self.scratch.clear();
        let start: f64 = rng.random::<f64>() / n as f64;
        let mut cumulative = self.weights[0];
        let mut source = 0;
        for k in 0..n {
            let point = start + k as f64 / n as f64;
            while point > cumulative && source + 1 < n {
                source += 1;
                cumulative += self.weights[source];
            }
            self.scratch
                .extend_from_slice(&self.states[source * stride..(source + 1) * stride]);
        }
        std::mem::swap(&mut self.states, &mut self.scratch);
        self.weights.fill(1.0 / n as f64);
    }
}

impl ParticleFilter {
    /// A filter whose random draws come from `seed` (the same seed gives the same output).
    pub fn new(config: ParticleConfig, seed: u64) -> Self {
        let config = ParticleConfig {
            particles: config.particles.max(1),
            ..config
        };
        ParticleFilter {
            config,
            seed,
            rng: StdRng::seed_from_u64(seed),
            clouds: Vec::new(),
            next: 0,
            resamples: 0,
        }
    }
}

impl Smoother for ParticleFilter {
    fn name(&self) -> String {
        let layout = if self.config.per_joint {
            "one filter per joint"
        } else {
            "one filter for all joints"
        };
        format!("particle({} particles, {layout})", self.config.particles)
    }

    fn lookahead_frames(&self) -> usize {
        0
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        let c = self.config;
        let z: [f64; COORDINATES] = std::array::from_fn(|k| pose[k / 3][k % 3]);
        if self.clouds.is_empty() {
            self.clouds = if c.per_joint {
                (0..JOINT_COUNT)
                    .map(|j| Cloud::new(3 * j, 3, &c, &z, &mut self.rng))
                    .collect()
            } else {
                vec![Cloud::new(0, COORDINATES, &c, &z, &mut self.rng)]
            };
        } else {
            for cloud in &mut self.clouds {
                cloud.predict(&c, &mut self.rng);
            }
        }
        let mut mean = [0.0; COORDINATES];
        for cloud in &mut self.clouds {
            if cloud.update(&c, &z, &mut mean) {
                cloud.resample(&mut self.rng);
                self.resamples += 1;
            }
        }
        out.push(SmoothedFrame {
            index: self.next,
            pose: std::array::from_fn(|j| {
                Vector3::new(mean[3 * j], mean[3 * j + 1], mean[3 * j + 2])
            }),
            covariance: None::<Box<[Matrix3<f64>; JOINT_COUNT]>>,
        });
        self.next += 1;
    }

    fn flush(&mut self, _out: &mut Vec<SmoothedFrame>) {}

    fn reset(&mut self) {
        *self = ParticleFilter::new(self.config, self.seed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::smooth_clip;
    use crate::smooth::test_support::clip_from;

    #[test]
    fn is_reproducible_and_drifts_as_the_dimension_argument_predicts() {
        let slow = clip_from(60, |t, j, c| 0.002 * t + 0.05 * (j + c) as f64);
        let run = |seed| {
            smooth_clip(
                &mut ParticleFilter::new(ParticleConfig::default(), seed),
                &slow,
            )
        };
        let a = run(3);
        let poses = |frames: &[SmoothedFrame]| frames.iter().map(|f| f.pose).collect::<Vec<_>>();
        assert_eq!(poses(&a), poses(&run(3)));
        assert_ne!(poses(&a), poses(&run(4)));
        // Selection among 100 particles barely constrains 72 velocities, so each velocity random-walks
        // (σ_v·√t) and the position drifts like σ_v·t^1.5/√3: about 0.5 m after 60 frames even on slow,
        // noise-free motion. Early on it still follows.
        let error = |t: usize| (a[t].pose[2] - slow[t][2]).norm();
        assert!(error(5) < 0.03, "{}", error(5));
        assert!(error(59) > 0.1, "{}", error(59));
        // The same model with one cloud per joint stays on the motion.
        let per_joint = ParticleConfig {
            per_joint: true,
            ..ParticleConfig::default()
        };
        let b = smooth_clip(&mut ParticleFilter::new(per_joint, 3), &slow);
        assert!((b[59].pose[2] - slow[59][2]).norm() < 0.05);
    }

    #[test]
    fn many_particles_converge_to_the_kalman_filter_of_the_same_model() {
        // One coordinate follows an accelerating ramp with deterministic pseudo-noise of about ±5 cm.
        let frames = clip_from(150, |t, _, c| {
            if c == 0 {
                0.0003 * t * t + 0.05 * (t * 12.9898).sin()
            } else {
                0.0
            }
        });
        let (sp, sv, sm, iv) = (0.01, 0.005, 0.05, 0.05);
        let config = ParticleConfig {
            particles: 2000,
            position_sigma_m: sp,
            velocity_sigma_m: sv,
            measurement_sigma_m: sm,
            initial_velocity_sigma_m: iv,
            per_joint: true,
            ..ParticleConfig::default()
        };
        let particles = smooth_clip(&mut ParticleFilter::new(config, 5), &frames);
        // The exact posterior mean of the same linear-Gaussian model: Q = diag(σp², σv²), R = σm²,
        // starting at the first measurement with velocity variance iv².
        let f = nalgebra::Matrix2::new(1.0, 1.0, 0.0, 1.0);
        let q = nalgebra::Matrix2::new(sp * sp, 0.0, 0.0, sv * sv);
        let mut x = nalgebra::Vector2::new(frames[0][0].x, 0.0);
        let mut p = nalgebra::Matrix2::new(0.0, 0.0, 0.0, iv * iv);
        let mut gap = 0.0;
        for (t, frame) in frames.iter().enumerate() {
            if t > 0 {
                x = f * x;
                p = f * p * f.transpose() + q;
                let gain = nalgebra::Vector2::new(p[(0, 0)], p[(1, 0)]) / (p[(0, 0)] + sm * sm);
                x += gain * (frame[0].x - x.x);
                p -= gain * nalgebra::RowVector2::new(p[(0, 0)], p[(0, 1)]);
            }
            gap += (particles[t].pose[0].x - x.x).abs() / frames.len() as f64;
        }
        assert!(
            gap < 0.003,
            "particle mean is {gap} m from the Kalman mean on average"
        );
    }
}
