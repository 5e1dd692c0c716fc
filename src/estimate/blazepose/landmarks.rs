//! The BlazePose GHUM landmark network (pose_landmark_full.onnx): rotated 256×256 crop of the ROI, decoding of the
//! 39 landmarks, heatmap refinement, projection back into the picture and rotation of the world landmarks
//! (BLAZEPOSE.md §3–§4).

use ort::session::Session;

use super::BlazePoseError;
use super::crop::{Border, Roi, TensorToImage, sample_into};
use crate::estimate::source::Frame;

/// Side of the landmark network's square input tensor, pixels (the rotated ROI crop).
pub const LANDMARK_INPUT_SIZE: usize = 256;
/// 33 body landmarks + 2 auxiliary (ROI tracking) + 4 unused.
pub const MODEL_LANDMARKS: usize = 39;
/// The BlazePose body landmarks the estimate uses (the first 33 of [`MODEL_LANDMARKS`]).
pub const BODY_LANDMARKS: usize = 33;
/// Auxiliary landmark that becomes the next frame's ROI centre.
pub const AUX_CENTRE: usize = 33;
/// Auxiliary landmark that sets the next ROI's size and rotation.
pub const AUX_SCALE: usize = 34;
const HEATMAP_SIZE: usize = 64;
/// Refinement window side. BLAZEPOSE.md §4 (and the public graph source) say 7, but MediaPipe 0.10.14's outputs
/// are reproduced to 0.02 mm / 0.01 px only with 9: with 7 the auxiliary landmarks land up to ~1 px off, the
/// tracked ROI drifts and the world landmarks differ by ~20 mm on average (tests/estimate_reference.rs).
const HEATMAP_KERNEL: i64 = 9;
const MIN_CONFIDENCE_TO_REFINE: f32 = 0.5;

/// One frame's output of the landmark network, mapped back to the whole picture.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseLandmarks {
    /// Pose presence flag in [0, 1] (already a probability inside the model).
    pub presence_flag: f32,
    /// 39 landmarks: x, y normalized to the picture's width and height, z in the scale of x (ROI width units).
    pub image: [[f64; 3]; MODEL_LANDMARKS],
    /// 33 body landmarks in metres, origin near the hip centre, axes as the camera's (x right, y down, z away).
    pub world_m: [[f64; 3]; BODY_LANDMARKS],
    /// Probability that each body landmark is visible (not occluded).
    pub visibility: [f64; BODY_LANDMARKS],
    /// Probability that each body landmark lies inside the picture.
    pub presence: [f64; BODY_LANDMARKS],
    /// The ROI the network looked at.
    pub roi: Roi,
}

impl PoseLandmarks {
    /// Landmark `i` in pixels.
    pub fn image_px(&self, i: usize, width: u32, height: u32) -> [f64; 2] {
        [
            self.image[i][0] * f64::from(width),
            self.image[i][1] * f64::from(height),
        ]
    }

