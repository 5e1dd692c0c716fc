//! Regions of interest and the rotated, resampled crops that feed the two networks (BLAZEPOSE.md §1–§3).
//!
//! Sampling reproduces OpenCV's `warpPerspective(INTER_LINEAR)` on 8-bit pictures as MediaPipe uses it: the source
//! coordinate of a tensor pixel is rounded to 1/32 pixel and the four neighbours are blended with the same integer
//! weights and rounding, so both implementations see (nearly) the same tensor values.

use crate::estimate::source::Frame;

/// A rotated rectangle in normalized image coordinates (x over the width, y over the height, y down), rotation in
/// radians, clockwise on screen (MediaPipe's `NormalizedRect`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roi {
    /// Centre, as a fraction of the image width from the left edge.
    pub x_center: f64,
    /// Centre, as a fraction of the image height from the top edge.
    pub y_center: f64,
    /// Width as a fraction of the image width (before rotation).
    pub width: f64,
    /// Height as a fraction of the image height (before rotation).
    pub height: f64,
    /// Rotation about the centre, radians, clockwise on screen.
    pub rotation: f64,
}

/// MediaPipe's RectTransformation scale for the ROI built from a detection (PoseDetectionToRoi).
pub const DETECTION_ROI_SCALE: f64 = 1.25;
/// The scale for the ROI built from the auxiliary landmarks (PoseLandmarksToRoi). Older MediaPipe graphs used
/// 1.5 here; 0.10.14 uses 1.25 (BLAZEPOSE.md §2), and 1.5 makes the reference test fail by ~150 mm.
pub const LANDMARKS_ROI_SCALE: f64 = 1.25;

/// `a` wrapped into [-π, π).
pub fn normalize_radians(a: f64) -> f64 {
    use std::f64::consts::PI;
    a - 2.0 * PI * ((a + PI) / (2.0 * PI)).floor()
}

impl Roi {
    /// The square ROI that AlignmentPointsRects (target angle 90°) + RectTransformation (× `scale`, square_long)
    /// build from a centre point and a scale/rotation point, both normalized, in a `width`×`height` picture.
    pub fn from_alignment_points(
        centre: [f64; 2],
        scale_point: [f64; 2],
        width: u32,
        height: u32,
        scale: f64,
    ) -> Self {
        let (w, h) = (f64::from(width), f64::from(height));
        let (x0, y0) = (centre[0] * w, centre[1] * h);
        let (x1, y1) = (scale_point[0] * w, scale_point[1] * h);
        let size_px = 2.0 * (x1 - x0).hypot(y1 - y0);
        let rotation = normalize_radians(std::f64::consts::FRAC_PI_2 - (-(y1 - y0)).atan2(x1 - x0));
        // square_long: the long side of (size/W·W, size/H·H) is `size_px` itself.
        Self {
            x_center: centre[0],
            y_center: centre[1],
            width: size_px / w * scale,
            height: size_px / h * scale,
            rotation,
        }
    }

    /// The ROI's side in pixels (the landmark ROI is square in pixels).
    pub fn side_px(&self, image_width: u32) -> f64 {
        self.width * f64::from(image_width)
    }
}

/// What a sample outside the picture takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Border {
    /// 0 (the detector's letterbox bars).
    Zero,
    /// The nearest edge pixel (the landmark crop).
    Replicate,
}

/// The affine map from tensor pixel (u, v) to source pixel (x, y): `(x, y) = origin + u·du + v·dv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensorToImage {
    /// Source pixel (x, y) of tensor pixel (0, 0).
    pub origin: [f64; 2],
    /// Source-pixel step of one tensor column (u + 1).
    pub du: [f64; 2],
    /// Source-pixel step of one tensor row (v + 1).
    pub dv: [f64; 2],
}

impl TensorToImage {
    /// A rotated rectangle of `side_x`×`side_y` source pixels centred at `centre_px`, rotated by `rotation`, mapped
    /// onto a `size`×`size` tensor with corners on corners (as getPerspectiveTransform of the box points does).
    pub fn rotated(
        centre_px: [f64; 2],
        side_x: f64,
        side_y: f64,
        rotation: f64,
        size: usize,
    ) -> Self {
        let (sin, cos) = rotation.sin_cos();
        let n = size as f64;
        // Tensor (u, v) → rectangle offset ((u/n − ½)·side_x, (v/n − ½)·side_y) → rotate → translate.
        let du = [cos * side_x / n, sin * side_x / n];
        let dv = [-sin * side_y / n, cos * side_y / n];
        let origin = [
            centre_px[0] - 0.5 * side_x * cos + 0.5 * side_y * sin,
            centre_px[1] - 0.5 * side_x * sin - 0.5 * side_y * cos,
        ];
        Self { origin, du, dv }
    }
}

