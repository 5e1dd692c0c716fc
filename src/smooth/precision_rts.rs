//! An uncertainty-aware temporal filter after a smoother that reports covariances: a constant-velocity
//! Rauch–Tung–Striebel smoother per joint whose measurement noise at each frame is the covariance the inner
//! smoother reported for it, run with a fixed lag.
//!
//! Model per joint, one step per frame: state (position, velocity) in 3-D, transition [[I, I], [0, I]], continuous
//! white-noise acceleration of spectral density q = σ_a² per axis (Q = q·[[I/3, I/2], [I/2, I]]), measurement of
//! the position with covariance Σ_t (the inner smoother's, m²). Frames the inner smoother is sure of pull the
//! trajectory to them, frames it doubts are bridged by the motion model. A frame is emitted when the forward
//! filter has seen `lag` frames after it, after a backward pass over those frames, so the look-ahead is the inner
//! smoother's plus `lag`. The reported covariance is the inner smoother's for the frame, not the filter's own
//! smoothed one: that one treats the inner smoother's errors as independent from frame to frame, while they are
//! correlated over its window, and claims far more certainty than the result has (2σ coverage 0.29 with `complex`
//! and 0.11 with `blazepose` noise on the validation performers, against 0.74 for a calibrated Gaussian).
//!
//! Bones: the filter moves every joint on its own, so the skeleton the inner smoother gave a frame is put back on
//! the result (for `hpstm` that is the one skeleton of the stream).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};

use super::{SmoothedFrame, Smoother, WHOLE_STREAM};
use crate::skeleton::{BONE_COUNT, JOINT_COUNT, Pose, bone_lengths, with_bone_lengths};

/// Settings of [`PrecisionRts`]; the default was chosen on the validation performers around `hpstm` (first 6000
/// frames, MPJPE mm with `complex` / `blazepose` noise; `hpstm` alone 15.50 / 25.59): σ_a 0.001 15.44 / 23.12,
/// 0.0015 14.98 / 23.28, 0.002 14.81 / 23.51, 0.003 14.75 / 23.97, 0.004 14.82 / 24.27 (lag 15, then 10 for 0.003),
/// the best geometric mean at 0.002; at that σ_a lag 2, 4, 8, 15, 30 gave 15.00 / 24.42, 14.80 / 23.59, 14.80 /
/// 23.55, 14.81 / 23.51, 14.82 / 23.51, so the lag is the shortest one within 0.1 mm of the longest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrecisionRtsConfig {
    /// Square root of the white-noise acceleration spectral density, m/frame^1.5.
    pub acceleration_sigma: f64,
    /// Frames after a frame the backward pass looks at before the frame is emitted.
    pub lag_frames: usize,
}

/// One joint's filtered state after a frame, and the predicted covariance that led to it.
#[derive(Clone, Copy)]
struct JointStep {
    state: Vector6<f64>,
    covariance: Matrix6<f64>,
    predicted: Matrix6<f64>,
}

/// The filter around an inner smoother; see the module documentation.
pub struct PrecisionRts {
    inner: Box<dyn Smoother>,
    config: PrecisionRtsConfig,
    transition: Matrix6<f64>,
    process: Matrix6<f64>,
    /// Forward steps of the frames not yet emitted, oldest first.
    steps: VecDeque<[JointStep; JOINT_COUNT]>,
    /// The inner smoother's bone lengths and covariance of the same frames.
    inner_frames: VecDeque<([f64; BONE_COUNT], Option<Box<[Matrix3<f64>; JOINT_COUNT]>>)>,
    /// Index of the oldest frame in `steps`.
    first: u64,
    /// The inner smoother's output of this push.
    scratch: Vec<SmoothedFrame>,
}

impl Default for PrecisionRtsConfig {
    fn default() -> Self {
        Self {
            acceleration_sigma: 0.002,
            lag_frames: 4,
        }
    }
}

/// The suffix that puts the filter after a registry method (`hpstm-rts`, `hpstm-k2-rts`).
pub const SUFFIX: &str = "-rts";

