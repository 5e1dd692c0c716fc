//! Savitzky–Golay smoothing: a least-squares polynomial fitted to a centred window, evaluated at its centre, per
//! joint and coordinate. Window 15, order 3 and mirror ends (x₋ₖ = xₖ, the edge sample not repeated) are the
//! paper's baseline settings. Look-ahead: half the window.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Vector3};

use super::{SmoothedFrame, Smoother};
use crate::skeleton::{JOINT_COUNT, Pose};

/// Savitzky–Golay settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SavGolConfig {
    /// Odd window length in frames.
    pub window: usize,
    /// Polynomial order, below the window length.
    pub order: usize,
}

impl Default for SavGolConfig {
    fn default() -> Self {
        SavGolConfig {
            window: 15,
            order: 3,
        }
    }
}

/// The streaming Savitzky–Golay smoother.
pub struct SavitzkyGolay {
    config: SavGolConfig,
    half: usize,
    weights: Vec<f64>,
    /// The most recent frames, oldest first; `first_index` is the stream index of the front.
    buffer: VecDeque<Pose>,
    first_index: usize,
    received: usize,
    emitted: usize,
}

/// Centre-point weights of the least-squares polynomial fit of `order` over offsets −half..=half.
pub fn centre_weights(half: usize, order: usize) -> Vec<f64> {
    let size = 2 * half + 1;
    let order = order.min(size - 1);
    let design = DMatrix::from_fn(size, order + 1, |row, power| {
        (row as f64 - half as f64).powi(power as i32)
    });
    // The fitted value at offset 0 is the constant coefficient: row 0 of (AᵀA)⁻¹Aᵀ.
    let normal = design.transpose() * &design;
    let Some(inverse) = normal.try_inverse() else {
        return (0..size)
            .map(|k| if k == half { 1.0 } else { 0.0 })
            .collect();
    };
    let projector = inverse * design.transpose();
    let row: DVector<f64> = projector.row(0).transpose();
    row.iter().copied().collect()
}

impl SavitzkyGolay {
    /// A filter of `config`'s window and order; an even window is widened by one frame to centre it.
    pub fn new(config: SavGolConfig) -> Self {
        let window = if config.window.is_multiple_of(2) {
            config.window + 1
        } else {
            config.window.max(1)
        };
        let half = window / 2;
        let config = SavGolConfig {
            window,
            order: config.order,
        };
        SavitzkyGolay {
            config,
            half,
            weights: centre_weights(half, config.order),
            buffer: VecDeque::with_capacity(window + 1),
            first_index: 0,
            received: 0,
            emitted: 0,
        }
    }

    /// Frame `index` of a stream of `length` frames (so far), with mirror reflection at both ends.
    fn frame(&self, index: i64, length: usize) -> &Pose {
        let n = length as i64;
        let mut i = index;
        // Repeated folding keeps windows longer than the stream inside it.
        if n > 1 {
            loop {
                if i < 0 {
                    i = -i;
                } else if i >= n {
                    i = 2 * (n - 1) - i;
                } else {
                    break;
                }
            }
        } else {
            i = 0;
        }
        let offset = (i as usize).saturating_sub(self.first_index);
        &self.buffer[offset.min(self.buffer.len() - 1)]
    }

    fn emit(&mut self, length: usize, out: &mut Vec<SmoothedFrame>) {
        let t = self.emitted as i64;
        let mut pose = [Vector3::zeros(); JOINT_COUNT];
        for (k, weight) in self.weights.iter().enumerate() {
            let source = self.frame(t - self.half as i64 + k as i64, length);
            for (p, s) in pose.iter_mut().zip(source) {
                *p += s * *weight;
            }
        }
        out.push(SmoothedFrame {
            index: self.emitted as u64,
            pose,
            covariance: None,
        });
        self.emitted += 1;
        // Keep what the next output still needs: frames from (emitted − half) on. The start mirror reads indices
        // up to half − t, which are kept while t < half because nothing is dropped before then.
        let keep_from = self.emitted.saturating_sub(self.half);
        while self.first_index < keep_from && self.buffer.len() > 1 {
            self.buffer.pop_front();
            self.first_index += 1;
        }
    }
}

impl Smoother for SavitzkyGolay {
    fn name(&self) -> String {
        format!("savgol({}, {})", self.config.window, self.config.order)
    }

    fn lookahead_frames(&self) -> usize {
        self.half
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        self.buffer.push_back(*pose);
        self.received += 1;
        while self.emitted + self.half < self.received {
            // Frame t + half has arrived, so only the start mirror can apply here.
            self.emit(self.received, out);
        }
    }

    fn flush(&mut self, out: &mut Vec<SmoothedFrame>) {
        let length = self.received;
        while self.emitted < length {
            self.emit(length, out);
        }
    }

    fn reset(&mut self) {
        *self = SavitzkyGolay::new(self.config);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::test_support::{check_stream_contract, clip_from};

    #[test]
    fn weights_match_the_published_5_point_quadratic() {
        // Savitzky & Golay's table: (−3, 12, 17, 12, −3) / 35.
        let weights = centre_weights(2, 2);
        for (w, expected) in weights.iter().zip([-3.0, 12.0, 17.0, 12.0, -3.0]) {
            assert!((w - expected / 35.0).abs() < 1e-12);
        }
    }

    #[test]
    fn a_cubic_passes_through_exactly_away_from_the_ends() {
        let cubic = |t: f64, j: usize, c: usize| {
            let a = 0.01 * (j + c) as f64;
            0.3 - 0.02 * t + a * t * t - 0.0004 * t * t * t
        };
        let frames = clip_from(60, cubic);
        let mut smoother = SavitzkyGolay::new(SavGolConfig::default());
        let smoothed = check_stream_contract(&mut smoother, &frames);
        for t in 7..53 {
            for j in 0..JOINT_COUNT {
                assert!(
                    (smoothed[t][j] - frames[t][j]).norm() < 1e-9,
                    "frame {t} joint {j}"
                );
            }
        }
        // Near the ends the mirror padding is not a cubic, so the fit differs there.
        assert!((smoothed[0][5] - frames[0][5]).norm() > 1e-6);
    }
}
