//! The benchmark metrics of SMOOTHING.md; every report in the project computes them here.
//!
//! All on the 24 SMPL joints, metres in and out (reports convert to mm). Definitions:
//! - MPJPE: mean Euclidean error over frames × joints.
//! - PA-MPJPE: MPJPE after a per-frame rigid (Kabsch: rotation + translation, no reflection, no scale)
//!   alignment of the prediction to the ground truth.
//! - RR-MPJPE: MPJPE after subtracting joint 0 (pelvis) from both, per frame.
//! - MeanAccel / MeanJerk: norms of the prediction's second / third forward differences per joint, mean over
//!   joints and frames (m/frame², m/frame³ — they depend on the frame rate).
//! - Accel error (SmoothNet's): mean ‖a_pred − a_gt‖ with a = x₋₁ − 2x₀ + x₊₁.
//! - BoneMAE: mean |predicted bone length − canonical length| over the 23 bones and all frames. The canonical
//!   length of a bone is its mean length over the ground-truth clip (the loaders give constant lengths, so this is
//!   also the clip's true length).
//! - BoneStdDev: per-bone standard deviation of the predicted length over the clip (ddof 0), mean over bones.
//!
//! Means over several clips are frame-weighted: [`MetricSums`] adds per-clip sums and counts, and the clip-level
//! BoneStdDev is weighted by the clip's frame count.

pub mod benchmark;
pub mod chart;
pub mod throughput;

use crate::skeleton::{BONE_COUNT, JOINT_COUNT, Pose, bone_lengths, joint, rigidly_aligned};

/// Metric means, in metres (accelerations per frame², jerk per frame³).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// MPJPE, m.
    pub mpjpe: f64,
    /// PA-MPJPE (after the per-frame rigid alignment), m.
    pub pa_mpjpe: f64,
    /// RR-MPJPE (pelvis-relative), m.
    pub rr_mpjpe: f64,
    /// MeanAccel of the prediction, m/frame².
    pub mean_accel: f64,
    /// MeanJerk of the prediction, m/frame³.
    pub mean_jerk: f64,
    /// SmoothNet's acceleration error against the ground truth, m/frame².
    pub accel_error: f64,
    /// BoneMAE against the ground truth's canonical lengths, m.
    pub bone_mae: f64,
    /// BoneStdDev of the prediction, m.
    pub bone_std: f64,
}

/// Running sums and counts behind [`Metrics`], so that clips can be pooled frame-weighted.
#[derive(Clone, Copy, Debug, Default)]
pub struct MetricSums {
    position_error: f64,
    aligned_error: f64,
    root_relative_error: f64,
    position_count: f64,
    accel: f64,
    accel_error: f64,
    accel_count: f64,
    jerk: f64,
    jerk_count: f64,
    bone_error: f64,
    bone_count: f64,
    bone_std_weighted: f64,
    bone_std_weight: f64,
}

fn mean_joint_distance(a: &Pose, b: &Pose) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q).norm()).sum::<f64>()
}

