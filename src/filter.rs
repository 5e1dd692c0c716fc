//! Fusing the several Gaussian predictions that overlapping windows make for the same frame.
//!
//! A window smoother with stride 1 predicts every frame once per window that contains it, each prediction with its
//! own per-joint covariance. Precision weighting is the product of those Gaussians: Σ⁻¹ = Σᵢ Σᵢ⁻¹ and
//! μ = Σ Σᵢ Σᵢ⁻¹ μᵢ, so confident windows (typically those that see the frame with context on both sides) count
//! more. The product assumes the predictions' errors are independent; they are not (the windows share most of
//! their input), so the reported covariance is n·(Σᵢ Σᵢ⁻¹)⁻¹ -- the harmonic mean of the n covariances, the product
//! rule under fully correlated errors -- which keeps calibration at the single-window level instead of claiming
//! n-fold confidence. Uniform fusion (the reference code's averaging) is kept for comparison; it averages means
//! and covariances (never Cholesky factors, whose average is not the factor of anything meaningful).

use nalgebra::{Matrix3, Vector3};

use crate::skeleton::{BONE_COUNT, JOINT_COUNT, Pose, bone_lengths, bones};

/// How predictions of one frame are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Fusion {
    /// Product of Gaussians (inverse-covariance weighting).
    #[default]
    Precision,
    /// Plain average of means and of covariances.
    Uniform,
}

impl Fusion {
    /// Suffix used in method names (`hpstm-uniform`).
    pub fn suffix(self) -> &'static str {
        match self {
            Fusion::Precision => "",
            Fusion::Uniform => "-uniform",
        }
    }
}

/// Covariances are floored at this variance (m²) before inversion, so a degenerate prediction cannot take over.
const MIN_VARIANCE_M2: f64 = 1e-10;

/// Running sums for one frame: every window's prediction of it is added, then [`FrameFusion::fused`] combines them.
#[derive(Clone, Debug)]
pub struct FrameFusion {
    fusion: Fusion,
    count: u32,
    /// Precision: Σ Σᵢ⁻¹ per joint; uniform: Σ Σᵢ.
    matrix_sum: [Matrix3<f64>; JOINT_COUNT],
    /// Precision: Σ Σᵢ⁻¹ μᵢ per joint; uniform: Σ μᵢ.
    vector_sum: [Vector3<f64>; JOINT_COUNT],
}

impl FrameFusion {
    /// An empty accumulator for one frame's window predictions, fused by `fusion`.
    pub fn new(fusion: Fusion) -> Self {
        Self {
            fusion,
            count: 0,
            matrix_sum: [Matrix3::zeros(); JOINT_COUNT],
            vector_sum: [Vector3::zeros(); JOINT_COUNT],
        }
    }

    /// Empties the sums for reuse.
    pub fn clear(&mut self) {
        self.count = 0;
        self.matrix_sum = [Matrix3::zeros(); JOINT_COUNT];
        self.vector_sum = [Vector3::zeros(); JOINT_COUNT];
    }

    /// Number of predictions added so far.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Adds one prediction of the frame: per-joint means (m) and covariances (m²).
    pub fn add(&mut self, means: &Pose, covariances: &[Matrix3<f64>; JOINT_COUNT]) {
        self.count += 1;
        for joint in 0..JOINT_COUNT {
            let covariance = regularised(&covariances[joint]);
            match self.fusion {
                Fusion::Precision => {
                    let precision = symmetric_inverse(&covariance);
                    self.matrix_sum[joint] += precision;
                    self.vector_sum[joint] += precision * means[joint];
                }
                Fusion::Uniform => {
                    self.matrix_sum[joint] += covariance;
                    self.vector_sum[joint] += means[joint];
                }
            }
        }
    }

    /// The fused pose and per-joint covariance, or `None` before any prediction was added.
    pub fn fused(&self) -> Option<(Pose, Box<[Matrix3<f64>; JOINT_COUNT]>)> {
        if self.count == 0 {
            return None;
        }
        let n = f64::from(self.count);
        let mut pose = [Vector3::zeros(); JOINT_COUNT];
        let mut covariances = Box::new([Matrix3::zeros(); JOINT_COUNT]);
        for joint in 0..JOINT_COUNT {
            match self.fusion {
                Fusion::Precision => {
                    let joint_covariance = symmetric_inverse(&self.matrix_sum[joint]);
                    pose[joint] = joint_covariance * self.vector_sum[joint];
                    covariances[joint] = joint_covariance * n;
                }
                Fusion::Uniform => {
                    pose[joint] = self.vector_sum[joint] / n;
                    covariances[joint] = self.matrix_sum[joint] / n;
                }
            }
        }
        Some((pose, covariances))
    }
}

