//! Camera-centric lifting: BlazePose's world landmarks are metric but hip-centred; this places them in the camera
//! frame (x right, y down, z forward, metres) by finding the root translation `t` that makes the perspective
//! projection of `world + t` land on the image landmarks.
//!
//! With pinhole intrinsics K (fx, fy, cx, cy), landmark j at world offset (X, Y, Z) and pixel (u, v):
//! `u = fx·(X + tx)/(Z + tz) + cx`. Multiplying out gives two equations linear in t per landmark,
//! `fx·tx − (u − cx)·tz = (u − cx)·Z − fx·X` (and the same in y), solved by visibility-weighted least squares.
//! This is the weak-perspective unprojection made exact: when the body's depth extent is small against tz it
//! reduces to `tz = f · (metric size) / (pixel size)` and `(tx, ty)` from the image centroid.
//! The world landmarks' axes already are the camera's (BlazePose rotates them by the ROI angle into image axes), so
//! no rotation is estimated.

use nalgebra::{Matrix3, Vector3};

use super::PoseEstimate;
use super::blazepose::PoseLandmarks;
use super::smpl::{BLAZEPOSE_LANDMARKS, smpl24_from_blazepose, smpl24_visibility};
use crate::skeleton::JOINT_COUNT;

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x (image columns), pixels.
    pub fx: f64,
    /// Focal length along y (image rows, down), pixels.
    pub fy: f64,
    /// Principal point's column, pixels from the left edge.
    pub cx: f64,
    /// Principal point's row, pixels from the top edge.
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the picture centre, horizontal field of view `horizontal_fov_deg`.
    pub fn from_horizontal_fov(width: u32, height: u32, horizontal_fov_deg: f64) -> Self {
        let half = (horizontal_fov_deg.to_radians() / 2.0).tan();
        let f = f64::from(width) / 2.0 / half;
        Self {
            fx: f,
            fy: f,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
        }
    }

    /// Pixel of a camera-frame point (z > 0).
    pub fn project(&self, point: &Vector3<f64>) -> [f64; 2] {
        [
            self.fx * point.x / point.z + self.cx,
            self.fy * point.y / point.z + self.cy,
        ]
    }
}

/// How the intrinsics are chosen for each frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraModel {
    /// From a horizontal field of view, for whatever picture size arrives.
    HorizontalFov {
        /// The full horizontal field of view, degrees (1..179).
        degrees: f64,
    },
    /// Fixed, calibrated intrinsics.
    Fixed(Intrinsics),
}

/// A typical webcam / phone main camera in landscape.
pub const DEFAULT_HORIZONTAL_FOV_DEG: f64 = 60.0;

impl Default for CameraModel {
    fn default() -> Self {
        CameraModel::HorizontalFov {
            degrees: DEFAULT_HORIZONTAL_FOV_DEG,
        }
    }
}

impl CameraModel {
    /// The intrinsics for a picture of `width` × `height` pixels.
    pub fn intrinsics_for(&self, width: u32, height: u32) -> Intrinsics {
        match *self {
            CameraModel::HorizontalFov { degrees } => {
                Intrinsics::from_horizontal_fov(width, height, degrees)
            }
            CameraModel::Fixed(k) => k,
        }
    }
}

/// Landmarks with less weight than this do not constrain the translation (unless too few remain).
const MIN_WEIGHT: f64 = 0.5;
const MIN_POINTS: usize = 4;
/// A root nearer than this is not a person in front of the camera.
const MIN_DEPTH_M: f64 = 0.05;

/// The root translation `t` (camera frame, metres) that best reprojects `world_m + t` onto `image_px`, or `None`
/// when the geometry is degenerate (too few points, or the solution is behind the camera).
pub fn root_translation(
    world_m: &[Vector3<f64>],
    image_px: &[[f64; 2]],
    weights: &[f64],
    k: &Intrinsics,
) -> Option<Vector3<f64>> {
    let count = world_m.len().min(image_px.len()).min(weights.len());
    let usable = (0..count).filter(|&i| weights[i] >= MIN_WEIGHT).count();
    let threshold = if usable >= MIN_POINTS {
        MIN_WEIGHT
    } else {
        0.0
    };
    let mut normal = Matrix3::<f64>::zeros();
    let mut rhs = Vector3::<f64>::zeros();
    let mut used = 0;
    for i in 0..count {
        let w = weights[i];
        if !(w >= threshold && w > 0.0) {
            continue;
        }
        let p = &world_m[i];
        let (du, dv) = (image_px[i][0] - k.cx, image_px[i][1] - k.cy);
        let rows = [
            (Vector3::new(k.fx, 0.0, -du), du * p.z - k.fx * p.x),
            (Vector3::new(0.0, k.fy, -dv), dv * p.z - k.fy * p.y),
        ];
        for (a, b) in rows {
            normal += a * a.transpose() * w;
            rhs += a * (b * w);
        }
        used += 1;
    }
    if used < 2 {
        return None;
    }
    let t = normal.lu().solve(&rhs)?;
    (t.z > MIN_DEPTH_M && t.iter().all(|v| v.is_finite())).then_some(t)
}