impl MetricSums {
    /// Adds one clip's prediction against its ground truth. Frames beyond the shorter of the two are ignored.
    pub fn add_clip(&mut self, predicted: &[Pose], truth: &[Pose]) {
        let n = predicted.len().min(truth.len());
        let (predicted, truth) = (&predicted[..n], &truth[..n]);
        if n == 0 {
            return;
        }
        for (p, t) in predicted.iter().zip(truth) {
            self.position_error += mean_joint_distance(p, t);
            self.aligned_error += mean_joint_distance(&rigidly_aligned(p, t), t);
            let (p_root, t_root) = (p[joint::PELVIS], t[joint::PELVIS]);
            self.root_relative_error += p
                .iter()
                .zip(t)
                .map(|(a, b)| ((a - p_root) - (b - t_root)).norm())
                .sum::<f64>();
            self.position_count += JOINT_COUNT as f64;
        }
        for k in 0..n.saturating_sub(2) {
            for j in 0..JOINT_COUNT {
                let a_pred = predicted[k + 2][j] - 2.0 * predicted[k + 1][j] + predicted[k][j];
                let a_true = truth[k + 2][j] - 2.0 * truth[k + 1][j] + truth[k][j];
                self.accel += a_pred.norm();
                self.accel_error += (a_pred - a_true).norm();
            }
            self.accel_count += JOINT_COUNT as f64;
        }
        for four in predicted.windows(4) {
            let [p0, p1, p2, p3] = [&four[0], &four[1], &four[2], &four[3]];
            for j in 0..JOINT_COUNT {
                let jerk = p3[j] - 3.0 * p2[j] + 3.0 * p1[j] - p0[j];
                self.jerk += jerk.norm();
            }
            self.jerk_count += JOINT_COUNT as f64;
        }
        let canonical = mean_bone_lengths(truth);
        let lengths: Vec<[f64; BONE_COUNT]> = predicted.iter().map(bone_lengths).collect();
        let mut std_sum = 0.0;
        for b in 0..BONE_COUNT {
            let mean = lengths.iter().map(|l| l[b]).sum::<f64>() / n as f64;
            let variance = lengths.iter().map(|l| (l[b] - mean).powi(2)).sum::<f64>() / n as f64;
            std_sum += variance.sqrt();
            self.bone_error += lengths
                .iter()
                .map(|l| (l[b] - canonical[b]).abs())
                .sum::<f64>();
        }
        self.bone_count += (n * BONE_COUNT) as f64;
        self.bone_std_weighted += std_sum / BONE_COUNT as f64 * n as f64;
        self.bone_std_weight += n as f64;
    }

    /// Pools another set of sums into this one.
    pub fn merge(&mut self, other: &MetricSums) {
        self.position_error += other.position_error;
        self.aligned_error += other.aligned_error;
        self.root_relative_error += other.root_relative_error;
        self.position_count += other.position_count;
        self.accel += other.accel;
        self.accel_error += other.accel_error;
        self.accel_count += other.accel_count;
        self.jerk += other.jerk;
        self.jerk_count += other.jerk_count;
        self.bone_error += other.bone_error;
        self.bone_count += other.bone_count;
        self.bone_std_weighted += other.bone_std_weighted;
        self.bone_std_weight += other.bone_std_weight;
    }

    /// The means; a metric with nothing to average (e.g. jerk of a two-frame clip) is NaN.
    pub fn means(&self) -> Metrics {
        let ratio = |sum: f64, count: f64| if count > 0.0 { sum / count } else { f64::NAN };
        Metrics {
            mpjpe: ratio(self.position_error, self.position_count),
            pa_mpjpe: ratio(self.aligned_error, self.position_count),
            rr_mpjpe: ratio(self.root_relative_error, self.position_count),
            mean_accel: ratio(self.accel, self.accel_count),
            mean_jerk: ratio(self.jerk, self.jerk_count),
            accel_error: ratio(self.accel_error, self.accel_count),
            bone_mae: ratio(self.bone_error, self.bone_count),
            bone_std: ratio(self.bone_std_weighted, self.bone_std_weight),
        }
    }
}

/// Measures of a smoothed estimate that need no ground truth (real video): how steady its bones and how smooth its
/// motion are, and how far it strays from the raw estimate it smoothed (so that over-smoothing shows).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct GtFreeMetrics {
    /// Standard deviation of each bone's length over time, averaged over bones (frame-weighted over clips), m.
    pub bone_std: f64,
    /// Mean acceleration magnitude, m/frame².
    pub mean_accel: f64,
    /// Mean jerk magnitude, m/frame³.
    pub mean_jerk: f64,
    /// Mean distance of a smoothed joint from the raw one, m.
    pub raw_deviation: f64,
    /// 95th percentile of that distance over all (frame, joint), m.
    pub raw_deviation_p95: f64,
}

