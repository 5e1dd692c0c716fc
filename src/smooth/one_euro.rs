//! The One-Euro filter (Casiez, Roussel & Vogel 2012), per joint coordinate: a first-order low-pass whose cutoff
//! rises with the filtered speed, cutoff = min_cutoff + β·|ẋ|. Causal, no look-ahead.
//!
//! Units: positions in metres, speeds in m/s, cutoffs in Hz at the stream's frame rate. The default is the
//! setting chosen on the validation split under the `complex` noise profile (`esfp eval --tune-one-euro`).

use nalgebra::Vector3;

use super::{SmoothedFrame, Smoother};
use crate::skeleton::{JOINT_COUNT, Pose};

/// One-Euro settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct OneEuroConfig {
    /// The stream's frame rate, frames/s (the filter's time step is its inverse).
    pub fps: f64,
    /// Cutoff of the position filter at rest, Hz: lower is smoother and lags more.
    pub min_cutoff_hz: f64,
    /// Speed coefficient: the cutoff grows by β·|speed| (m/s), so fast motion lags less.
    pub beta: f64,
    /// Cutoff of the filter on the speed estimate, Hz.
    pub derivative_cutoff_hz: f64,
}

impl Default for OneEuroConfig {
    fn default() -> Self {
        OneEuroConfig {
            fps: crate::motion::TARGET_FPS,
            min_cutoff_hz: TUNED_MIN_CUTOFF_HZ,
            beta: TUNED_BETA,
            derivative_cutoff_hz: 1.0,
        }
    }
}

/// Chosen on the validation split (see the module docs).
pub const TUNED_MIN_CUTOFF_HZ: f64 = 0.3;
/// β chosen with [`TUNED_MIN_CUTOFF_HZ`] on the validation split.
pub const TUNED_BETA: f64 = 3.0;

/// The grid the tuning searches: min_cutoff (Hz) × β.
pub const TUNING_MIN_CUTOFFS_HZ: &[f64] = &[0.1, 0.3, 0.5, 1.0, 1.5, 2.0, 3.0];
/// The β values of the same grid.
pub const TUNING_BETAS: &[f64] = &[0.0, 0.1, 0.3, 0.7, 1.5, 3.0, 5.0, 10.0, 20.0, 40.0];

/// The streaming One-Euro filter.
pub struct OneEuro {
    config: OneEuroConfig,
    state: Option<(Pose, Pose)>,
    next: u64,
}

fn smoothing_factor(cutoff_hz: f64, fps: f64) -> f64 {
    let tau = 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz.max(1e-9));
    1.0 / (1.0 + tau * fps)
}

impl OneEuro {
    /// A filter with no state yet: the first frame passes through unchanged.
    pub fn new(config: OneEuroConfig) -> Self {
        OneEuro {
            config,
            state: None,
            next: 0,
        }
    }
}

impl Smoother for OneEuro {
    fn name(&self) -> String {
        format!(
            "one-euro(min_cutoff {} Hz, beta {})",
            self.config.min_cutoff_hz, self.config.beta
        )
    }

    fn lookahead_frames(&self) -> usize {
        0
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        let c = self.config;
        let filtered = match &mut self.state {
            None => {
                self.state = Some((*pose, [Vector3::zeros(); JOINT_COUNT]));
                *pose
            }
            Some((previous, speed)) => {
                let alpha_speed = smoothing_factor(c.derivative_cutoff_hz, c.fps);
                for j in 0..JOINT_COUNT {
                    for axis in 0..3 {
                        let raw_speed = (pose[j][axis] - previous[j][axis]) * c.fps;
                        let s = speed[j][axis] + alpha_speed * (raw_speed - speed[j][axis]);
                        speed[j][axis] = s;
                        let alpha = smoothing_factor(c.min_cutoff_hz + c.beta * s.abs(), c.fps);
                        previous[j][axis] += alpha * (pose[j][axis] - previous[j][axis]);
                    }
                }
                *previous
            }
        };
        out.push(SmoothedFrame {
            index: self.next,
            pose: filtered,
            covariance: None,
        });
        self.next += 1;
    }

    fn flush(&mut self, _out: &mut Vec<SmoothedFrame>) {}

    fn reset(&mut self) {
        self.state = None;
        self.next = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::smooth_clip;
    use crate::smooth::test_support::clip_from;

    #[test]
    fn a_constant_stays_and_a_step_is_followed_faster_with_beta() {
        let steady = clip_from(10, |_, j, c| (j + c) as f64 * 0.1);
        let mut filter = OneEuro::new(OneEuroConfig::default());
        for frame in smooth_clip(&mut filter, &steady) {
            assert!((frame.pose[3] - steady[0][3]).norm() < 1e-12);
        }
        let step = clip_from(20, |t, _, _| if t < 5.0 { 0.0 } else { 1.0 });
        let lag = |beta: f64| {
            let mut filter = OneEuro::new(OneEuroConfig {
                beta,
                min_cutoff_hz: 0.5,
                ..OneEuroConfig::default()
            });
            let out = smooth_clip(&mut filter, &step);
            1.0 - out[8].pose[0].x
        };
        assert!(lag(0.0) > 0.3 && lag(5.0) < lag(0.0));
    }
}