    /// The ROI that tracking uses for the next frame, from the auxiliary landmarks 33 (centre) and 34 (scale).
    pub fn next_roi(&self, width: u32, height: u32) -> Roi {
        let point = |i: usize| [self.image[i][0], self.image[i][1]];
        Roi::from_alignment_points(
            point(AUX_CENTRE),
            point(AUX_SCALE),
            width,
            height,
            super::crop::LANDMARKS_ROI_SCALE,
        )
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// MediaPipe's RefineLandmarksFromHeatmap: moves each crop-normalized landmark to the confidence-weighted centre
/// of the 9×9 heatmap window around it when the window's best confidence is ≥ 0.5.
pub fn refine_from_heatmap(landmarks: &mut [[f32; 3]; MODEL_LANDMARKS], heatmap: &[f32]) {
    let size = HEATMAP_SIZE as i64;
    if heatmap.len() != HEATMAP_SIZE * HEATMAP_SIZE * MODEL_LANDMARKS {
        return;
    }
    let offset = (HEATMAP_KERNEL - 1) / 2;
    for (i, landmark) in landmarks.iter_mut().enumerate() {
        // C++ int conversion truncates toward zero, as `as` does.
        let centre_col = (landmark[0] * size as f32) as i64;
        let centre_row = (landmark[1] * size as f32) as i64;
        if !(0..size).contains(&centre_col) || !(0..size).contains(&centre_row) {
            continue;
        }
        let (mut sum, mut best, mut weighted_col, mut weighted_row) = (0f32, 0f32, 0f32, 0f32);
        for row in (centre_row - offset).max(0)..(centre_row + offset + 1).min(size) {
            for col in (centre_col - offset).max(0)..(centre_col + offset + 1).min(size) {
                let at = ((row * size + col) as usize) * MODEL_LANDMARKS + i;
                let confidence = sigmoid(heatmap[at]);
                sum += confidence;
                best = best.max(confidence);
                weighted_col += col as f32 * confidence;
                weighted_row += row as f32 * confidence;
            }
        }
        if best >= MIN_CONFIDENCE_TO_REFINE && sum > 0.0 {
            landmark[0] = weighted_col / size as f32 / sum;
            landmark[1] = weighted_row / size as f32 / sum;
        }
    }
}

/// The landmark network with a reused input buffer.
pub struct LandmarkModel {
    session: Session,
    input: ndarray::Array4<f32>,
}

impl LandmarkModel {
    /// Wraps a loaded `pose_landmark_full.onnx` session and allocates its input buffer once.
    pub fn new(session: Session) -> Self {
        Self {
            session,
            input: ndarray::Array4::zeros((1, LANDMARK_INPUT_SIZE, LANDMARK_INPUT_SIZE, 3)),
        }
    }

    /// Runs the network on `roi` of `frame`.
    pub fn run(&mut self, frame: &Frame, roi: &Roi) -> Result<PoseLandmarks, BlazePoseError> {
        let (w, h) = (f64::from(frame.width), f64::from(frame.height));
        let side = roi.width * w;
        let map = TensorToImage::rotated(
            [roi.x_center * w, roi.y_center * h],
            side,
            roi.height * h,
            roi.rotation,
            LANDMARK_INPUT_SIZE,
        );
        let Some(input) = self.input.as_slice_mut() else {
            return Err(BlazePoseError::Internal("landmark input is not contiguous"));
        };
        sample_into(
            frame,
            &map,
            LANDMARK_INPUT_SIZE,
            Border::Replicate,
            1.0 / 255.0,
            0.0,
            input,
        );
        let tensor = ort::value::TensorRef::from_array_view(&self.input)?;
        let outputs = self.session.run(ort::inputs!["input_1" => tensor])?;
        let (_, raw) = outputs["Identity"].try_extract_tensor::<f32>()?;
        let (_, flag) = outputs["Identity_1"].try_extract_tensor::<f32>()?;
        let (_, heatmap) = outputs["Identity_3"].try_extract_tensor::<f32>()?;
        let (_, world) = outputs["Identity_4"].try_extract_tensor::<f32>()?;
        let check = |output: &'static str, found: usize, expected: usize| {
            if found == expected {
                Ok(())
            } else {
                Err(BlazePoseError::OutputShape {
                    model: "pose_landmark_full",
                    output,
                    expected,
                    found,
                })
            }
        };
        check("Identity", raw.len(), MODEL_LANDMARKS * 5)?;
        check("Identity_1", flag.len(), 1)?;
        check("Identity_4", world.len(), MODEL_LANDMARKS * 3)?;
        check(
            "Identity_3",
            heatmap.len(),
            HEATMAP_SIZE * HEATMAP_SIZE * MODEL_LANDMARKS,
        )?;

        let size = LANDMARK_INPUT_SIZE as f32;
        let mut in_crop = [[0f32; 3]; MODEL_LANDMARKS];
        for (landmark, values) in in_crop.iter_mut().zip(raw.chunks_exact(5)) {
            *landmark = [values[0] / size, values[1] / size, values[2] / size];
        }
        refine_from_heatmap(&mut in_crop, heatmap);

        let (sin, cos) = roi.rotation.sin_cos();
        let mut image = [[0f64; 3]; MODEL_LANDMARKS];
        for (out, landmark) in image.iter_mut().zip(&in_crop) {
            let xc = f64::from(landmark[0]) - 0.5;
            let yc = f64::from(landmark[1]) - 0.5;
            *out = [
                (cos * xc - sin * yc) * roi.width + roi.x_center,
                (sin * xc + cos * yc) * roi.height + roi.y_center,
                f64::from(landmark[2]) * roi.width,
            ];
        }
        let mut world_m = [[0f64; 3]; BODY_LANDMARKS];
        let mut visibility = [0f64; BODY_LANDMARKS];
        let mut presence = [0f64; BODY_LANDMARKS];
        for i in 0..BODY_LANDMARKS {
            let (x, y, z) = (
                f64::from(world[3 * i]),
                f64::from(world[3 * i + 1]),
                f64::from(world[3 * i + 2]),
            );
            world_m[i] = [cos * x - sin * y, sin * x + cos * y, z];
            visibility[i] = f64::from(sigmoid(raw[5 * i + 3]));
            presence[i] = f64::from(sigmoid(raw[5 * i + 4]));
        }
        Ok(PoseLandmarks {
            presence_flag: flag[0],
            image,
            world_m,
            visibility,
            presence,
            roi: *roi,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heatmap_refinement_moves_to_the_confident_window_centre() {
        let mut heatmap = vec![-10.0f32; HEATMAP_SIZE * HEATMAP_SIZE * MODEL_LANDMARKS];
        // Landmark 2 has a confident blob at (row 20, col 31) and (row 20, col 33).
        for col in [31usize, 33] {
            heatmap[(20 * HEATMAP_SIZE + col) * MODEL_LANDMARKS + 2] = 10.0;
        }
        let mut landmarks = [[0.5f32, 0.33, 0.0]; MODEL_LANDMARKS];
        landmarks[5] = [1.5, 0.5, 0.0]; // outside the crop: untouched
        refine_from_heatmap(&mut landmarks, &heatmap);
        assert!((landmarks[2][0] - 32.0 / 64.0).abs() < 1e-3);
        assert!((landmarks[2][1] - 20.0 / 64.0).abs() < 1e-3);
        // No confident cell near landmark 0: unchanged.
        assert_eq!(landmarks[0], [0.5, 0.33, 0.0]);
        assert_eq!(landmarks[5], [1.5, 0.5, 0.0]);
    }
}