/// Running sums behind [`GtFreeMetrics`]; the deviation percentile keeps every distance.
#[derive(Clone, Debug, Default)]
pub struct GtFreeSums {
    sums: MetricSums,
    deviations: Vec<f64>,
}

impl GtFreeSums {
    /// Adds one stretch of smoothed frames and the raw estimate they came from.
    pub fn add_clip(&mut self, smoothed: &[Pose], raw: &[Pose]) {
        // Against the raw estimate as its "truth", MPJPE is the mean deviation; accelerations, jerk and bone std
        // are the prediction's own and do not look at the second argument.
        self.sums.add_clip(smoothed, raw);
        for (p, r) in smoothed.iter().zip(raw) {
            self.deviations
                .extend(p.iter().zip(r).map(|(a, b)| (a - b).norm()));
        }
    }

    /// Pools another set of stretches into this one.
    pub fn merge(&mut self, other: &GtFreeSums) {
        self.sums.merge(&other.sums);
        self.deviations.extend_from_slice(&other.deviations);
    }

    /// The pooled measures, frame-weighted; NaN percentile when nothing was added.
    pub fn means(&self) -> GtFreeMetrics {
        let m = self.sums.means();
        let mut sorted = self.deviations.clone();
        sorted.sort_by(f64::total_cmp);
        let p95 = if sorted.is_empty() {
            f64::NAN
        } else {
            sorted[((sorted.len() as f64 * 0.95).ceil() as usize).clamp(1, sorted.len()) - 1]
        };
        GtFreeMetrics {
            bone_std: m.bone_std,
            mean_accel: m.mean_accel,
            mean_jerk: m.mean_jerk,
            raw_deviation: m.mpjpe,
            raw_deviation_p95: p95,
        }
    }
}

/// Mean length of every bone over a clip: the canonical lengths for BoneMAE.
pub fn mean_bone_lengths(frames: &[Pose]) -> [f64; BONE_COUNT] {
    let mut sum = [0.0; BONE_COUNT];
    for pose in frames {
        for (s, l) in sum.iter_mut().zip(bone_lengths(pose)) {
            *s += l;
        }
    }
    sum.map(|s| s / frames.len().max(1) as f64)
}