impl PrecisionRts {
    /// Wraps `inner`, whose frames must carry covariances (frames without one count as unknown, 1 m²).
    pub fn new(inner: Box<dyn Smoother>, config: PrecisionRtsConfig) -> Self {
        let q = config.acceleration_sigma.powi(2);
        let i = Matrix3::<f64>::identity();
        let mut transition = Matrix6::identity();
        transition.fixed_view_mut::<3, 3>(0, 3).copy_from(&i);
        let mut process = Matrix6::zeros();
        process.fixed_view_mut::<3, 3>(0, 0).copy_from(&(i * (q / 3.0)));
        process.fixed_view_mut::<3, 3>(0, 3).copy_from(&(i * (q / 2.0)));
        process.fixed_view_mut::<3, 3>(3, 0).copy_from(&(i * (q / 2.0)));
        process.fixed_view_mut::<3, 3>(3, 3).copy_from(&(i * q));
        Self {
            inner,
            config,
            transition,
            process,
            steps: VecDeque::new(),
            inner_frames: VecDeque::new(),
            first: 0,
            scratch: Vec::new(),
        }
    }

    fn filter(&mut self, frame: &SmoothedFrame) {
        let unknown = [Matrix3::identity(); JOINT_COUNT];
        let measured = frame.covariance.as_deref().unwrap_or(&unknown);
        let previous = self.steps.back().copied();
        let step: [JointStep; JOINT_COUNT] = std::array::from_fn(|j| {
            let z = frame.pose[j];
            let r = measured[j];
            match previous {
                None => {
                    // Start at the first measurement, at rest, the velocity uncertain by 0.1 m/frame.
                    let mut covariance = Matrix6::zeros();
                    covariance.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
                    covariance
                        .fixed_view_mut::<3, 3>(3, 3)
                        .copy_from(&(Matrix3::identity() * 0.01));
                    JointStep {
                        state: Vector6::new(z.x, z.y, z.z, 0.0, 0.0, 0.0),
                        covariance,
                        predicted: covariance,
                    }
                }
                Some(before) => {
                    let f = self.transition;
                    let state = f * before[j].state;
                    let predicted = f * before[j].covariance * f.transpose() + self.process;
                    let innovation = predicted.fixed_view::<3, 3>(0, 0) + r;
                    let Some(inverse) = innovation.try_inverse() else {
                        return JointStep {
                            state,
                            covariance: predicted,
                            predicted,
                        };
                    };
                    let gain: SMatrix<f64, 6, 3> = predicted.fixed_view::<6, 3>(0, 0) * inverse;
                    let residual: Vector3<f64> = z - state.fixed_rows::<3>(0);
                    let mut h = SMatrix::<f64, 3, 6>::zeros();
                    h.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
                    JointStep {
                        state: state + gain * residual,
                        covariance: (Matrix6::identity() - gain * h) * predicted,
                        predicted,
                    }
                }
            }
        });
        self.steps.push_back(step);
        self.inner_frames
            .push_back((bone_lengths(&frame.pose), frame.covariance.clone()));
    }

    /// Emits the oldest frame after a backward pass over every later step held.
    fn emit_oldest(&mut self, out: &mut Vec<SmoothedFrame>) {
        let Some(newest) = self.steps.back() else {
            return;
        };
        let f = self.transition;
        let mut smoothed: [(Vector6<f64>, Matrix6<f64>); JOINT_COUNT] =
            std::array::from_fn(|j| (newest[j].state, newest[j].covariance));
        for t in (0..self.steps.len().saturating_sub(1)).rev() {
            let (now, next) = (&self.steps[t], &self.steps[t + 1]);
            for (j, (state, covariance)) in smoothed.iter_mut().enumerate() {
                let gain = match next[j].predicted.try_inverse() {
                    Some(inverse) => now[j].covariance * f.transpose() * inverse,
                    None => Matrix6::zeros(),
                };
                let new_state = now[j].state + gain * (*state - f * now[j].state);
                let new_covariance = now[j].covariance
                    + gain * (*covariance - next[j].predicted) * gain.transpose();
                *state = new_state;
                *covariance = new_covariance;
            }
        }
        let filtered: Pose = std::array::from_fn(|j| smoothed[j].0.fixed_rows::<3>(0).into_owned());
        let (pose, covariance) = match self.inner_frames.pop_front() {
            Some((lengths, covariance)) => (with_bone_lengths(&filtered, &lengths), covariance),
            None => (filtered, None),
        };
        out.push(SmoothedFrame {
            index: self.first,
            pose,
            covariance,
        });
        self.steps.pop_front();
        self.first += 1;
    }

    fn take_inner(&mut self, out: &mut Vec<SmoothedFrame>) {
        let frames = std::mem::take(&mut self.scratch);
        for frame in &frames {
            self.filter(frame);
            if self.steps.len() > self.config.lag_frames {
                self.emit_oldest(out);
            }
        }
        self.scratch = frames;
        self.scratch.clear();
    }
}

