//! The amplitude gain of the `workspace` mapping: people move faster than the arm can, and an arm that trails the
//! motion draws a different shape late; shrinking the motion around where it is going on (its running centre)
//! until the arm can keep up keeps the shape and the timing.
//!
//! Contract, per tick, in the performer's normalised reach (the unit ball): the output is c + g (r − c) for the
//! reach point r, the centre c and the gain g, a convex combination of two points of the ball, so it stays in the
//! ball and every coordinate stays monotone in its own input. The speed the tool would need at full size is
//! |semi_axes ∘ (r − r two ticks ago)| / two ticks; its envelope rises with it at once and decays with
//! `adapt_time_s`; the gain aims at `max_speed_mm_s` / envelope, within [floor, 1], falling within
//! [`ATTACK_TIME_S`] (a fast movement starts suddenly, and every tick the arm trails adds to the lag) and
//! recovering with `adapt_time_s`; the centre follows r with `centre_time_s`.
//!
//! Why the changes are bounded: while r is away from c, a change of g or c moves the tool although the person
//! does not move (Δoutput = g′ Δr + (1 − g′) Δc + Δg (r − c)). Left free, the gain's recovery and the centre's
//! drift after a fast raise of the arm draw, over seconds, a slow rise the person never made, which is what
//! distorts the traced shape. So along every axis the tool motion the centre's step and a rising gain add in
//! one tick is at most `adapt_share` times the motion the person's own step makes there (g′ |Δr_i|): a held pose
//! holds the tool (once a falling gain has settled), and the adaptation hides inside the person's movement. A
//! falling gain is not bounded: it only happens while the person moves fast, and it pulls the tool towards the
//! centre, which is what lets the arm keep up. A gap in the poses restarts the speed estimate (a jump across it
//! is not motion); the gain and the centre carry over.

use nalgebra::Vector3;

use super::config::RetargetConfig;

/// Time constant of the gain's fall when the motion speeds up, s.
pub const ATTACK_TIME_S: f64 = 0.1;
/// Ticks the speed is measured over (two: one tick's jitter does not count as speed).
const SPEED_SPAN_TICKS: usize = 2;

/// The streaming gain and centre of one run (see the module contract).
#[derive(Debug, Clone)]
pub struct AmplitudeGain {
    floor: f64,
    adapt_time_s: f64,
    centre_time_s: f64,
    adapt_share: f64,
    centre: Option<Vector3<f64>>,
    /// The last reach points since the last gap, newest last (at most [`SPEED_SPAN_TICKS`] + 1).
    recent: Vec<Vector3<f64>>,
    envelope_mm_s: f64,
    gain: f64,
}

impl AmplitudeGain {
    /// A gain at full size with no centre yet, from `[retarget.amplitude]`.
    pub fn new(config: &RetargetConfig) -> Self {
        AmplitudeGain {
            floor: config.amplitude.floor.clamp(0.0, 1.0),
            adapt_time_s: config.amplitude.adapt_time_s,
            centre_time_s: config.amplitude.centre_time_s,
            adapt_share: config.amplitude.adapt_share.max(0.0),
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
        // The person's own step since the last tick, per axis (none right after a gap).
        let step = match self.recent.last() {
            Some(last) => reach - last,
            None => Vector3::zeros(),
        };
        let centre = self.centre.unwrap_or(*reach);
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
        let mut gain = if wanted < self.gain {
            self.gain + (wanted - self.gain) * follow(ATTACK_TIME_S)
        } else {
            // A rising gain moves the tool by Δg |r_i − c_i| along axis i: at most the share of g |Δr_i|.
            let rise = (wanted - self.gain) * follow(self.adapt_time_s);
            let allowed = (0..3)
                .filter(|&i| (reach[i] - centre[i]).abs() > f64::EPSILON)
                .map(|i| {
                    self.adapt_share * self.gain * step[i].abs() / (reach[i] - centre[i]).abs()
                })
                .fold(f64::INFINITY, f64::min);
            self.gain + rise.min(allowed)
        };
        if !gain.is_finite() {
            gain = self.gain;
        }
        let gain = gain.clamp(self.floor, 1.0);
        // The centre's step moves the tool by (1 − g′) |Δc_i|: at most the share of g′ |Δr_i| (free at full size,
        // where the centre does not matter).
        let mut moved = centre + (reach - centre) * follow(self.centre_time_s);
        if gain < 1.0 {
            for i in 0..3 {
                let limit = self.adapt_share * gain * step[i].abs() / (1.0 - gain);
                moved[i] = centre[i] + (moved[i] - centre[i]).clamp(-limit, limit);
            }
        }
        let centre = if moved.iter().all(|c| c.is_finite()) {
            moved
        } else {
            centre
        };
        self.centre = Some(centre);
        self.gain = gain;
        (centre + (reach - centre) * gain, gain)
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
            if k > 300
                && let (Some(a), Some(b)) = (slow_last, fast_last)
            {
                slow_peak = slow_peak.max(axes.component_mul(&(s - a)).norm() / tick_s);
                fast_peak = fast_peak.max(axes.component_mul(&(f - b)).norm() / tick_s);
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
    fn a_held_pose_after_a_fast_raise_holds_the_tool_and_moving_lets_the_gain_recover() {
        let mut gain = gain_with_floor(0.5);
        let axes = Vector3::new(100.0, 120.0, 80.0);
        let tick_s = 1.0 / 30.0;
        let at = |y: f64| Vector3::new(0.1, y, 0.0);
        let mut outputs = Vec::new();
        // Rest for 1 s, raise from y = −0.9 to 0.8 in 0.5 s (far faster than the arm), hold for 5 s.
        for k in 0..195 {
            let y = match k {
                0..30 => -0.9,
                30..45 => -0.9 + 1.7 * (k - 30) as f64 / 15.0,
                _ => 0.8,
            };
            outputs.push(gain.apply(&at(y), &axes, 200.0, tick_s));
        }
        let (raised, g_raised) = outputs[45 + 15];
        assert!(g_raised < 0.9, "the raise was not shrunk: {g_raised}");
        // Nothing moves while the person does not: the tool stays where the raise put it.
        for (out, g) in &outputs[60..] {
            assert!((out - raised).norm() < 1e-12 && (g - g_raised).abs() < 1e-12);
        }
        // Slow motion (well under the speed limit) lets the gain come back, inside the person's own movement.
        let mut last = (raised, g_raised);
        for k in 0..900 {
            let y = 0.8 - 0.6 * (1.0 - (k as f64 * 0.01).cos());
            let next = gain.apply(&at(y), &axes, 200.0, tick_s);
            // Per axis, the tool's step is the person's, shrunk (g′ Δr), plus at most the share (0.1) of g Δr for
            // the rising gain and of g′ Δr for the centre.
            let person = (y - 0.8 + 0.6 * (1.0 - ((k as f64 - 1.0) * 0.01).cos())).abs();
            if k > 0 {
                let bound = (1.1 * next.1 + 0.1 * last.1) * person;
                assert!((next.0.y - last.0.y).abs() <= bound + 1e-12);
            }
            last = next;
        }
        assert!(last.1 > g_raised + 0.1, "{} after {g_raised}", last.1);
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