/// Fills an NHWC `size`×`size`×3 tensor with `value = byte · scale + offset`, sampling `frame` bilinearly through
/// `map` (OpenCV fixed-point semantics, see the module note).
pub fn sample_into(
    frame: &Frame,
    map: &TensorToImage,
    size: usize,
    border: Border,
    scale: f32,
    offset: f32,
    out: &mut [f32],
) {
    debug_assert_eq!(out.len(), size * size * 3);
    let width = frame.width as i64;
    let height = frame.height as i64;
    if width == 0 || height == 0 || frame.rgb.len() < (width * height * 3) as usize {
        out.fill(offset);
        return;
    }
    let rgb = &frame.rgb;
    let row_bytes = (width * 3) as usize;
    // Byte value → tensor value, once per possible byte.
    let mut lut = [0f32; 256];
    for (byte, value) in lut.iter_mut().enumerate() {
        *value = byte as f32 * scale + offset;
    }
    for v in 0..size {
        let vf = v as f64;
        let row_x = map.origin[0] + vf * map.dv[0];
        let row_y = map.origin[1] + vf * map.dv[1];
        let out_row = &mut out[v * size * 3..(v + 1) * size * 3];
        for u in 0..size {
            let uf = u as f64;
            let x = row_x + uf * map.du[0];
            let y = row_y + uf * map.du[1];
            // 1/32-pixel fixed point, as OpenCV's INTER_TAB_SIZE.
            let xq = (x * 32.0).round_ties_even() as i64;
            let yq = (y * 32.0).round_ties_even() as i64;
            let (x0, fx) = (xq >> 5, xq & 31);
            let (y0, fy) = (yq >> 5, yq & 31);
            let weights = [
                (32 - fx) * (32 - fy) * 32,
                fx * (32 - fy) * 32,
                (32 - fx) * fy * 32,
                fx * fy * 32,
            ];
            let inside = x0 >= 0 && y0 >= 0 && x0 + 1 < width && y0 + 1 < height;
            let mut sums = [0i64; 3];
            if inside {
                let base = y0 as usize * row_bytes + x0 as usize * 3;
                let below = base + row_bytes;
                for c in 0..3 {
                    sums[c] = weights[0] * i64::from(rgb[base + c])
                        + weights[1] * i64::from(rgb[base + 3 + c])
                        + weights[2] * i64::from(rgb[below + c])
                        + weights[3] * i64::from(rgb[below + 3 + c]);
                }
            } else {
                let neighbours = [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)];
                for (weight, (nx, ny)) in weights.iter().zip(neighbours) {
                    let (nx, ny) = match border {
                        Border::Replicate => (nx.clamp(0, width - 1), ny.clamp(0, height - 1)),
                        Border::Zero => {
                            if nx < 0 || ny < 0 || nx >= width || ny >= height {
                                continue;
                            }
                            (nx, ny)
                        }
                    };
                    let at = ny as usize * row_bytes + nx as usize * 3;
                    for c in 0..3 {
                        sums[c] += weight * i64::from(rgb[at + c]);
                    }
                }
            }
            for c in 0..3 {
                let byte = ((sums[c] + (1 << 14)) >> 15).clamp(0, 255) as usize;
                out_row[u * 3 + c] = lut[byte];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(width: u32, height: u32) -> Frame {
        let mut rgb = Vec::new();
        for y in 0..height {
            for x in 0..width {
                rgb.extend_from_slice(&[(x * 10) as u8, (y * 10) as u8, 7]);
            }
        }
        Frame {
            index: 0,
            time_s: 0.0,
            width,
            height,
            rgb,
        }
    }

    #[test]
    fn identity_map_copies_pixels_and_bilinear_halves_blend() {
        let frame = gradient(8, 8);
        let map = TensorToImage::rotated([4.0, 4.0], 8.0, 8.0, 0.0, 8);
        let mut out = vec![0.0; 8 * 8 * 3];
        sample_into(&frame, &map, 8, Border::Replicate, 1.0, 0.0, &mut out);
        assert_eq!(out[(3 * 8 + 5) * 3], 50.0);
        assert_eq!(out[(3 * 8 + 5) * 3 + 1], 30.0);
        let half = TensorToImage {
            origin: [0.5, 0.0],
            du: [1.0, 0.0],
            dv: [0.0, 1.0],
        };
        sample_into(&frame, &half, 8, Border::Replicate, 1.0, 0.0, &mut out);
        assert_eq!(out[2 * 3], 25.0);
    }

    #[test]
    fn zero_border_darkens_and_replicate_extends() {
        let frame = gradient(4, 4);
        let outside = TensorToImage {
            origin: [-10.0, 1.0],
            du: [1.0, 0.0],
            dv: [0.0, 1.0],
        };
        let mut out = vec![0.0; 2 * 2 * 3];
        sample_into(
            &frame,
            &outside,
            2,
            Border::Zero,
            2.0 / 255.0,
            -1.0,
            &mut out,
        );
        assert!(out.iter().all(|&v| v == -1.0));
        sample_into(&frame, &outside, 2, Border::Replicate, 1.0, 0.0, &mut out);
        assert_eq!(out[1], 10.0, "row 1 of the left edge");
        assert_eq!(out[2], 7.0);
    }

    #[test]
    fn quarter_turn_rotates_the_sampling_grid() {
        // Rotation +90° (clockwise on screen): moving along tensor u moves down the picture.
        let map = TensorToImage::rotated([50.0, 50.0], 10.0, 10.0, std::f64::consts::FRAC_PI_2, 10);
        assert!((map.du[0]).abs() < 1e-12 && (map.du[1] - 1.0).abs() < 1e-12);
        assert!((map.dv[0] + 1.0).abs() < 1e-12 && map.dv[1].abs() < 1e-12);
        assert!((map.origin[0] - 55.0).abs() < 1e-12 && (map.origin[1] - 45.0).abs() < 1e-12);
    }

    #[test]
    fn roi_points_upward_body_has_zero_rotation() {
        // Hip centre below the scale point, straight up: an upright person → rotation 0, side 2.5 × distance.
        let roi = Roi::from_alignment_points([0.5, 0.6], [0.5, 0.4], 100, 200, DETECTION_ROI_SCALE);
        assert!(roi.rotation.abs() < 1e-12);
        let side_px = 2.0 * 0.2 * 200.0 * DETECTION_ROI_SCALE;
        assert!((roi.width * 100.0 - side_px).abs() < 1e-9);
        assert!((roi.height * 200.0 - side_px).abs() < 1e-9);
        assert!(
            (normalize_radians(3.5 * std::f64::consts::PI) + 0.5 * std::f64::consts::PI).abs()
                < 1e-12
        );
    }
}
