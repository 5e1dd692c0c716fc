//! Constant-velocity Kalman filtering per joint coordinate, causal ([`Kalman::causal`]) or followed by the
//! Rauch–Tung–Striebel backward pass over the whole stream ([`Kalman::rts`], offline).
//!
//! Model per coordinate, one step per frame: state (position m, velocity m/frame), transition [[1, 1], [0, 1]],
//! continuous white-noise acceleration of spectral density q = σ_a² (Q = q·[[1/3, 1/2], [1/2, 1]]), measurement
//! of position with variance σ_m². Every coordinate shares the model, so the covariances and gains do not depend
//! on the data and are computed once per frame for all 72 coordinates. The position variance is reported as an
//! isotropic per-joint covariance.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::{SmoothedFrame, Smoother, WHOLE_STREAM};
use crate::skeleton::{JOINT_COUNT, Pose};

const COORDINATES: usize = JOINT_COUNT * 3;

/// Kalman settings (metres, frames).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct KalmanConfig {
    /// Measurement noise standard deviation, m.
    pub measurement_sigma_m: f64,
    /// Square root of the white-noise acceleration spectral density, m/frame^1.5.
    pub acceleration_sigma: f64,
}

impl Default for KalmanConfig {
    /// Chosen on the validation split under the `complex` profile (`esfp eval --tune`).
    fn default() -> Self {
        KalmanConfig {
            measurement_sigma_m: 0.04,
            acceleration_sigma: 0.008,
        }
    }
}

/// The grid `esfp eval --tune kalman` searches.
pub const TUNING_MEASUREMENT_SIGMAS_M: &[f64] = &[0.02, 0.04, 0.08];
/// The acceleration σ of the same grid (process noise, m/frame²).
pub const TUNING_ACCELERATION_SIGMAS: &[f64] = &[0.001, 0.002, 0.004, 0.008, 0.016];

/// The constant-velocity Kalman filter or RTS smoother.
pub struct Kalman {
    config: KalmanConfig,
    offline: bool,
    transition: Matrix2<f64>,
    process: Matrix2<f64>,
    /// Filtered state per coordinate and its (shared) covariance.
    state: Vec<Vector2<f64>>,
    covariance: Matrix2<f64>,
    started: bool,
    next: u64,
    /// Offline only: filtered and predicted states and covariances of every frame.
    history: Vec<FilterStep>,
}

/// One frame of the forward pass, kept for the RTS backward pass: the filtered state per coordinate, its
/// covariance, and the predicted covariance.
type FilterStep = (Vec<Vector2<f64>>, Matrix2<f64>, Matrix2<f64>);

impl Kalman {
    /// The causal forward filter: emits x(t | frames ≤ t) at once.
    pub fn causal(config: KalmanConfig) -> Self {
        Kalman::new(config, false)
    }

    /// The RTS smoother: emits x(t | all frames) at the end of the stream.
    pub fn rts(config: KalmanConfig) -> Self {
        Kalman::new(config, true)
    }

    fn new(config: KalmanConfig, offline: bool) -> Self {
        let q = config.acceleration_sigma.powi(2);
        Kalman {
            config,
            offline,
            transition: Matrix2::new(1.0, 1.0, 0.0, 1.0),
            process: Matrix2::new(q / 3.0, q / 2.0, q / 2.0, q),
            state: vec![Vector2::zeros(); COORDINATES],
            covariance: Matrix2::zeros(),
            started: false,
            next: 0,
            history: Vec::new(),
        }
    }

    fn pose_of(states: &[Vector2<f64>]) -> Pose {
        std::array::from_fn(|j| {
            Vector3::new(states[3 * j].x, states[3 * j + 1].x, states[3 * j + 2].x)
        })
    }

    fn covariance_of(p: &Matrix2<f64>) -> Option<Box<[Matrix3<f64>; JOINT_COUNT]>> {
        Some(Box::new([Matrix3::identity() * p[(0, 0)]; JOINT_COUNT]))
    }
}

impl Smoother for Kalman {
    fn name(&self) -> String {
        let kind = if self.offline { "kalman-rts" } else { "kalman" };
        format!(
            "{kind}(sigma_m {} m, sigma_a {})",
            self.config.measurement_sigma_m, self.config.acceleration_sigma
        )
    }