/// The performer's bone lengths, estimated as the weighted running mean over every window's prediction since the
/// stream began.
///
/// Each window's forward-kinematics decoder predicts one skeleton, so its poses have constant bones; fusing
/// several windows (each with its own estimate) does not. Re-imposing one skeleton on the fused pose
/// ([`crate::skeleton::nearest_with_bone_lengths`]) restores constant bones across the whole stream. The mean
/// only uses windows already run, so it is causal and works when streaming. The caller weights each window (see
/// [`crate::smooth::hpstm`]: windows padded beyond the stream count less) and may pass the window's covariances,
/// which weight each bone by how well that window knows its length ([`BoneLengthPrior::add`]): otherwise the first
/// seconds of a stream, where the mean rests on few windows, keep whatever lengths those windows saw for long.
#[derive(Clone, Debug, Default)]
pub struct BoneLengthPrior {
    sums: [f64; BONE_COUNT],
    weights: [f64; BONE_COUNT],
}

impl BoneLengthPrior {
    /// Forgets every skeleton seen (a new stretch of poses).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Adds one predicted skeleton (any pose of a window: they all have the window's bones) with `weight` (a
    /// weight that is not positive and finite adds nothing). With `covariances`, the window's predicted Σ of each
    /// joint of that pose, each bone counts by `weight` over the variance of its length, uᵀ(Σ_parent + Σ_child)u
    /// for u the bone's direction: only the part of either end's error along the bone lengthens or shortens it, so
    /// a window that saw a limb end-on along the camera ray, where monocular depth is worst, says little about
    /// that limb's length.
    pub fn add(
        &mut self,
        pose: &Pose,
        covariances: Option<&[Matrix3<f64>; JOINT_COUNT]>,
        weight: f64,
    ) {
        let lengths = bone_lengths(pose);
        if !(weight > 0.0 && weight.is_finite() && lengths.iter().all(|l| l.is_finite())) {
            return;
        }
        for (bone, (parent, child)) in bones().enumerate() {
            let precision = match covariances {
                Some(sigma) => {
                    let ends = sigma[parent] + sigma[child];
                    let variance = (pose[child] - pose[parent])
                        .try_normalize(f64::EPSILON)
                        .map_or_else(|| ends.trace(), |u| u.dot(&(ends * u)));
                    if !variance.is_finite() {
                        continue;
                    }
                    1.0 / variance.max(MIN_VARIANCE_M2)
                }
                None => 1.0,
            };
            let w = weight * precision;
            if w.is_finite() {
                self.sums[bone] += w * lengths[bone];
                self.weights[bone] += w;
            }
        }
    }

    /// The weighted mean bone lengths, or `None` before any skeleton was added.
    pub fn mean(&self) -> Option<[f64; BONE_COUNT]> {
        self.weights
            .iter()
            .all(|w| *w > 0.0)
            .then(|| std::array::from_fn(|bone| self.sums[bone] / self.weights[bone]))
    }
}

/// Settings of [`LayoutCorrection`]: the model card's `layout_correction` section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutCorrectionConfig {
    /// Memory of the running mean (an exponential one of this many frames), so that a new performer takes over.
    pub horizon_frames: f64,
    /// Frames of evidence at which half the measured offset is applied (shrinks the first seconds' estimate).
    pub shrink_frames: f64,
    /// Residuals longer than this are cut to it before they count (a left/right swap or an outlier is not layout), m.
    pub residual_clip_m: f64,
    /// Frames per independent residual sample: the estimator's noise is correlated over a few frames, so the
    /// standard error of the mean is √(variance · this / frames). An offset within about one standard error of
    /// zero is shrunk away (positive-part James–Stein), so a body the model already fits is left alone.
    pub correlation_frames: f64,
}

