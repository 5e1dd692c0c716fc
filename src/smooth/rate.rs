//! A source faster than the smoothers' own rate: resampled onto a 30 fps grid for the smoother and back.
//!
//! Every smoother here counts frames (Savitzky–Golay's 15-frame window, the Transformer's 31-frame windows trained
//! at 30 fps, the classical filters' per-frame noise), so at 60 fps it would smooth over half the time it was
//! designed or trained for. Measured with `training/frame_rate_check.py` (`training/results/frame-rate/`): on the
//! raw-CMU clip and the demo skeleton with the estimator's noise, smoothing at the source's own 50 or 60 fps left
//! 4–14 % more error than smoothing the same input resampled to 30 fps, for both savgol and hpstm; at 24 fps the
//! resampling helped one clip and hurt the other, so slower sources are smoothed as they are.
//!
//! Contract ([`AtModelRate`]): one output per source frame, in order, like any [`Smoother`]. Grid frame k (time
//! k/30 s from the stream's first frame) is the linear blend of the two source frames around it, pushed as soon as
//! the later one has arrived; source frame i (time i/fps) is the blend of the two smoothed grid frames around it
//! (poses and covariances), emitted as soon as both are out. At the end the last source pose is held to the next
//! grid time, so the tail needs no extrapolation. The look-ahead is counted in source frames and is about the
//! inner smoother's, in seconds.

use std::collections::VecDeque;
use std::ops::DerefMut;

use super::{SmoothedFrame, Smoother, WHOLE_STREAM};
use crate::motion::TARGET_FPS;
use crate::skeleton::Pose;

/// Sources up to this rate are smoothed as they come (a camera's nominal 30 fps may read 30.3).
pub const PASS_THROUGH_MAX_FPS: f64 = TARGET_FPS * 1.05;

/// Whether a source of `source_fps` is resampled: faster than [`PASS_THROUGH_MAX_FPS`] (a rate that is not a
/// positive number is taken as it comes).
pub fn resamples(source_fps: f64) -> bool {
    source_fps.is_finite() && source_fps > PASS_THROUGH_MAX_FPS
}

/// `inner` for a stream of `source_fps` frames per second: itself, or wrapped in [`AtModelRate`] where
/// [`resamples`] says so.
pub fn for_source_rate(inner: Box<dyn Smoother>, source_fps: f64) -> Box<dyn Smoother> {
    if resamples(source_fps) {
        Box::new(AtModelRate::new(inner, source_fps))
    } else {
        inner
    }
}

/// [`crate::smooth::smooth_clip`] for a clip of `source_fps`, through [`AtModelRate`] where [`resamples`] says so.
pub fn smooth_clip_at<'a>(
    smoother: &mut (dyn Smoother + 'a),
    frames: &[Pose],
    source_fps: f64,
) -> Vec<SmoothedFrame> {
    if resamples(source_fps) {
        super::smooth_clip(&mut AtModelRate::new(smoother, source_fps), frames)
    } else {
        super::smooth_clip(smoother, frames)
    }
}

/// The setting and the look-ahead (source frames) of `smoother` as [`smooth_clip_at`] runs it at `source_fps`.
pub fn described_at<'a>(smoother: &mut (dyn Smoother + 'a), source_fps: f64) -> (String, usize) {
    if resamples(source_fps) {
        let wrapped = AtModelRate::new(smoother, source_fps);
        (wrapped.name(), wrapped.lookahead_frames())
    } else {
        (smoother.name(), smoother.lookahead_frames())
    }
}

/// A smoother run on a 30 fps resampling of a faster stream (see the module's contract); `S` owns or borrows it.
pub struct AtModelRate<S> {
    inner: S,
    source_fps: f64,
    /// Source frames pushed since the stream began.
    pushed: u64,
    /// The last source pose pushed.
    last: Option<Pose>,
    /// Grid frames pushed into the inner smoother.
    grid_pushed: u64,
    /// Smoothed grid frames not yet needed by every source frame, with their grid index; the oldest first.
    grid_out: VecDeque<SmoothedFrame>,
    /// Source frames emitted.
    emitted: u64,
    scratch: Vec<SmoothedFrame>,
}