    fn lookahead_frames(&self) -> usize {
        if self.offline { WHOLE_STREAM } else { 0 }
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        let r = self.config.measurement_sigma_m.powi(2);
        let measurement = |k: usize| pose[k / 3][k % 3];
        let predicted_covariance;
        if self.started {
            let f = self.transition;
            predicted_covariance = f * self.covariance * f.transpose() + self.process;
            let innovation_variance = predicted_covariance[(0, 0)] + r;
            let gain = Vector2::new(predicted_covariance[(0, 0)], predicted_covariance[(1, 0)])
                / innovation_variance;
            for (k, state) in self.state.iter_mut().enumerate() {
                let predicted = f * *state;
                *state = predicted + gain * (measurement(k) - predicted.x);
            }
            let h_row = nalgebra::RowVector2::new(1.0, 0.0);
            self.covariance = (Matrix2::identity() - gain * h_row) * predicted_covariance;
        } else {
            // Start at the first measurement, at rest, with the velocity uncertain by 0.1 m/frame (3 m/s).
            for (k, state) in self.state.iter_mut().enumerate() {
                *state = Vector2::new(measurement(k), 0.0);
            }
            self.covariance = Matrix2::new(r, 0.0, 0.0, 0.01);
            predicted_covariance = self.covariance;
            self.started = true;
        }
        if self.offline {
            self.history
                .push((self.state.clone(), self.covariance, predicted_covariance));
        } else {
            out.push(SmoothedFrame {
                index: self.next,
                pose: Kalman::pose_of(&self.state),
                covariance: Kalman::covariance_of(&self.covariance),
            });
        }
        self.next += 1;
    }

    fn flush(&mut self, out: &mut Vec<SmoothedFrame>) {
        if !self.offline {
            return;
        }
        let history = std::mem::take(&mut self.history);
        let Some((last_state, last_covariance, _)) = history.last() else {
            return;
        };
        let mut smoothed = vec![(last_state.clone(), *last_covariance)];
        for t in (0..history.len() - 1).rev() {
            let (filtered, filtered_cov, _) = &history[t];
            let (_, _, next_predicted_cov) = &history[t + 1];
            let (next_smoothed, next_smoothed_cov) = &smoothed[smoothed.len() - 1];
            let f = self.transition;
            let gain = match next_predicted_cov.try_inverse() {
                Some(inverse) => filtered_cov * f.transpose() * inverse,
                None => Matrix2::zeros(),
            };
            let states: Vec<Vector2<f64>> = filtered
                .iter()
                .zip(next_smoothed)
                .map(|(x, x_next)| x + gain * (x_next - f * x))
                .collect();
            let cov =
                filtered_cov + gain * (next_smoothed_cov - next_predicted_cov) * gain.transpose();
            smoothed.push((states, cov));
        }
        for (t, (states, cov)) in smoothed.iter().rev().enumerate() {
            out.push(SmoothedFrame {
                index: t as u64,
                pose: Kalman::pose_of(states),
                covariance: Kalman::covariance_of(cov),
            });
        }
    }

    fn reset(&mut self) {
        *self = Kalman::new(self.config, self.offline);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::smooth_clip;
    use crate::smooth::test_support::clip_from;

    #[test]
    fn constant_velocity_motion_is_tracked_and_rts_beats_the_filter_on_noise() {
        let line = clip_from(200, |t, j, c| 0.01 * t + 0.1 * (j + c) as f64);
        let config = KalmanConfig::default();
        let filtered = smooth_clip(&mut Kalman::causal(config), &line);
        assert!((filtered[199].pose[4] - line[199][4]).norm() < 1e-3);
        // Deterministic pseudo-noise: ±3 cm alternating with a slow pattern.
        let noisy = clip_from(200, |t, j, c| {
            0.01 * t + 0.03 * ((t * 2.3 + j as f64 + c as f64).sin())
        });
        let truth = clip_from(200, |t, _, _| 0.01 * t);
        let error = |frames: &[SmoothedFrame]| {
            frames
                .iter()
                .zip(&truth)
                .map(|(f, t)| (f.pose[0] - t[0]).norm())
                .sum::<f64>()
                / 200.0
        };
        let causal = error(&smooth_clip(&mut Kalman::causal(config), &noisy));
        let offline_frames = smooth_clip(&mut Kalman::rts(config), &noisy);
        let offline = error(&offline_frames);
        assert!(offline < causal, "rts {offline} vs causal {causal}");
        let variance = offline_frames[100].covariance.as_ref().unwrap()[0][(0, 0)];
        assert!(variance > 0.0 && variance < config.measurement_sigma_m.powi(2));
    }
}