/// The performer's own body layout, put back on the smoothed pose: a per-joint offset, learned from the stream.
///
/// A learned smoother maps every window onto the bodies it was trained on. For a body outside them (another
/// spine curve, other hip and collar placement) it puts some joints a steady few centimetres off, and because each
/// window sees only one second, no window can tell. The whole stream can: the raw input scatters around the true
/// joint, so the running mean of input − smoothed, taken in the body's heading frame (x forward, y left, z up;
/// heading from the hips and shoulders), is the smoother's own offset for this body, and adding it back removes
/// it. Causal: frame t is corrected with the residuals of frames before it. Input noise that is not zero-mean
/// (an estimator's own joint layout) is followed too, which is what the input says the joint is.
#[derive(Clone, Debug)]
pub struct LayoutCorrection {
    config: LayoutCorrectionConfig,
    /// Decayed sums of the clipped residual (heading frame) and of its squared length, per joint, and their weight.
    residual_sums: [Vector3<f64>; JOINT_COUNT],
    square_sums: [f64; JOINT_COUNT],
    weight: f64,
}

impl LayoutCorrection {
    /// A correction that has seen nothing yet (it changes no pose until it has).
    pub fn new(config: LayoutCorrectionConfig) -> Self {
        LayoutCorrection {
            config,
            residual_sums: [Vector3::zeros(); JOINT_COUNT],
            square_sums: [0.0; JOINT_COUNT],
            weight: 0.0,
        }
    }

    /// Forgets the stream (a new performer or stretch of poses).
    pub fn clear(&mut self) {
        *self = Self::new(self.config);
    }

    /// The offset applied to each joint now, in the heading frame, m.
    fn offsets_in_heading(&self) -> [Vector3<f64>; JOINT_COUNT] {
        if self.weight <= 0.0 {
            return [Vector3::zeros(); JOINT_COUNT];
        }
        let evidence = self.weight / (self.weight + self.config.shrink_frames.max(0.0));
        std::array::from_fn(|j| {
            let mean = self.residual_sums[j] / self.weight;
            let mean_squared = mean.norm_squared();
            let variance = (self.square_sums[j] / self.weight - mean_squared).max(0.0);
            let standard_error_squared =
                variance * self.config.correlation_frames.max(0.0) / self.weight;
            let significance = if mean_squared > 0.0 {
                (1.0 - standard_error_squared / mean_squared).max(0.0)
            } else {
                0.0
            };
            mean * (evidence * significance)
        })
    }

    /// `smoothed` with the current offsets added; then `input`'s residual against `smoothed` (before the
    /// correction) joins the estimate for the frames after it.
    pub fn correct(&mut self, smoothed: &Pose, input: &Pose) -> Pose {
        let body_from_heading = heading_frame(smoothed);
        let offsets = self.offsets_in_heading();
        let corrected = std::array::from_fn(|j| smoothed[j] + body_from_heading * offsets[j]);
        let decay = 1.0 - 1.0 / self.config.horizon_frames.max(1.0);
        let clip = self.config.residual_clip_m;
        let finite = input.iter().all(|v| v.iter().all(|c| c.is_finite()));
        if finite {
            self.weight = self.weight * decay + 1.0;
            for j in 0..JOINT_COUNT {
                let mut residual = input[j] - smoothed[j];
                let length = residual.norm();
                if length > clip && length > 0.0 {
                    residual *= clip / length;
                }
                self.residual_sums[j] =
                    self.residual_sums[j] * decay + body_from_heading.transpose() * residual;
                self.square_sums[j] = self.square_sums[j] * decay + residual.norm_squared();
            }
        }
        corrected
    }
}

/// The rotation from the body's heading frame (x forward, y left, z up; left from the hips and the shoulders,
/// levelled) to the pose's frame; the identity where hips and shoulders give no horizontal direction.
pub fn heading_frame(pose: &Pose) -> Matrix3<f64> {
    use crate::skeleton::joint::{LEFT_HIP, LEFT_SHOULDER, RIGHT_HIP, RIGHT_SHOULDER};
    let lateral = pose[LEFT_HIP] - pose[RIGHT_HIP] + pose[LEFT_SHOULDER] - pose[RIGHT_SHOULDER];
    let Some(left) = Vector3::new(lateral.x, lateral.y, 0.0).try_normalize(1e-9) else {
        return Matrix3::identity();
    };
    let up = Vector3::z();
    Matrix3::from_columns(&[left.cross(&up), left, up])
}