/// All metrics of one clip.
pub fn evaluate(predicted: &[Pose], truth: &[Pose]) -> Metrics {
    let mut sums = MetricSums::default();
    sums.add_clip(predicted, truth);
    sums.means()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    fn rest_pose() -> Pose {
        let mut pose = [Vector3::zeros(); JOINT_COUNT];
        for (parent, child) in crate::skeleton::bones() {
            let direction = Vector3::new((child as f64).sin(), (child as f64 * 0.7).cos(), 0.3);
            pose[child] = pose[parent] + direction.normalize() * 0.1;
        }
        pose
    }

    #[test]
    fn a_constant_offset_counts_in_mpjpe_only() {
        let truth = vec![rest_pose(); 5];
        let shift = Vector3::new(0.003, 0.004, 0.0);
        let predicted: Vec<Pose> = truth.iter().map(|p| p.map(|j| j + shift)).collect();
        let m = evaluate(&predicted, &truth);
        assert!((m.mpjpe - 0.005).abs() < 1e-12);
        assert!(m.pa_mpjpe < 1e-9 && m.rr_mpjpe < 1e-12);
        assert!(m.mean_accel < 1e-12 && m.mean_jerk < 1e-12 && m.accel_error < 1e-12);
        assert!(m.bone_mae < 1e-12 && m.bone_std < 1e-12);
    }

    #[test]
    fn a_rotation_is_removed_by_procrustes_but_not_by_root_subtraction() {
        let truth = vec![rest_pose(); 3];
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5);
        let predicted: Vec<Pose> = truth.iter().map(|p| p.map(|j| turn * j)).collect();
        let m = evaluate(&predicted, &truth);
        assert!(m.pa_mpjpe < 1e-9);
        assert!(m.rr_mpjpe > 0.01 && (m.rr_mpjpe - m.mpjpe).abs() < 1e-12);
    }

    #[test]
    fn accelerations_jerk_and_bones_match_hand_computed_values() {
        // A still ground truth; the prediction moves one joint (the right hand, a leaf) along x by t² mm
        // over frames t = 0..4: second difference 2 mm/frame², third difference 0.
        let truth = vec![rest_pose(); 5];
        let predicted: Vec<Pose> = (0..5)
            .map(|t| {
                let mut pose = rest_pose();
                pose[joint::RIGHT_HAND].x += 0.001 * (t * t) as f64;
                pose
            })
            .collect();
        let m = evaluate(&predicted, &truth);
        assert!((m.mean_accel - 0.002 / 24.0).abs() < 1e-12);
        assert!((m.accel_error - 0.002 / 24.0).abs() < 1e-12);
        assert!(m.mean_jerk < 1e-12);
        // MPJPE: the hand's mean offset (0+1+4+9+16)/5 = 6 mm, over 24 joints.
        assert!((m.mpjpe - 0.006 / 24.0).abs() < 1e-12);

        // Bones: the prediction's first bone is 0.1 + 0.01 on even frames and 0.1 − 0.01 on odd ones, over four
        // frames: |error| 10 mm on 1 of 23 bones, standard deviation 10 mm on that bone.
        let truth = vec![rest_pose(); 4];
        let predicted: Vec<Pose> = (0..4)
            .map(|t| {
                let mut pose = rest_pose();
                let sign = if t % 2 == 0 { 1.0 } else { -1.0 };
                let bone = pose[1] - pose[0];
                let moved = bone.normalize() * (bone.norm() + 0.01 * sign) - bone;
                // Move the whole subtree of joint 1 so only bone 0 changes length.
                for j in [1, 4, 7, 10] {
                    pose[j] += moved;
                }
                pose
            })
            .collect();
        let m = evaluate(&predicted, &truth);
        assert!((m.bone_mae - 0.01 / 23.0).abs() < 1e-12, "{}", m.bone_mae);
        assert!((m.bone_std - 0.01 / 23.0).abs() < 1e-12, "{}", m.bone_std);
    }

    #[test]
    fn pooled_means_are_frame_weighted() {
        let still = vec![rest_pose(); 10];
        let shifted: Vec<Pose> = still
            .iter()
            .map(|p| p.map(|j| j + Vector3::new(0.01, 0.0, 0.0)))
            .collect();
        let mut sums = MetricSums::default();
        sums.add_clip(&shifted[..2], &still[..2]);
        sums.add_clip(&still, &still);
        assert!((sums.means().mpjpe - 0.01 * 2.0 / 12.0).abs() < 1e-12);
    }

    #[test]
    fn gt_free_measures_see_deviation_from_raw_and_the_smoothed_motion_only() {
        let raw: Vec<Pose> = (0..50)
            .map(|t| {
                let mut pose = rest_pose();
                pose[5].x += if t % 2 == 0 { 0.01 } else { -0.01 };
                pose
            })
            .collect();
        let smoothed = vec![rest_pose(); 50];
        let mut sums = GtFreeSums::default();
        sums.add_clip(&smoothed, &raw);
        let m = sums.means();
        assert!(m.mean_accel.abs() < 1e-12 && m.bone_std.abs() < 1e-12);
        // One joint of 24 deviates by 1 cm in every frame: mean 1/24 cm, p95 0 (fewer than 5 % deviate).
        assert!((m.raw_deviation - 0.01 / 24.0).abs() < 1e-12);
        assert_eq!(m.raw_deviation_p95, 0.0);
        let mut raw_itself = GtFreeSums::default();
        raw_itself.add_clip(&raw, &raw);
        assert!(raw_itself.means().mean_accel > 0.0 && raw_itself.means().raw_deviation == 0.0);
    }
}
