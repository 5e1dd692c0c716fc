//! How well a run's mapping used the arm and followed the person: the one definition of the numbers the run
//! summary and the mapping benchmark report.
//!
//! The caller records every command tick ([`MappingTrace::record`]: the tick and the twin's tool at the start of
//! that tick), and asks for a [`MappingSummary`] at the end:
//! - `clipped_fraction`: ticks with a pose whose mapped wrist had to be projected onto the reachable set, over the
//!   ticks with a pose;
//! - `wrist_tool_correlation`: per robot axis, the Pearson correlation between the performer's wrist (relative to
//!   the shoulder, turned into the robot frame) and the twin's tool, the tool taken up to [`MAX_LAG_S`] later (the
//!   lag that maximises it, in whole ticks); `judged` when the wrist's range along that axis exceeds
//!   [`JUDGED_RANGE_M`];
//! - `amplitude_gain_mean`: the mean amplitude gain over the ticks with a mapped wrist (1 for `affine`);
//! - `visited_volume_fraction`: the share of the reachable set's [`VOXEL_MM`] cells (a cell counts when its centre
//!   is reachable) that held the tool at some tick;
//! - `workspace_centre_mm`, `workspace_semi_axes_mm`: the `workspace` mapping's ellipsoid (absent for `affine`).
//!
//! Ticks that the caller marks as not counted (the lead-in from home) are left out of all of them.

use std::collections::HashSet;

use nalgebra::Vector3;
use serde::Serialize;

use super::Tick;
use super::reach::ReachableSet;
use super::workspace::Workspace;

/// The longest lag of the tool behind the wrist the correlation allows, s.
pub const MAX_LAG_S: f64 = 0.150;
/// An axis along which the wrist moves less than this is not judged, m.
pub const JUDGED_RANGE_M: f64 = 0.05;
/// Edge of the cells the visited volume is counted in, mm.
pub const VOXEL_MM: f64 = 25.0;
/// The box the reachable cells are searched in, robot frame, mm (the uArm reaches less than 400 mm).
const SEARCH_HALF_EXTENT_MM: f64 = 500.0;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    wrist_in_robot_m: Option<Vector3<f64>>,
    tool_in_robot_mm: Option<Vector3<f64>>,
}

/// Per-tick record of a run, for [`MappingSummary`].
#[derive(Debug, Clone, Default)]
pub struct MappingTrace {
    tick_s: f64,
    samples: Vec<Sample>,
    ticks_with_pose: u64,
    clipped: u64,
    gain_sum: f64,
    gain_count: u64,
}

/// One axis of the wrist-to-tool correlation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AxisCorrelation {
    /// Pearson correlation at the best lag; 0 when either path does not move.
    pub correlation: f64,
    /// The lag of the tool behind the wrist that maximises it, s.
    pub lag_s: f64,
    /// The wrist's range (largest minus smallest) along the axis, m.
    pub wrist_range_m: f64,
    /// Whether the wrist moved more than [`JUDGED_RANGE_M`] along this axis.
    pub judged: bool,
}

/// Per robot axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WristToolCorrelation {
    /// Along the robot's x (forward).
    pub x: AxisCorrelation,
    /// Along the robot's y (left).
    pub y: AxisCorrelation,
    /// Along the robot's z (up).
    pub z: AxisCorrelation,
}

impl WristToolCorrelation {
    /// The three axes with their names.
    pub fn axes(&self) -> [(&'static str, AxisCorrelation); 3] {
        [("x", self.x), ("y", self.y), ("z", self.z)]
    }

    /// The smallest correlation over the judged axes (1 when none is judged).
    pub fn worst_judged(&self) -> f64 {
        self.axes()
            .iter()
            .filter(|(_, axis)| axis.judged)
            .map(|(_, axis)| axis.correlation)
            .fold(1.0, f64::min)
    }
}

/// The mapping's numbers of one run (flattened into the run summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct MappingSummary {
    /// Ticks with a pose whose mapped wrist had to be projected, over the ticks with a pose.
    pub clipped_fraction: f64,
    /// Per axis, wrist against tool at the best lag up to [`MAX_LAG_S`].
    pub wrist_tool_correlation: WristToolCorrelation,
    /// The mean amplitude gain over the ticks with a mapped wrist.
    pub amplitude_gain_mean: f64,
    /// The share of the reachable set's cells that held the tool.
    pub visited_volume_fraction: f64,
    /// The `workspace` ellipsoid's centre, robot frame, mm (absent for `affine`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workspace_centre_mm: Option<[f64; 3]>,
    /// The `workspace` ellipsoid's semi-axes, mm (absent for `affine`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workspace_semi_axes_mm: Option<[f64; 3]>,
}