impl<'a, S: DerefMut<Target = dyn Smoother + 'a>> AtModelRate<S> {
    /// `inner` run at 30 fps on a stream of `source_fps`.
    pub fn new(inner: S, source_fps: f64) -> Self {
        AtModelRate {
            inner,
            source_fps,
            pushed: 0,
            last: None,
            grid_pushed: 0,
            grid_out: VecDeque::new(),
            emitted: 0,
            scratch: Vec::new(),
        }
    }

    /// Position of source frame `i` on the grid, in grid frames.
    fn on_grid(&self, i: u64) -> f64 {
        i as f64 * TARGET_FPS / self.source_fps
    }

    /// Pushes the grid frames whose time has been reached by source frame `i` (`pose`, after `self.last`).
    fn push_grid_up_to(&mut self, i: u64, pose: &Pose) {
        let position = self.on_grid(i);
        while (self.grid_pushed as f64) <= position + 1e-9 {
            let k = self.grid_pushed as f64;
            let grid_pose = match &self.last {
                // The grid time lies between source frames i − 1 and i.
                Some(previous) if position > k + 1e-9 => {
                    let before = self.on_grid(i - 1);
                    let fraction = ((k - before) / (position - before)).clamp(0.0, 1.0);
                    blend_poses(previous, pose, fraction)
                }
                _ => *pose,
            };
            self.inner.push(&grid_pose, &mut self.scratch);
            self.grid_pushed += 1;
        }
        self.grid_out.extend(self.scratch.drain(..));
    }

    /// Emits every source frame whose two surrounding smoothed grid frames are out; `all` at the end of the stream
    /// emits the rest from the last grid frames.
    fn emit(&mut self, out: &mut Vec<SmoothedFrame>, all: bool) {
        while self.emitted < self.pushed {
            let position = self.on_grid(self.emitted);
            let Some(first) = self.grid_out.front() else {
                return;
            };
            let below = (position + 1e-9).floor().max(first.index as f64) as u64;
            let offset = (below - first.index) as usize;
            let (Some(low), high) = (self.grid_out.get(offset), self.grid_out.get(offset + 1))
            else {
                return;
            };
            let fraction = (position - below as f64).clamp(0.0, 1.0);
            let frame = match high {
                Some(high) => blend_frames(low, high, fraction),
                None if fraction <= 1e-9 || all => low.clone(),
                None => return,
            };
            out.push(SmoothedFrame {
                index: self.emitted,
                ..frame
            });
            self.emitted += 1;
            // Grid frames wholly before the next source frame are no longer needed.
            let next = self.on_grid(self.emitted);
            while self
                .grid_out
                .get(1)
                .is_some_and(|second| (second.index as f64) <= next + 1e-9)
            {
                self.grid_out.pop_front();
            }
        }
    }
}

fn blend_poses(a: &Pose, b: &Pose, fraction: f64) -> Pose {
    std::array::from_fn(|j| a[j] + (b[j] - a[j]) * fraction)
}

fn blend_frames(a: &SmoothedFrame, b: &SmoothedFrame, fraction: f64) -> SmoothedFrame {
    SmoothedFrame {
        index: a.index,
        pose: blend_poses(&a.pose, &b.pose, fraction),
        covariance: match (&a.covariance, &b.covariance) {
            (Some(ca), Some(cb)) => Some(Box::new(std::array::from_fn(|j| {
                ca[j] + (cb[j] - ca[j]) * fraction
            }))),
            (Some(c), None) | (None, Some(c)) => Some(c.clone()),
            (None, None) => None,
        },
    }
}

impl<'a, S: DerefMut<Target = dyn Smoother + 'a> + Send> Smoother for AtModelRate<S> {
    fn name(&self) -> String {
        format!(
            "{} at {TARGET_FPS} fps (resampled from {:.4} fps)",
            self.inner.name(),
            self.source_fps
        )
    }

    fn lookahead_frames(&self) -> usize {
        let inner = self.inner.lookahead_frames();
        if inner == WHOLE_STREAM {
            return WHOLE_STREAM;
        }
        // Source frame i waits for grid frame ceil(position) + inner, which waits for the source frame at or after
        // its time; the least of that wait over the frames is what every frame is guaranteed to wait.
        let ratio = self.source_fps / TARGET_FPS;
        (0..(4.0 * self.source_fps) as u64)
            .map(|i| {
                let needed_grid = (self.on_grid(i) - 1e-9).ceil() + inner as f64;
                let needed_source = (needed_grid * ratio - 1e-9).ceil();
                (needed_source - i as f64).max(0.0) as usize
            })
            .min()
            .unwrap_or(0)
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        let i = self.pushed;
        self.push_grid_up_to(i, pose);
        self.last = Some(*pose);
        self.pushed += 1;
        self.emit(out, false);
    }