impl Smoother for PrecisionRts {
    fn name(&self) -> String {
        format!(
            "{} + rts(sigma_a {}, lag {})",
            self.inner.name(),
            self.config.acceleration_sigma,
            self.config.lag_frames
        )
    }

    fn lookahead_frames(&self) -> usize {
        match self.inner.lookahead_frames() {
            WHOLE_STREAM => WHOLE_STREAM,
            inner => inner.saturating_add(self.config.lag_frames),
        }
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        let mut scratch = std::mem::take(&mut self.scratch);
        self.inner.push(pose, &mut scratch);
        self.scratch = scratch;
        self.take_inner(out);
    }

    fn flush(&mut self, out: &mut Vec<SmoothedFrame>) {
        let mut scratch = std::mem::take(&mut self.scratch);
        self.inner.flush(&mut scratch);
        self.scratch = scratch;
        self.take_inner(out);
        while !self.steps.is_empty() {
            self.emit_oldest(out);
        }
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.steps.clear();
        self.inner_frames.clear();
        self.first = 0;
        self.scratch.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::smooth_clip;
    use crate::smooth::test_support::clip_from;

    /// Passes poses through and reports σ² = 1 cm² on every joint, except on the frames of `doubted`, where it
    /// reports 1 m² (and the pose is off by 30 cm).
    struct Reporting {
        next: u64,
        doubted: std::ops::Range<u64>,
    }

    impl Smoother for Reporting {
        fn name(&self) -> String {
            "reporting".into()
        }
        fn lookahead_frames(&self) -> usize {
            0
        }
        fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
            let doubted = self.doubted.contains(&self.next);
            let offset = if doubted { 0.3 } else { 0.0 };
            let variance = if doubted { 1.0 } else { 1e-4 };
            out.push(SmoothedFrame {
                index: self.next,
                pose: pose.map(|p| p + Vector3::new(offset, 0.0, 0.0)),
                covariance: Some(Box::new([Matrix3::identity() * variance; JOINT_COUNT])),
            });
            self.next += 1;
        }
        fn flush(&mut self, _out: &mut Vec<SmoothedFrame>) {}
        fn reset(&mut self) {
            self.next = 0;
        }
    }

    fn filter(doubted: std::ops::Range<u64>) -> PrecisionRts {
        PrecisionRts::new(
            Box::new(Reporting { next: 0, doubted }),
            PrecisionRtsConfig::default(),
        )
    }

    #[test]
    fn every_frame_comes_once_in_order_and_the_look_ahead_adds_the_lag() {
        let line = clip_from(50, |t, j, c| 0.01 * t + 0.1 * (j + c) as f64);
        let mut rts = filter(0..0);
        assert_eq!(rts.lookahead_frames(), PrecisionRtsConfig::default().lag_frames);
        let mut out = Vec::new();
        for (pushed, pose) in line.iter().enumerate() {
            rts.push(pose, &mut out);
            // A frame comes out once `lag` later frames are in.
            assert_eq!(out.len(), (pushed + 1).saturating_sub(rts.config.lag_frames));
        }
        rts.flush(&mut out);
        assert!(out.iter().enumerate().all(|(i, f)| f.index == i as u64));
        assert_eq!(out.len(), line.len());
    }

    #[test]
    fn a_frame_the_inner_smoother_doubts_is_bridged_by_the_motion() {
        let line = clip_from(80, |t, j, c| 0.005 * t + 0.1 * (j + c) as f64);
        let out = smooth_clip(&mut filter(40..43), &line);
        for (frame, truth) in out.iter().zip(&line).skip(10) {
            // Trusted frames are followed, the three doubted ones (30 cm off) hardly move the result.
            assert!((frame.pose[5] - truth[5]).norm() < 0.01, "frame {}", frame.index);
        }
        // The reported covariance is the inner smoother's.
        let doubted = out[41].covariance.as_ref().map(|c| c[0][(0, 0)]);
        assert_eq!(doubted, Some(1.0));
    }

    #[test]
    fn the_inner_smoothers_bones_are_put_back() {
        let moving = clip_from(60, |t, j, c| {
            0.1 * (j * 3 + c) as f64 + 0.05 * (0.2 * t + j as f64).sin()
        });
        let out = smooth_clip(&mut filter(0..0), &moving);
        for (frame, pose) in out.iter().zip(&moving) {
            let (a, b) = (bone_lengths(&frame.pose), bone_lengths(pose));
            assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9));
        }
    }
}
