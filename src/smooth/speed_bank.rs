//! A bank of linear filters chosen by how fast each joint moves, which the learned smoother blends into its pose.
//!
//! Per joint and axis, K filters of [`TAPS`] frames centred on the frame they estimate (taps summing to one),
//! fitted by `training/fit_bank.py` on the training split under a noise profile, each on the frames whose speed
//! along that axis falls in its band. A coordinate's speed at frame f is that of a heavy smoothing of the input
//! (the file's `speed_taps`, a quadratic Savitzky–Golay over 31 frames), by central difference, absolute, averaged
//! over the file's `speed_average_frames` around f. The estimate blends the two bands nearest that speed linearly
//! ([`SpeedBank::band_position`]): a hard switch between filters from one frame to the next is a step in the output,
//! which the acceleration error shows. Outside the stream the first and the last input frame repeat, as the model's
//! windows do.
//!
//! Why: one filter per joint fitted on many clips is what a per-coordinate smoother learns without seeing the clip,
//! and it is far from the filter fitted on the clip's own truth (`training/results/temporal-bound/`); most of that
//! gap is how fast the clip moves, which the input shows, and read from a smoothing it hardly depends on the noise.
//!
//! Contract: [`SpeedBank::estimate`] needs the input from [`SpeedBank::reach_frames`] before to as many after the
//! frame; positions in the performer's frame (m), as the smoother gets them.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Deserialize;

use crate::skeleton::{JOINT_COUNT, Pose};

/// Frames of each filter.
pub const TAPS: usize = 31;
const HALF: usize = TAPS / 2;

/// Errors of reading a bank file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SpeedBankError {
    /// The file cannot be read.
    #[error("filter bank {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a bank of this layout.
    #[error("filter bank {path}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

#[derive(Deserialize)]
struct BankFile {
    speed_taps: Vec<f64>,
    speed_average_frames: usize,
    band_edges_m_per_frame: Vec<Vec<Vec<f64>>>,
    taps: Vec<Vec<Vec<Vec<f64>>>>,
}

/// The filter bank; see the module documentation.
#[derive(Clone, Debug)]
pub struct SpeedBank {
    speed_taps: Vec<f64>,
    average_half: usize,
    /// Per joint and axis, the band edges (m/frame), increasing.
    edges: Vec<Vec<Vec<f64>>>,
    /// [band][joint][axis] → taps.
    taps: Vec<[[[f64; TAPS]; 3]; JOINT_COUNT]>,
}