impl MappingTrace {
    /// An empty trace for ticks `tick_s` apart.
    pub fn new(tick_s: f64) -> Self {
        MappingTrace {
            tick_s,
            ..MappingTrace::default()
        }
    }

    /// One command tick: what the retargeter made of it, and where the twin's tool was when it began. Ticks with
    /// `counted` false (the lead-in) are skipped.
    pub fn record(&mut self, tick: &Tick, tool_in_robot_mm: Option<Vector3<f64>>, counted: bool) {
        if !counted {
            return;
        }
        if tick.wrist_in_robot_m.is_some() || tick.mapped_in_robot_mm.is_some() {
            self.ticks_with_pose += 1;
        }
        if tick.clipped {
            self.clipped += 1;
        }
        if tick.mapped_in_robot_mm.is_some() {
            self.gain_sum += tick.amplitude_gain;
            self.gain_count += 1;
        }
        self.samples.push(Sample {
            wrist_in_robot_m: tick.wrist_in_robot_m,
            tool_in_robot_mm: tool_in_robot_mm.filter(|t| t.iter().all(|c| c.is_finite())),
        });
    }

    /// The numbers of the ticks recorded so far (see the module contract).
    pub fn summary<R: ReachableSet + ?Sized>(
        &self,
        reach: &R,
        workspace: Option<&Workspace>,
    ) -> MappingSummary {
        MappingSummary {
            workspace_centre_mm: workspace.map(|w| w.centre_in_robot_mm.into()),
            workspace_semi_axes_mm: workspace.map(|w| w.semi_axes_mm.into()),
            clipped_fraction: if self.ticks_with_pose > 0 {
                self.clipped as f64 / self.ticks_with_pose as f64
            } else {
                0.0
            },
            wrist_tool_correlation: self.correlation(),
            amplitude_gain_mean: if self.gain_count > 0 {
                self.gain_sum / self.gain_count as f64
            } else {
                1.0
            },
            visited_volume_fraction: self.visited_volume_fraction(reach),
        }
    }

    fn correlation(&self) -> WristToolCorrelation {
        let max_lag = if self.tick_s > 0.0 {
            (MAX_LAG_S / self.tick_s + 1e-9).floor() as usize
        } else {
            0
        };
        let axis = |i: usize| -> AxisCorrelation {
            let wrist: Vec<f64> = self
                .samples
                .iter()
                .filter_map(|s| s.wrist_in_robot_m.map(|w| w[i]))
                .collect();
            let range = wrist.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - wrist.iter().copied().fold(f64::INFINITY, f64::min);
            let wrist_range_m = if range.is_finite() { range } else { 0.0 };
            let mut best = AxisCorrelation {
                correlation: f64::NEG_INFINITY,
                lag_s: 0.0,
                wrist_range_m,
                judged: wrist_range_m > JUDGED_RANGE_M,
            };
            for lag in 0..=max_lag {
                let pairs: Vec<(f64, f64)> = self
                    .samples
                    .iter()
                    .zip(self.samples.iter().skip(lag))
                    .filter_map(|(a, b)| Some((a.wrist_in_robot_m?[i], b.tool_in_robot_mm?[i])))
                    .collect();
                let r = pearson(&pairs);
                if r > best.correlation {
                    best.correlation = r;
                    best.lag_s = lag as f64 * self.tick_s;
                }
            }
            if !best.correlation.is_finite() {
                best.correlation = 0.0;
            }
            best
        };
        WristToolCorrelation {
            x: axis(0),
            y: axis(1),
            z: axis(2),
        }
    }

