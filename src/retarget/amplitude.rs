//! The amplitude gain of the `workspace` mapping: people move faster than the arm can, and an arm that trails the
//! motion draws a different shape late; shrinking the motion around where it is going on (its running centre)
//! until the arm can keep up keeps the shape and the timing.
//!
//! Contract, per tick, in the performer's normalised reach (the unit ball): the centre c is an exponential average
//! of the reach point r (time constant `centre_time_s`); the speed the tool would need at full size is
//! |semi_axes ∘ (r − r two ticks ago)| / two ticks; its envelope rises with it at once and decays with
//! `adapt_time_s`; the gain g follows `max_speed_mm_s` / envelope, within [floor, 1], falling within
//! [`ATTACK_TIME_S`] (a fast movement starts suddenly, and every tick the arm trails adds to the lag) and
//! recovering with `adapt_time_s`; the output is c + g (r − c), a convex combination of two points of the ball, so
//! it stays in the ball and every coordinate stays monotone in its own input. A gap in the poses restarts the
//! speed estimate (a jump across it is not motion); the gain and the centre carry over.

use nalgebra::Vector3;

use super::config::RetargetConfig;

/// Time constant of the gain's fall when the motion speeds up, s.
pub const ATTACK_TIME_S: f64 = 0.1;
/// Ticks the speed is measured over (two: one tick's jitter does not count as speed).
const SPEED_SPAN_TICKS: usize = 2;

#[derive(Debug, Clone)]
pub struct AmplitudeGain {
    floor: f64,
    adapt_time_s: f64,
    centre_time_s: f64,
    centre: Option<Vector3<f64>>,
    /// The last reach points since the last gap, newest last (at most [`SPEED_SPAN_TICKS`] + 1).
    recent: Vec<Vector3<f64>>,
    envelope_mm_s: f64,
    gain: f64,
}

impl AmplitudeGain {
    pub fn new(config: &RetargetConfig) -> Self {
        AmplitudeGain {
            floor: config.amplitude.floor.clamp(0.0, 1.0),
            adapt_time_s: config.amplitude.adapt_time_s,
            centre_time_s: config.amplitude.centre_time_s,
            centre: None,
            recent: Vec::with_capacity(SPEED_SPAN_TICKS + 1),
            envelope_mm_s: 0.0,
            gain: 1.0,
        }
    }

    /// The gain in use, 1 = full size.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// The running centre, in the normalised reach.
    pub fn centre(&self) -> Option<Vector3<f64>> {
        self.centre
    }

    /// A tick without a usable pose: the next one does not count as motion from the last.
    pub fn interrupt(&mut self) {
        self.recent.clear();
    }

    /// One tick: the reach point `reach` (in the unit ball) → the shrunk reach point and the gain used.
    pub fn apply(
        &mut self,
        reach: &Vector3<f64>,
        semi_axes_mm: &Vector3<f64>,
        max_speed_mm_s: f64,
        tick_s: f64,
    ) -> (Vector3<f64>, f64) {
        let follow = |tau: f64| {
            if tau > 0.0 {
                1.0 - (-tick_s / tau).exp()
            } else {
                1.0
            }
        };
        let centre = match self.centre {
            None => *reach,
            Some(centre) => centre + (reach - centre) * follow(self.centre_time_s),
        };
        self.centre = Some(centre);
        if self.recent.len() > SPEED_SPAN_TICKS {
            self.recent.remove(0);
        }
        self.recent.push(*reach);
        let speed_mm_s = match (self.recent.first(), self.recent.len()) {
            (Some(oldest), count) if count > 1 => {
                semi_axes_mm.component_mul(&(reach - oldest)).norm() / (tick_s * (count - 1) as f64)
            }
            _ => 0.0,
        };
        if speed_mm_s.is_finite() {
            self.envelope_mm_s = if speed_mm_s >= self.envelope_mm_s {
                speed_mm_s
            } else {
                self.envelope_mm_s + (speed_mm_s - self.envelope_mm_s) * follow(self.adapt_time_s)
            };
        }
        let wanted = if self.envelope_mm_s > max_speed_mm_s {
            max_speed_mm_s / self.envelope_mm_s
        } else {
            1.0
        };
        let wanted = wanted.clamp(self.floor, 1.0);
        let time_s = if wanted < self.gain {
            ATTACK_TIME_S
        } else {
            self.adapt_time_s
        };
        self.gain = (self.gain + (wanted - self.gain) * follow(time_s)).clamp(self.floor, 1.0);
        (centre + (reach - centre) * self.gain, self.gain)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gain_with_floor(floor: f64) -> AmplitudeGain {
        let mut config = RetargetConfig::default();
        config.amplitude.floor = floor;
        AmplitudeGain::new(&config)
    }

    #[test]
    fn a_slow_motion_keeps_full_size_and_a_fast_one_is_shrunk_to_the_speed_limit() {
        let axes = Vector3::new(100.0, 200.0, 80.0);
        let tick_s = 1.0 / 30.0;
        // 0.2 Hz swing of ±0.5 in y: at most 2π·0.2·0.5·200 ≈ 126 mm/s, below 200.
        let mut slow = gain_with_floor(0.2);
        // 2 Hz: about 1260 mm/s at full size.
        let mut fast = gain_with_floor(0.2);
        let (mut slow_peak, mut fast_peak) = (0.0_f64, 0.0_f64);
        let (mut slow_last, mut fast_last) = (None::<Vector3<f64>>, None::<Vector3<f64>>);
        for k in 0..600 {
            let t = k as f64 * tick_s;
            let at = |hz: f64| Vector3::new(0.0, 0.5 * (std::f64::consts::TAU * hz * t).sin(), 0.0);
            let (s, _) = slow.apply(&at(0.2), &axes, 200.0, tick_s);
            let (f, _) = fast.apply(&at(2.0), &axes, 200.0, tick_s);
            if k > 300 {
                if let (Some(a), Some(b)) = (slow_last, fast_last) {
                    slow_peak = slow_peak.max(axes.component_mul(&(s - a)).norm() / tick_s);
                    fast_peak = fast_peak.max(axes.component_mul(&(f - b)).norm() / tick_s);
                }
            }
            slow_last = Some(s);
            fast_last = Some(f);
        }
        assert!(slow.gain() > 0.999, "{}", slow.gain());
        assert!(fast.gain() < 0.3 && fast.gain() >= 0.2, "{}", fast.gain());
        assert!(
            fast_peak < 260.0,
            "shrunk motion still at {fast_peak:.0} mm/s"
        );
        assert!(slow_peak > 100.0);
    }

    #[test]
    fn the_floor_holds_and_the_output_stays_in_the_ball() {
        let mut gain = gain_with_floor(0.6);
        let axes = Vector3::new(100.0, 200.0, 80.0);
        for k in 0..300 {
            // Jumping between three far points: far faster than the arm.
            let reach = [
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::new(-0.6, 0.8, 0.0),
                Vector3::new(0.0, -0.6, -0.8),
            ][k % 3];
            let (out, used) = gain.apply(&reach, &axes, 200.0, 1.0 / 30.0);
            assert!(out.norm() <= 1.0 + 1e-12);
            assert!((0.6..=1.0).contains(&used));
        }
        assert!((gain.gain() - 0.6).abs() < 1e-2, "{}", gain.gain());
    }
}
