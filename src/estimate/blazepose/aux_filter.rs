//! MediaPipe's One-Euro smoothing of the two auxiliary landmarks that place the next frame's ROI.
//!
//! MediaPipe always smooths these (PoseLandmarkFiltering has no switch on that node, unlike the body landmarks),
//! so tracking follows the *filtered* ROI; without it our ROIs, and with them the landmarks, drift away from
//! MediaPipe's. This is the ROI tracker's own filter, not a pose smoother (that is the `smooth` stage).
//! Semantics of LandmarksSmoothingCalculator with a one_euro_filter: coordinates in pixels (x·W, y·H, z·W), value
//! scale = 1 / object scale, frequency from the timestamps (30 Hz before the second sample), first sample passes
//! through. The object scale is the side of the alignment box of the two points, 2·|p₁ − p₀| in pixels (an ROI
//! passed as OBJECT_SCALE_ROI), not the landmarks' bounding box: that is what reproduces MediaPipe 0.10.14's own
//! `pose_rect_from_landmarks` to 0.02 px over the whole reference video (the bounding-box scale, ~4× smaller for
//! the vertical pair, leaves ~17 px of ROI error and ~20 mm of world-landmark difference).

use std::cmp::Ordering;

/// min_cutoff 0.01, beta 10, derivate_cutoff 1 (BLAZEPOSE.md §5, from the wheel's graph).
const MIN_CUTOFF: f64 = 0.01;
const BETA: f64 = 10.0;
const DERIVATE_CUTOFF: f64 = 1.0;
const DEFAULT_FREQUENCY_HZ: f64 = 30.0;
/// Below this object scale (pixels) MediaPipe passes the landmarks through unfiltered.
const MIN_OBJECT_SCALE: f64 = 1e-6;

#[derive(Debug, Clone, Copy, Default)]
struct LowPass {
    stored: Option<f64>,
    raw: f64,
}

impl LowPass {
    fn apply(&mut self, value: f64, alpha: f64) -> f64 {
        let result = match self.stored {
            Some(previous) => alpha * value + (1.0 - alpha) * previous,
            None => value,
        };
        self.raw = value;
        self.stored = Some(result);
        result
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct OneEuro {
    x: LowPass,
    dx: LowPass,
}

fn alpha(cutoff: f64, frequency: f64) -> f64 {
    let te = 1.0 / frequency;
    let tau = 1.0 / (2.0 * std::f64::consts::PI * cutoff);
    1.0 / (1.0 + tau / te)
}

impl OneEuro {
    fn apply(&mut self, value: f64, value_scale: f64, frequency: f64) -> f64 {
        let dvalue = if self.x.stored.is_some() {
            (value - self.x.raw) * value_scale * frequency
        } else {
            0.0
        };
        let edvalue = self.dx.apply(dvalue, alpha(DERIVATE_CUTOFF, frequency));
        let cutoff = MIN_CUTOFF + BETA * edvalue.abs();
        self.x.apply(value, alpha(cutoff, frequency))
    }
}

/// The filter for N landmarks given as normalized image coordinates (x, y, z).
#[derive(Debug, Clone)]
pub struct AuxFilter<const N: usize> {
    filters: [[OneEuro; 3]; N],
    last_time_s: Option<f64>,
    frequency: f64,
}

impl<const N: usize> Default for AuxFilter<N> {
    fn default() -> Self {
        Self {
            filters: [[OneEuro::default(); 3]; N],
            last_time_s: None,
            frequency: DEFAULT_FREQUENCY_HZ,
        }
    }
}

impl<const N: usize> AuxFilter<N> {
    /// Forgets every past sample: the next one passes unfiltered (a new track after the person was lost).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Filters `points` (normalized to a `width`×`height` picture) observed at `time_s`; the first two points are
    /// the alignment pair (centre, scale point) whose box sets the object scale.
    pub fn apply(
        &mut self,
        points: [[f64; 3]; N],
        time_s: f64,
        width: u32,
        height: u32,
    ) -> [[f64; 3]; N] {
        if let Some(last) = self.last_time_s {
            if time_s.partial_cmp(&last).is_none_or(Ordering::is_le) {
                // MediaPipe returns the input unchanged for a non-increasing timestamp.
                return points;
            }
            self.frequency = 1.0 / (time_s - last);
        }
        self.last_time_s = Some(time_s);
        let (w, h) = (f64::from(width), f64::from(height));
        let in_px: [[f64; 3]; N] = points.map(|p| [p[0] * w, p[1] * h, p[2] * w]);
        let object_scale = match (in_px.first(), in_px.get(1)) {
            (Some(a), Some(b)) => 2.0 * (b[0] - a[0]).hypot(b[1] - a[1]),
            _ => 0.0,
        };
        if object_scale.is_nan() || object_scale < MIN_OBJECT_SCALE {
            return points;
        }
        let value_scale = 1.0 / object_scale;
        let frequency = self.frequency;
        let mut out = points;
        for ((filters, p), o) in self.filters.iter_mut().zip(in_px).zip(out.iter_mut()) {
            let filtered: [f64; 3] =
                std::array::from_fn(|k| filters[k].apply(p[k], value_scale, frequency));
            *o = [filtered[0] / w, filtered[1] / h, filtered[2] / w];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_sample_passes_and_a_still_point_stays() {
        let mut filter = AuxFilter::<2>::default();
        let points = [[0.5, 0.5, 0.0], [0.5, 0.3, 0.0]];
        assert_eq!(filter.apply(points, 0.0, 100, 100), points);
        let again = filter.apply(points, 1.0 / 30.0, 100, 100);
        for (a, b) in again.iter().zip(points) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_small_jump_is_damped_and_a_big_move_is_followed() {
        let mut filter = AuxFilter::<2>::default();
        let at = |y: f64| [[0.5, y, 0.0], [0.5, y - 0.2, 0.0]];
        filter.apply(at(0.5), 0.0, 100, 100);
        // 0.1 px jitter: almost fully suppressed (alpha ≈ 0.002 when still).
        let jitter = filter.apply(at(0.501), 1.0 / 30.0, 100, 100);
        assert!((jitter[0][1] - 0.5).abs() < 0.0005, "{}", jitter[0][1]);
        // A fast, large move raises the cutoff: the output moves a good part of the way at once.
        let mut last = jitter;
        for k in 2..8 {
            last = filter.apply(at(0.5 + 0.05 * k as f64), k as f64 / 30.0, 100, 100);
        }
        assert!(last[0][1] > 0.6, "{}", last[0][1]);
    }
}