impl SpeedBank {
    /// Reads a bank written by `training/fit_bank.py`, checking its layout and that every number is finite.
    pub fn load(path: &Path) -> Result<Self, SpeedBankError> {
        let format = |problem: String| SpeedBankError::Format {
            path: path.to_path_buf(),
            problem,
        };
        let text = std::fs::read_to_string(path).map_err(|source| SpeedBankError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let file: BankFile =
            serde_json::from_str(&text).map_err(|error| format(format!("not a bank: {error}")))?;
        if file.speed_taps.len().is_multiple_of(2) || file.speed_average_frames.is_multiple_of(2) {
            return Err(format(
                "`speed_taps` and `speed_average_frames` must be odd".into(),
            ));
        }
        let bands = file.taps.len();
        if bands < 3 {
            return Err(format(format!(
                "{bands} bands; the blend between bands needs at least 3"
            )));
        }
        let edges_ok = |axes: &Vec<Vec<f64>>| {
            axes.len() == 3
                && axes
                    .iter()
                    .all(|edges| edges.len() == bands - 1 && edges.windows(2).all(|w| w[0] <= w[1]))
        };
        if file.band_edges_m_per_frame.len() != JOINT_COUNT
            || !file.band_edges_m_per_frame.iter().all(edges_ok)
        {
            return Err(format(format!(
                "`band_edges_m_per_frame` must hold {JOINT_COUNT} joints × 3 axes of {} increasing edges",
                bands - 1
            )));
        }
        let mut taps = Vec::with_capacity(bands);
        for band in &file.taps {
            let mut filters = [[[0.0; TAPS]; 3]; JOINT_COUNT];
            if band.len() != JOINT_COUNT {
                return Err(format(format!("a band holds {} joints", band.len())));
            }
            for (joint, axes) in filters.iter_mut().zip(band) {
                if axes.len() != 3 || axes.iter().any(|t| t.len() != TAPS) {
                    return Err(format(format!(
                        "every joint needs 3 filters of {TAPS} taps"
                    )));
                }
                for (filter, values) in joint.iter_mut().zip(axes) {
                    filter.copy_from_slice(values);
                }
            }
            taps.push(filters);
        }
        let finite = file.speed_taps.iter().all(|v| v.is_finite())
            && file
                .band_edges_m_per_frame
                .iter()
                .flatten()
                .flatten()
                .all(|v| v.is_finite())
            && taps
                .iter()
                .flat_map(|band| band.iter().flatten().flatten())
                .all(|v| v.is_finite());
        if !finite {
            return Err(format("a number that is not finite".into()));
        }
        Ok(Self {
            speed_taps: file.speed_taps,
            average_half: file.speed_average_frames / 2,
            edges: file.band_edges_m_per_frame,
            taps,
        })
    }

    /// Where `speed` lies among the bands, 0 ..= K − 1: piecewise linear through (edgeᵢ, i + ½), from 0 half a band
    /// below the first edge to K − 1 half a band above the last, constant outside; band k is pure at k.
    pub fn band_position(edges: &[f64], speed: f64) -> f64 {
        let last = edges.len() - 1;
        let below = edges[0] - (edges[1] - edges[0]) / 2.0;
        let above = edges[last] + (edges[last] - edges[last - 1]) / 2.0;
        let points = std::iter::once((below, 0.0))
            .chain(edges.iter().enumerate().map(|(i, e)| (*e, i as f64 + 0.5)))
            .chain(std::iter::once((above, edges.len() as f64)));
        let mut previous: Option<(f64, f64)> = None;
        for (x, y) in points {
            match previous {
                None if speed <= x => return y,
                Some((x0, y0)) if speed <= x => {
                    return if x > x0 {
                        y0 + (y - y0) * (speed - x0) / (x - x0)
                    } else {
                        y
                    };
                }
                _ => previous = Some((x, y)),
            }
        }
        edges.len() as f64
    }

    /// Frames of input on either side of a frame that its estimate reads.
    pub fn reach_frames(&self) -> usize {
        let speed = self.speed_taps.len() / 2 + 1 + self.average_half;
        speed.max(HALF)
    }

    /// The bank's estimate of frame `frame`, `input(g)` giving the input at any frame g (the caller repeats the
    /// first and the last frame outside the stream).
    pub fn estimate(&self, frame: i64, input: impl Fn(i64) -> Pose) -> Pose {
        let reach = self.reach_frames() as i64;
        let window: Vec<Pose> = (frame - reach..=frame + reach).map(&input).collect();
        let at = |offset: i64| &window[(offset + reach) as usize];
        let speed_half = (self.speed_taps.len() / 2) as i64;
        let smoothed = |offset: i64| -> Pose {
            let mut pose = [Vector3::zeros(); JOINT_COUNT];
            for (k, tap) in self.speed_taps.iter().enumerate() {
                let source = at(offset + k as i64 - speed_half);
                for (sum, joint) in pose.iter_mut().zip(source) {
                    *sum += joint * *tap;
                }
            }
            pose
        };
        let average_half = self.average_half as i64;
        let smooth: Vec<Pose> = (-average_half - 1..=average_half + 1)
            .map(smoothed)
            .collect();
        let mut out = [Vector3::zeros(); JOINT_COUNT];
        for joint in 0..JOINT_COUNT {
            for axis in 0..3 {
                let mut speed = 0.0;
                for centre in 1..smooth.len() - 1 {
                    speed += (smooth[centre + 1][joint][axis] - smooth[centre - 1][joint][axis])
                        .abs()
                        / 2.0;
                }
                speed /= (smooth.len() - 2) as f64;
                let position = Self::band_position(&self.edges[joint][axis], speed);
                let lower = (position.floor() as usize).min(self.taps.len() - 1);
                let upper = (lower + 1).min(self.taps.len() - 1);
                let share = position - lower as f64;
                let filtered = |band: usize| -> f64 {
                    self.taps[band][joint][axis]
                        .iter()
                        .enumerate()
                        .map(|(k, tap)| tap * at(k as i64 - HALF as i64)[joint][axis])
                        .sum()
                };
                out[joint][axis] = if share > 0.0 && upper != lower {
                    filtered(lower) * (1.0 - share) + filtered(upper) * share
                } else {
                    filtered(lower)
                };
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bank(bands: usize) -> SpeedBank {
        let mut identity = [[[0.0; TAPS]; 3]; JOINT_COUNT];
        for joint in identity.iter_mut() {
            for filter in joint.iter_mut() {
                filter[HALF] = 1.0;
            }
        }
        let mut mean = [[[0.0; TAPS]; 3]; JOINT_COUNT];
        for joint in mean.iter_mut() {
            for filter in joint.iter_mut() {
                *filter = [1.0 / TAPS as f64; TAPS];
            }
        }
        let mut taps = vec![mean; bands];
        taps[bands - 1] = identity;
        let mut speed_taps = vec![0.0; 31];
        speed_taps[15] = 1.0;
        SpeedBank {
            speed_taps,
            average_half: 7,
            edges: vec![vec![(1..bands).map(|i| 0.005 * i as f64).collect(); 3]; JOINT_COUNT],
            taps,
        }
    }

    #[test]
    fn a_still_coordinate_gets_the_slow_band_and_a_fast_one_the_fast_band() {
        let bank = bank(3);
        // Joint 0 moves 5 cm per frame along x, every other coordinate stands still, joint 1's z with a spike at f.
        let input = |g: i64| -> Pose {
            let mut pose = [Vector3::new(0.0, 0.0, 1.0); JOINT_COUNT];
            pose[0] = Vector3::new(0.05 * g as f64, 0.0, 0.0);
            if g == 40 {
                pose[1].z += 0.031;
            }
            pose
        };
        let out = bank.estimate(40, input);
        // Fast: the identity filter passes the coordinate through; the same joint's still y gets the slow mean.
        assert!((out[0].x - 2.0).abs() < 1e-12, "{}", out[0].x);
        assert!(out[0].y.abs() < 1e-12, "{}", out[0].y);
        // Slow: the 31-frame mean spreads the spike.
        assert!((out[1].z - (1.0 + 0.001)).abs() < 1e-12, "{}", out[1].z);
    }

    #[test]
    fn the_band_position_is_pure_at_the_band_middles_and_linear_between() {
        let edges = [1.0, 2.0, 3.0];
        let at = |speed| SpeedBank::band_position(&edges, speed);
        assert_eq!(at(0.0), 0.0);
        assert_eq!(at(0.5), 0.0);
        assert_eq!(at(1.0), 0.5);
        assert_eq!(at(1.5), 1.0);
        assert_eq!(at(2.5), 2.0);
        assert_eq!(at(3.5), 3.0);
        assert_eq!(at(9.0), 3.0);
        assert!((at(1.25) - 0.75).abs() < 1e-12);
    }

    #[test]
    fn the_reach_covers_the_speed_smoothing_and_its_average() {
        assert_eq!(bank(3).reach_frames(), 15 + 1 + 7);
    }

    #[test]
    fn a_file_of_another_layout_is_refused_with_its_name() {
        let dir = std::env::temp_dir().join(format!("esfp-bank-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let path = dir.join("bank.json");
        std::fs::write(
            &path,
            r#"{"speed_taps":[1],"speed_average_frames":1,"band_edges_m_per_frame":[],"taps":[[],[],[]]}"#,
        )
        .ok();
        let error = SpeedBank::load(&path).err().map(|e| e.to_string());
        assert!(
            error
                .as_deref()
                .is_some_and(|e| e.contains("bank.json") && e.contains("band_edges")),
            "{error:?}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