    fn visited_volume_fraction<R: ReachableSet + ?Sized>(&self, reach: &R) -> f64 {
        let cell =
            |p: &Vector3<f64>| -> [i64; 3] { p.map(|c| (c / VOXEL_MM).floor() as i64).into() };
        let visited: HashSet<[i64; 3]> = self
            .samples
            .iter()
            .filter_map(|s| s.tool_in_robot_mm.as_ref())
            .map(cell)
            .collect();
        let n = (SEARCH_HALF_EXTENT_MM / VOXEL_MM).ceil() as i64;
        let centre = |c: i64| (c as f64 + 0.5) * VOXEL_MM;
        let (mut reachable, mut hit) = (0_u64, 0_u64);
        for i in -n..n {
            for j in -n..n {
                for k in -n..n {
                    if reach.contains(&Vector3::new(centre(i), centre(j), centre(k))) {
                        reachable += 1;
                        if visited.contains(&[i, j, k]) {
                            hit += 1;
                        }
                    }
                }
            }
        }
        if reachable == 0 {
            0.0
        } else {
            hit as f64 / reachable as f64
        }
    }
}

/// Pearson correlation of the pairs; NaN when fewer than 3 or either side is constant.
fn pearson(pairs: &[(f64, f64)]) -> f64 {
    if pairs.len() < 3 {
        return f64::NAN;
    }
    let n = pairs.len() as f64;
    let (mx, my) = pairs
        .iter()
        .fold((0.0, 0.0), |(x, y), (a, b)| (x + a / n, y + b / n));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in pairs {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    let r = sxy / (sxx * syy).sqrt();
    if r.is_finite() { r } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::retarget::TickState;

    fn tick(wrist: Option<Vector3<f64>>, clipped: bool, gain: f64) -> Tick {
        Tick {
            state: TickState::Tracking,
            command: None,
            mapped_in_robot_mm: wrist.map(|w| w * 1000.0),
            wrist_in_robot_m: wrist,
            amplitude_gain: gain,
            goal_in_robot_mm: None,
            clipped,
            speed_factor: 1.0,
            scale_mm_per_m: 1.0,
        }
    }

    struct Cube;
    impl ReachableSet for Cube {
        fn contains(&self, p: &Vector3<f64>) -> bool {
            p.iter().all(|c| (0.0..100.0).contains(c))
        }
        fn project(&self, p: &Vector3<f64>) -> Vector3<f64> {
            p.map(|c| c.clamp(0.0, 100.0))
        }
    }

    #[test]
    fn a_lagging_copy_correlates_fully_at_its_lag_and_still_axes_are_not_judged() {
        let tick_s = 1.0 / 30.0;
        let mut trace = MappingTrace::new(tick_s);
        let wrist_at = |k: usize| Vector3::new(0.2 * (k as f64 * 0.1).sin(), 0.01, 0.0);
        for k in 0..300 {
            // The tool is the wrist 3 ticks earlier, scaled and shifted.
            let tool = (k >= 3).then(|| wrist_at(k - 3) * 500.0 + Vector3::new(50.0, 50.0, 50.0));
            trace.record(&tick(Some(wrist_at(k)), k % 10 == 0, 0.5), tool, true);
        }
        trace.record(&tick(None, false, 1.0), None, false);
        let summary = trace.summary(&Cube, None);
        let x = summary.wrist_tool_correlation.x;
        assert!(x.judged && (x.correlation - 1.0).abs() < 1e-9, "{x:?}");
        assert!((x.lag_s - 3.0 * tick_s).abs() < 1e-9);
        assert!(!summary.wrist_tool_correlation.y.judged);
        assert!((summary.clipped_fraction - 0.1).abs() < 1e-9);
        assert!((summary.amplitude_gain_mean - 0.5).abs() < 1e-9);
        // The tool's x sweeps 50 ± 100 mm, clamped by nothing: the cells along one line of a 4×4×4-cell cube.
        assert!(summary.visited_volume_fraction > 0.0 && summary.visited_volume_fraction < 0.2);
    }
}