    fn flush(&mut self, out: &mut Vec<SmoothedFrame>) {
        if let Some(last) = self.last {
            // Hold the last pose to the next grid time, so every source frame lies between two grid frames.
            if (self.grid_pushed as f64) < self.on_grid(self.pushed - 1) + 1.0 - 1e-9
                && (self.grid_pushed as f64) > self.on_grid(self.pushed - 1) + 1e-9
            {
                self.inner.push(&last, &mut self.scratch);
                self.grid_pushed += 1;
            }
        }
        self.inner.flush(&mut self.scratch);
        self.grid_out.extend(self.scratch.drain(..));
        self.emit(out, true);
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.pushed = 0;
        self.last = None;
        self.grid_pushed = 0;
        self.grid_out.clear();
        self.emitted = 0;
        self.scratch.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::{by_name, test_support};
    use nalgebra::Vector3;

    #[test]
    fn slower_sources_pass_through_and_faster_ones_are_wrapped() {
        let wrapped = |fps: f64| for_source_rate(by_name("savgol", 0).unwrap(), fps).name();
        assert_eq!(wrapped(30.0), "savgol(15, 3)");
        assert_eq!(wrapped(23.976), "savgol(15, 3)");
        assert_eq!(wrapped(f64::NAN), "savgol(15, 3)");
        assert!(wrapped(60.0).contains("at 30 fps"), "{}", wrapped(60.0));
    }

    #[test]
    fn the_streaming_contract_holds_at_several_rates() {
        let frames = test_support::clip_from(200, |t, j, c| (t * 0.05 + j as f64 + c as f64).sin());
        for fps in [31.6, 50.0, 59.94, 60.0, 120.0] {
            for name in ["savgol", "kalman-rts", "one-euro"] {
                let mut smoother = AtModelRate::new(by_name(name, 0).unwrap(), fps);
                for length in [1, 2, 3, 7, 64, 200] {
                    test_support::check_stream_contract(&mut smoother, &frames[..length]);
                }
            }
        }
    }

    #[test]
    fn a_line_stays_a_line_and_60_fps_smooths_over_the_same_time_as_30() {
        // Uniform motion is smoothed into itself at any rate.
        let line: Vec<Pose> = (0..120)
            .map(|i| [Vector3::new(0.01 * i as f64, 0.0, 1.0); 24])
            .collect();
        let mut smoother = AtModelRate::new(by_name("savgol", 0).unwrap(), 60.0);
        let out = test_support::check_stream_contract(&mut smoother, &line);
        // Away from the ends, where Savitzky–Golay's mirror padding bends a line whatever the rate.
        for (k, (o, l)) in out.iter().zip(&line).enumerate().skip(16).take(88) {
            assert!(
                (o[0] - l[0]).norm() < 1e-9,
                "frame {k}: {} vs {}",
                o[0],
                l[0]
            );
        }
        // A 6 Hz ripple (faster than the motion of a body, slower than frame-to-frame noise): at 30 fps the 15-frame
        // window spans half a second and takes most of it out; run at 60 fps the same window spans a quarter second
        // and leaves more of it.
        let ripple: Vec<Pose> = (0..240)
            .map(|i| {
                let t = i as f64 / 60.0;
                [Vector3::new(
                    0.01 * (2.0 * std::f64::consts::PI * 6.0 * t).sin(),
                    0.0,
                    1.0,
                ); 24]
            })
            .collect();
        let wrapped = test_support::check_stream_contract(&mut smoother, &ripple);
        let mut own = by_name("savgol", 0).unwrap();
        let native = test_support::check_stream_contract(own.as_mut(), &ripple);
        let rms = |poses: &[Pose]| {
            (poses[30..210].iter().map(|p| p[0].x * p[0].x).sum::<f64>() / 180.0).sqrt()
        };
        assert!(
            rms(&wrapped) < 0.5 * rms(&native),
            "{} vs {}",
            rms(&wrapped),
            rms(&native)
        );
    }
}