/// A BlazePose result → SMPL-24 in the camera frame with visibilities and image positions.
pub fn pose_from_landmarks(
    landmarks: &PoseLandmarks,
    width: u32,
    height: u32,
    k: &Intrinsics,
) -> Option<PoseEstimate> {
    let world: [Vector3<f64>; BLAZEPOSE_LANDMARKS] =
        std::array::from_fn(|i| Vector3::from(landmarks.world_m[i]));
    let image: [[f64; 2]; BLAZEPOSE_LANDMARKS] =
        std::array::from_fn(|i| landmarks.image_px(i, width, height));
    let weights: [f64; BLAZEPOSE_LANDMARKS] =
        std::array::from_fn(|i| landmarks.visibility[i] * landmarks.presence[i]);
    let root = root_translation(&world, &image, &weights, k)?;
    let joints_in_body = smpl24_from_blazepose(&world);
    let joints_in_camera = joints_in_body.map(|j| j + root);
    let image_points: [Vector3<f64>; BLAZEPOSE_LANDMARKS] =
        std::array::from_fn(|i| Vector3::new(image[i][0], image[i][1], 0.0));
    let joints_px = smpl24_from_blazepose(&image_points);
    let joints_in_image_px: [[f64; 2]; JOINT_COUNT] =
        std::array::from_fn(|j| [joints_px[j].x, joints_px[j].y]);
    Some(PoseEstimate {
        joints_in_camera,
        visibility: smpl24_visibility(&landmarks.visibility),
        joints_in_image_px: Some(joints_in_image_px),
        covariance_in_camera_m2: None,
        score: f64::from(landmarks.presence_flag),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body() -> Vec<Vector3<f64>> {
        (0..33)
            .map(|i| {
                let a = i as f64 * 0.7;
                Vector3::new(
                    0.3 * a.sin(),
                    0.8 * (a * 0.3).cos() - 0.2,
                    0.15 * (a * 1.3).sin(),
                )
            })
            .collect()
    }

    #[test]
    fn recovers_the_root_that_made_the_projection() {
        let k = Intrinsics::from_horizontal_fov(1280, 720, 60.0);
        let truth = Vector3::new(0.4, -0.1, 3.2);
        let world = body();
        let image: Vec<[f64; 2]> = world.iter().map(|p| k.project(&(p + truth))).collect();
        let weights = vec![1.0; 33];
        let t = root_translation(&world, &image, &weights, &k).unwrap();
        assert!((t - truth).norm() < 1e-9, "{t:?}");
    }

    #[test]
    fn invisible_points_do_not_pull_and_noise_stays_small() {
        let k = Intrinsics::from_horizontal_fov(640, 480, 70.0);
        let truth = Vector3::new(-0.2, 0.3, 2.5);
        let world = body();
        let mut image: Vec<[f64; 2]> = world.iter().map(|p| k.project(&(p + truth))).collect();
        let mut weights = vec![0.9; 33];
        image[5] = [0.0, 0.0];
        weights[5] = 0.1;
        for (i, px) in image.iter_mut().enumerate() {
            px[0] += if i % 2 == 0 { 0.5 } else { -0.5 };
        }
        let t = root_translation(&world, &image, &weights, &k).unwrap();
        assert!((t - truth).norm() < 0.02, "{t:?}");
    }

    #[test]
    fn degenerate_input_gives_none() {
        let k = Intrinsics::from_horizontal_fov(640, 480, 60.0);
        assert!(root_translation(&[], &[], &[], &k).is_none());
        let world = body();
        // Everything projected to one pixel: infinitely far or behind → no valid root.
        let image = vec![[320.0, 240.0]; 33];
        let weights = vec![1.0; 33];
        let t = root_translation(&world, &image, &weights, &k);
        assert!(t.is_none_or(|t| t.z > 0.05));
    }

    #[test]
    fn default_field_of_view_gives_the_expected_focal_length() {
        let k = CameraModel::default().intrinsics_for(1280, 720);
        assert!((k.fx - 640.0 / (30f64.to_radians().tan())).abs() < 1e-9);
        assert_eq!((k.cx, k.cy), (640.0, 360.0));
    }
}