/// Settings of [`ModelFallback`]: the model card's `classical_fallback` section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FallbackConfig {
    /// σ of the classical smoother's own error per axis, added to the model's covariance, m.
    pub reference_sigma_m: f64,
    /// Mahalanobis distance below which the model's pose stands as it is.
    pub onset: f64,
    /// Distance from which the classical pose is taken whole (linear in between).
    pub full: f64,
    /// Weight of the previous frame's distance in the smoothed distance (0: none), so that the blend follows
    /// sustained disagreement and does not flicker with single frames.
    pub smoothing: f64,
}

/// Where the model and a classical smoother disagree by more than the model's own covariance explains, the
/// classical pose is taken.
///
/// A learned smoother is only as fast as the motion it was trained on: a high knee lift on a treadmill is pulled
/// towards a gentler one while the covariance stays small. A short Savitzky–Golay fit follows any motion, noise
/// included. With d = classical − model and m = √(dᵀ(Σ + σ²I)⁻¹d) per joint (σ the classical smoother's own
/// error, Σ the covariance passed in: the smoother passes the fused one before its calibration scale, so that
/// calibrating the covariance does not move poses), smoothed over frames, the output is model + w·d with
/// w = clamp((m − onset)/(full − onset), 0, 1): ordinary noise leaves m small and the model's pose as it is.
#[derive(Clone, Debug)]
pub struct ModelFallback {
    config: FallbackConfig,
    distances: [f64; JOINT_COUNT],
}

impl ModelFallback {
    /// A fallback that has seen nothing yet.
    pub fn new(config: FallbackConfig) -> Self {
        ModelFallback {
            config,
            distances: [0.0; JOINT_COUNT],
        }
    }

    /// Forgets the stream.
    pub fn clear(&mut self) {
        self.distances = [0.0; JOINT_COUNT];
    }

    /// `model` moved towards `classical` per joint by how far the two disagree in units of `covariance`.
    pub fn blend(
        &mut self,
        model: &Pose,
        covariance: &[Matrix3<f64>; JOINT_COUNT],
        classical: &Pose,
    ) -> Pose {
        let c = self.config;
        let reference_variance = c.reference_sigma_m * c.reference_sigma_m;
        let span = (c.full - c.onset).max(f64::EPSILON);
        let smoothing = c.smoothing.clamp(0.0, 1.0);
        std::array::from_fn(|j| {
            let difference = classical[j] - model[j];
            let inverse = symmetric_inverse(&regularised(
                &(covariance[j] + Matrix3::identity() * reference_variance),
            ));
            let distance = difference.dot(&(inverse * difference)).max(0.0).sqrt();
            if !distance.is_finite() {
                return model[j];
            }
            self.distances[j] = smoothing * self.distances[j] + (1.0 - smoothing) * distance;
            let weight = ((self.distances[j] - c.onset) / span).clamp(0.0, 1.0);
            model[j] + difference * weight
        })
    }
}

fn regularised(covariance: &Matrix3<f64>) -> Matrix3<f64> {
    let symmetric = (covariance + covariance.transpose()) * 0.5;
    symmetric + Matrix3::identity() * MIN_VARIANCE_M2
}

/// Inverse of a symmetric positive-definite 3×3 matrix through its Cholesky factor; falls back to a diagonal
/// inverse if rounding made it indefinite (it is regularised first, so this is a guard, not a path in practice).
fn symmetric_inverse(matrix: &Matrix3<f64>) -> Matrix3<f64> {
    match matrix.cholesky() {
        Some(cholesky) => cholesky.inverse(),
        None => Matrix3::from_diagonal(&matrix.diagonal().map(|v| 1.0 / v.max(MIN_VARIANCE_M2))),
    }
}

/// Fractions of joints whose true position lies inside the predicted 1σ, 2σ and 3σ ellipsoids (Mahalanobis
/// distance ≤ 1, 2, 3). For a calibrated 3-D Gaussian: 0.199, 0.739, 0.971.
#[derive(Clone, Copy, Debug, Default)]
pub struct CoverageSums {
    inside: [u64; 3],
    joints: u64,
}

impl CoverageSums {
    /// Counts, for each joint of one frame, whether `truth` lies inside the 1σ, 2σ and 3σ ellipsoids of
    /// `covariances` (m²) around `estimate` (m).
    pub fn add(
        &mut self,
        estimate: &Pose,
        covariances: &[Matrix3<f64>; JOINT_COUNT],
        truth: &Pose,
    ) {
        for joint in 0..JOINT_COUNT {
            let precision = symmetric_inverse(&regularised(&covariances[joint]));
            let error = truth[joint] - estimate[joint];
            let squared = error.dot(&(precision * error));
            for (k, inside) in self.inside.iter_mut().enumerate() {
                let sigma = (k + 1) as f64;
                *inside += u64::from(squared <= sigma * sigma);
            }
            self.joints += 1;
        }
    }

    /// Pools another set of counts into this one.
    pub fn merge(&mut self, other: &CoverageSums) {
        for (a, b) in self.inside.iter_mut().zip(other.inside) {
            *a += b;
        }
        self.joints += other.joints;
    }

    /// (1σ, 2σ, 3σ) fractions, or `None` when nothing was added.
    pub fn fractions(&self) -> Option<[f64; 3]> {
        (self.joints > 0).then(|| self.inside.map(|count| count as f64 / self.joints as f64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant_pose(v: Vector3<f64>) -> Pose {
        [v; JOINT_COUNT]
    }

    /// A standing body facing `heading` (radians about z): hips and shoulders across, the rest on a vertical line.
    fn standing(heading: f64) -> Pose {
        use crate::skeleton::joint::{LEFT_HIP, LEFT_SHOULDER, RIGHT_HIP, RIGHT_SHOULDER};
        let left = Vector3::new(-heading.sin(), heading.cos(), 0.0);
        std::array::from_fn(|j| {
            let height = Vector3::new(0.0, 0.0, 0.05 * j as f64);
            match j {
                LEFT_HIP | LEFT_SHOULDER => height + left * 0.1,
                RIGHT_HIP | RIGHT_SHOULDER => height - left * 0.1,
                _ => height,
            }
        })
    }

    fn layout_settings() -> LayoutCorrectionConfig {
        LayoutCorrectionConfig {
            horizon_frames: 300.0,
            shrink_frames: 30.0,
            residual_clip_m: 0.1,
            correlation_frames: 5.0,
        }
    }

    #[test]
    fn the_layout_correction_finds_a_steady_offset_in_the_heading_frame_while_the_body_turns() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut correction = LayoutCorrection::new(layout_settings());
        // The smoother puts joint 3 four centimetres behind and one below where it is, whichever way the body faces.
        let offset_in_heading = Vector3::new(-0.04, 0.0, -0.01);
        let mut last_error = f64::NAN;
        for frame in 0..900 {
            let heading = frame as f64 * 0.01;
            let truth = standing(heading);
            let mut smoothed = truth;
            smoothed[3] -= heading_frame(&truth) * offset_in_heading;
            let input: Pose = std::array::from_fn(|j| {
                truth[j] + Vector3::from_fn(|_, _| rng.random_range(-0.03..0.03))
            });
            let corrected = correction.correct(&smoothed, &input);
            last_error = (corrected[3] - truth[3]).norm();
            if frame == 0 {
                assert_eq!(
                    corrected, smoothed,
                    "nothing is known before the first residual"
                );
            }
        }
        assert!(last_error < 0.006, "joint 3 still {last_error} m off");
    }

    #[test]
    fn the_layout_correction_leaves_a_body_the_smoother_already_fits_nearly_alone() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let mut correction = LayoutCorrection::new(layout_settings());
        let truth = standing(0.3);
        let mut largest: f64 = 0.0;
        for _ in 0..600 {
            let input: Pose = std::array::from_fn(|j| {
                truth[j] + Vector3::from_fn(|_, _| rng.random_range(-0.03..0.03))
            });
            let corrected = correction.correct(&truth, &input);
            for (c, t) in corrected.iter().zip(&truth) {
                largest = largest.max((c - t).norm());
            }
        }
        // Uniform noise of ±3 cm per axis: the mean of a few hundred draws strays by millimetres, and the
        // significance test takes most of that away.
        assert!(largest < 0.004, "moved a fitting pose by {largest} m");
    }

    fn fallback_settings() -> FallbackConfig {
        FallbackConfig {
            reference_sigma_m: 0.03,
            onset: 1.0,
            full: 2.5,
            smoothing: 0.7,
        }
    }

    #[test]
    fn the_fallback_keeps_the_model_within_its_covariance_and_follows_sustained_disagreement() {
        let mut fallback = ModelFallback::new(fallback_settings());
        let model = standing(0.0);
        let covariance = [Matrix3::identity() * 1e-4; JOINT_COUNT];
        // 2 cm apart: m = 0.02 / √(1e-4 + 9e-4) ≈ 0.63, under the onset.
        let near: Pose = std::array::from_fn(|j| model[j] + Vector3::new(0.02, 0.0, 0.0));
        for _ in 0..20 {
            assert_eq!(fallback.blend(&model, &covariance, &near), model);
        }
        // 15 cm apart (m ≈ 4.7): a single frame of it moves the model part of the way, a sustained one all of it.
        let far: Pose = std::array::from_fn(|j| model[j] + Vector3::new(0.15, 0.0, 0.0));
        let first = fallback.blend(&model, &covariance, &far);
        assert!(
            first[0].x > 0.0 && first[0].x < 0.15 * 0.7,
            "one frame of disagreement took {}",
            first[0].x
        );
        let mut blended = first;
        for _ in 0..20 {
            blended = fallback.blend(&model, &covariance, &far);
        }
        assert!((blended[0] - far[0]).norm() < 1e-9);
        // A model that says it is unsure about a joint keeps it: the same 15 cm within a 20 cm σ.
        let mut fallback = ModelFallback::new(fallback_settings());
        let unsure = [Matrix3::identity() * 4e-2; JOINT_COUNT];
        for _ in 0..20 {
            assert_eq!(fallback.blend(&model, &unsure, &far), model);
        }
    }

    #[test]
    fn the_bone_prior_is_the_weighted_mean_and_ignores_unusable_weights() {
        let skeleton = |scale: f64| -> Pose {
            std::array::from_fn(|j| Vector3::new(0.0, 0.0, scale * j as f64))
        };
        let mut prior = BoneLengthPrior::default();
        assert!(prior.mean().is_none());
        prior.add(&skeleton(1.0), None, 3.0);
        prior.add(&skeleton(2.0), None, 1.0);
        prior.add(&skeleton(50.0), None, 0.0);
        prior.add(&skeleton(50.0), None, f64::NAN);
        prior.add(&skeleton(50.0), None, -1.0);
        let lengths = bone_lengths(&skeleton(1.0));
        let mean = prior.mean().unwrap();
        for (bone, (&m, &l)) in mean.iter().zip(&lengths).enumerate() {
            // (3·l + 1·2l) / 4 = 1.25 l
            assert!((m - 1.25 * l).abs() < 1e-12, "bone {bone}: {m} vs {l}");
        }
    }

    #[test]
    fn the_bone_prior_weighs_a_length_by_the_variance_along_its_bone() {
        // Every joint on the z axis, so every bone points along z.
        let skeleton = |scale: f64| -> Pose {
            std::array::from_fn(|j| Vector3::new(0.0, 0.0, scale * j as f64))
        };
        // Window A is unsure across its bones but sure along them (length variance 2 × 1e-4 m²); window B the
        // other way round (2 × 3e-4 m²), though its trace is 50 times smaller: A must count three times as much.
        let across = [Matrix3::from_diagonal(&Vector3::new(1e-2, 1e-2, 1e-4)); JOINT_COUNT];
        let along = [Matrix3::from_diagonal(&Vector3::new(1e-5, 1e-5, 3e-4)); JOINT_COUNT];
        let mut prior = BoneLengthPrior::default();
        prior.add(&skeleton(1.0), Some(&across), 1.0);
        prior.add(&skeleton(2.0), Some(&along), 1.0);
        // A covariance that is not a number says nothing about any length.
        prior.add(
            &skeleton(50.0),
            Some(&[Matrix3::from_element(f64::NAN); JOINT_COUNT]),
            1.0,
        );
        let lengths = bone_lengths(&skeleton(1.0));
        let mean = prior.mean().unwrap();
        for (bone, (&m, &l)) in mean.iter().zip(&lengths).enumerate() {
            // (3·l + 1·2l) / 4 = 1.25 l
            assert!((m - 1.25 * l).abs() < 1e-9, "bone {bone}: {m} vs {l}");
        }
    }

    #[test]
    fn precision_fusion_weights_by_inverse_covariance() {
        let mut fusion = FrameFusion::new(Fusion::Precision);
        let sharp = [Matrix3::identity() * 1e-4; JOINT_COUNT];
        let broad = [Matrix3::identity() * 4e-4; JOINT_COUNT];
        fusion.add(&constant_pose(Vector3::new(0.0, 0.0, 0.0)), &sharp);
        fusion.add(&constant_pose(Vector3::new(1.0, 0.0, 0.0)), &broad);
        let (pose, covariance) = fusion.fused().unwrap();
        // Weights 1/1e-4 and 1/4e-4: the mean lies a fifth of the way towards the broad prediction.
        // (The 1e-10 m² variance floor moves it by ~1e-7.)
        assert!((pose[5].x - 0.2).abs() < 1e-6, "{}", pose[5].x);
        // Two predictions, combined precision 1.25e4: reported covariance 2 / 1.25e4.
        assert!((covariance[5][(0, 0)] - 2.0 / 1.25e4).abs() < 1e-9);
    }

    #[test]
    fn precision_fusion_respects_anisotropy() {
        // One window is sure about x, the other about y: the fused mean takes each coordinate from the sure one.
        let mut fusion = FrameFusion::new(Fusion::Precision);
        let sure_x = [Matrix3::from_diagonal(&Vector3::new(1e-6, 1.0, 1.0)); JOINT_COUNT];
        let sure_y = [Matrix3::from_diagonal(&Vector3::new(1.0, 1e-6, 1.0)); JOINT_COUNT];
        fusion.add(&constant_pose(Vector3::new(1.0, 5.0, 0.0)), &sure_x);
        fusion.add(&constant_pose(Vector3::new(7.0, 2.0, 0.0)), &sure_y);
        let (pose, _) = fusion.fused().unwrap();
        assert!(
            (pose[0].x - 1.0).abs() < 1e-5 && (pose[0].y - 2.0).abs() < 1e-5,
            "{:?}",
            pose[0]
        );
    }

    #[test]
    fn uniform_fusion_averages() {
        let mut fusion = FrameFusion::new(Fusion::Uniform);
        let sharp = [Matrix3::identity() * 1e-4; JOINT_COUNT];
        let broad = [Matrix3::identity() * 3e-4; JOINT_COUNT];
        fusion.add(&constant_pose(Vector3::new(0.0, 0.0, 0.0)), &sharp);
        fusion.add(&constant_pose(Vector3::new(1.0, 0.0, 0.0)), &broad);
        let (pose, covariance) = fusion.fused().unwrap();
        assert!((pose[0].x - 0.5).abs() < 1e-12);
        assert!((covariance[0][(1, 1)] - 2e-4).abs() < 1e-9);
        fusion.clear();
        assert!(fusion.fused().is_none());
    }

    #[test]
    fn coverage_counts_mahalanobis_shells() {
        let mut sums = CoverageSums::default();
        let covariance = [Matrix3::identity() * 0.01; JOINT_COUNT]; // σ = 0.1 m per axis
        let estimate = constant_pose(Vector3::zeros());
        sums.add(
            &estimate,
            &covariance,
            &constant_pose(Vector3::new(0.05, 0.0, 0.0)),
        ); // 0.5σ
        sums.add(
            &estimate,
            &covariance,
            &constant_pose(Vector3::new(0.0, 0.15, 0.0)),
        ); // 1.5σ
        sums.add(
            &estimate,
            &covariance,
            &constant_pose(Vector3::new(0.0, 0.0, 0.25)),
        ); // 2.5σ
        sums.add(
            &estimate,
            &covariance,
            &constant_pose(Vector3::new(0.4, 0.0, 0.0)),
        ); // 4σ
        let [one, two, three] = sums.fractions().unwrap();
        assert_eq!((one, two, three), (0.25, 0.5, 0.75));
    }
}
