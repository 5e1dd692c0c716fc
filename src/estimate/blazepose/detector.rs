//! The BlazePose person detector (pose_detection.onnx): letterboxed 224×224 input, SSD anchors, box and keypoint
//! decoding, weighted non-maximum suppression and letterbox removal (BLAZEPOSE.md §1).

use ort::session::Session;
use std::cmp::Ordering;

use super::BlazePoseError;
use super::crop::{Border, TensorToImage, sample_into};
use crate::estimate::source::Frame;

/// Side of the detector's square input tensor, pixels (the letterboxed frame).
pub const DETECTOR_INPUT_SIZE: usize = 224;
const ANCHOR_COUNT: usize = 2254;
const REGRESSORS_PER_ANCHOR: usize = 12;
/// Stride of each of the SSD layers; equal consecutive strides share one grid.
const LAYER_STRIDES: [usize; 5] = [8, 16, 32, 32, 32];
/// Each layer has the aspect-1 anchor plus the interpolated-scale anchor.
const ANCHORS_PER_LAYER_CELL: usize = 2;
/// WEIGHTED NMS, INTERSECTION_OVER_UNION.
const NMS_IOU_THRESHOLD: f32 = 0.3;
const LOGIT_CLAMP: f32 = 100.0;

/// One person candidate in normalized image coordinates (letterbox removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Sigmoid of the network's logit, 0..1 (after weighted NMS, the best member's).
    pub score: f32,
    /// Face box: x_min, y_min, x_max, y_max.
    pub face_box: [f32; 4],
    /// 0 mid-hip centre, 1 full-body size/rotation point, 2 mid-shoulder centre, 3 upper-body size/rotation point.
    pub keypoints: [[f32; 2]; 4],
}

/// Anchor centres in tensor-normalized coordinates, in the order the model emits its 2254 rows.
pub fn anchors() -> Vec<[f32; 2]> {
    let mut anchors = Vec::with_capacity(ANCHOR_COUNT);
    let mut layer = 0;
    while layer < LAYER_STRIDES.len() {
        let stride = LAYER_STRIDES[layer];
        let mut same = 0;
        while layer + same < LAYER_STRIDES.len() && LAYER_STRIDES[layer + same] == stride {
            same += 1;
        }
        let cells = DETECTOR_INPUT_SIZE.div_ceil(stride);
        for y in 0..cells {
            for x in 0..cells {
                let centre = [
                    (x as f32 + 0.5) / cells as f32,
                    (y as f32 + 0.5) / cells as f32,
                ];
                for _ in 0..same * ANCHORS_PER_LAYER_CELL {
                    anchors.push(centre);
                }
            }
        }
        layer += same;
    }
    anchors
}

/// Top/bottom and left/right letterbox fractions of a `width`×`height` picture in a square tensor.
pub fn letterbox(width: u32, height: u32) -> (f32, f32) {
    let r = height as f32 / width as f32;
    if r < 1.0 {
        ((1.0 - r) / 2.0, 0.0)
    } else {
        (0.0, (1.0 - 1.0 / r) / 2.0)
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x.clamp(-LOGIT_CLAMP, LOGIT_CLAMP)).exp())
}

/// Raw model outputs → candidate detections in tensor-normalized coordinates, before NMS.
pub fn decode(
    regressors: &[f32],
    logits: &[f32],
    anchors: &[[f32; 2]],
    min_score: f32,
) -> Vec<Detection> {
    let size = DETECTOR_INPUT_SIZE as f32;
    let mut out = Vec::new();
    for ((row, &logit), anchor) in regressors
        .chunks_exact(REGRESSORS_PER_ANCHOR)
        .zip(logits)
        .zip(anchors)
    {
        let score = sigmoid(logit);
        if score.partial_cmp(&min_score).is_none_or(Ordering::is_lt) {
            continue;
        }
        let xc = row[0] / size + anchor[0];
        let yc = row[1] / size + anchor[1];
        let w = row[2] / size;
        let h = row[3] / size;
        if !(w >= 0.0 && h >= 0.0 && xc.is_finite() && yc.is_finite()) {
            continue;
        }
        let mut keypoints = [[0.0; 2]; 4];
        for (k, keypoint) in keypoints.iter_mut().enumerate() {
            *keypoint = [
                row[4 + 2 * k] / size + anchor[0],
                row[5 + 2 * k] / size + anchor[1],
            ];
        }
        out.push(Detection {
            score,
            face_box: [xc - w / 2.0, yc - h / 2.0, xc + w / 2.0, yc + h / 2.0],
            keypoints,
        });
    }
    out
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let intersection = ix * iy;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - intersection;
    if union > 0.0 {
        intersection / union
    } else {
        0.0
    }
}

/// MediaPipe's weighted NMS: the best remaining candidate absorbs every candidate overlapping it by IoU > 0.3
/// (itself included); the output takes the score-weighted mean box and keypoints and the best one's score.
pub fn weighted_nms(mut candidates: Vec<Detection>) -> Vec<Detection> {
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = Vec::new();
    while let Some(top) = candidates.first().copied() {
        let mut total = 0.0f32;
        let mut face_box = [0.0f32; 4];
        let mut keypoints = [[0.0f32; 2]; 4];
        let mut remaining = Vec::with_capacity(candidates.len());
        for candidate in candidates {
            if iou(&top.face_box, &candidate.face_box) > NMS_IOU_THRESHOLD {
                total += candidate.score;
                for (sum, value) in face_box.iter_mut().zip(candidate.face_box) {
                    *sum += value * candidate.score;
                }
                for (sum, value) in keypoints.iter_mut().zip(candidate.keypoints) {
                    sum[0] += value[0] * candidate.score;
                    sum[1] += value[1] * candidate.score;
                }
            } else {
                remaining.push(candidate);
            }
        }
        if total > 0.0 {
            face_box.iter_mut().for_each(|v| *v /= total);
            keypoints.iter_mut().for_each(|k| {
                k[0] /= total;
                k[1] /= total;
            });
            out.push(Detection {
                score: top.score,
                face_box,
                keypoints,
            });
        } else {
            // A degenerate (zero-area) top box overlaps nothing, not even itself: keep it as it is.
            out.push(top);
            remaining.retain(|c| c != &top);
        }
        candidates = remaining;
    }
    out
}

/// Maps a detection from the letterboxed tensor back to normalized image coordinates.
pub fn remove_letterbox(detection: &mut Detection, top: f32, left: f32) {
    let sx = 1.0 - 2.0 * left;
    let sy = 1.0 - 2.0 * top;
    let fix_x = |x: f32| (x - left) / sx;
    let fix_y = |y: f32| (y - top) / sy;
    detection.face_box = [
        fix_x(detection.face_box[0]),
        fix_y(detection.face_box[1]),
        fix_x(detection.face_box[2]),
        fix_y(detection.face_box[3]),
    ];
    for keypoint in &mut detection.keypoints {
        *keypoint = [fix_x(keypoint[0]), fix_y(keypoint[1])];
    }
}

/// The detector network with its anchors and a reused input buffer.
pub struct PoseDetector {
    session: Session,
    anchors: Vec<[f32; 2]>,
    input: ndarray::Array4<f32>,
    /// Candidates below this score are dropped (mp.solutions.pose's min_detection_confidence, 0.5).
    pub min_score: f32,
}

impl PoseDetector {
    /// Wraps a loaded `pose_detection.onnx` session; candidates scoring below `min_score` are dropped.
    pub fn new(session: Session, min_score: f32) -> Self {
        Self {
            session,
            anchors: anchors(),
            input: ndarray::Array4::zeros((1, DETECTOR_INPUT_SIZE, DETECTOR_INPUT_SIZE, 3)),
            min_score,
        }
    }

    /// All people found in `frame`, best first, in normalized image coordinates.
    pub fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection>, BlazePoseError> {
        let (w, h) = (f64::from(frame.width), f64::from(frame.height));
        let side = w.max(h);
        let map = TensorToImage::rotated([w / 2.0, h / 2.0], side, side, 0.0, DETECTOR_INPUT_SIZE);
        let Some(input) = self.input.as_slice_mut() else {
            return Err(BlazePoseError::Internal("detector input is not contiguous"));
        };
        sample_into(
            frame,
            &map,
            DETECTOR_INPUT_SIZE,
            Border::Zero,
            2.0 / 255.0,
            -1.0,
            input,
        );
        let tensor = ort::value::TensorRef::from_array_view(&self.input)?;
        let outputs = self.session.run(ort::inputs!["input_1" => tensor])?;
        let (_, regressors) = outputs["Identity"].try_extract_tensor::<f32>()?;
        let (_, logits) = outputs["Identity_1"].try_extract_tensor::<f32>()?;
        if regressors.len() != ANCHOR_COUNT * REGRESSORS_PER_ANCHOR || logits.len() != ANCHOR_COUNT
        {
            return Err(BlazePoseError::OutputShape {
                model: "pose_detection",
                output: "Identity/Identity_1",
                expected: ANCHOR_COUNT * REGRESSORS_PER_ANCHOR,
                found: regressors.len(),
            });
        }
        let mut detections =
            weighted_nms(decode(regressors, logits, &self.anchors, self.min_score));
        let (top, left) = letterbox(frame.width, frame.height);
        for detection in &mut detections {
            remove_letterbox(detection, top, left);
        }
        Ok(detections)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchor_layout_matches_the_model() {
        let anchors = anchors();
        assert_eq!(anchors.len(), ANCHOR_COUNT);
        assert_eq!(anchors[0], [0.5 / 28.0, 0.5 / 28.0]);
        assert_eq!(anchors[1], anchors[0]);
        assert_eq!(anchors[2], [1.5 / 28.0, 0.5 / 28.0]);
        assert_eq!(anchors[1568], [0.5 / 14.0, 0.5 / 14.0]);
        // The stride-32 group: 6 anchors per cell of a 7×7 grid.
        assert_eq!(anchors[1568 + 392 + 5], [0.5 / 7.0, 0.5 / 7.0]);
        assert_eq!(anchors[1568 + 392 + 6], [1.5 / 7.0, 0.5 / 7.0]);
        assert_eq!(anchors[ANCHOR_COUNT - 1], [6.5 / 7.0, 6.5 / 7.0]);
    }

    #[test]
    fn letterbox_of_a_wide_picture_pads_top_and_bottom() {
        let (top, left) = letterbox(1280, 720);
        assert!((top - 0.21875).abs() < 1e-6 && left == 0.0);
        let mut d = Detection {
            score: 1.0,
            face_box: [0.0, 0.21875, 1.0, 0.78125],
            keypoints: [[0.5, 0.5]; 4],
        };
        remove_letterbox(&mut d, top, left);
        assert!((d.face_box[1]).abs() < 1e-6 && (d.face_box[3] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn weighted_nms_merges_overlaps_and_keeps_separate_people() {
        let make = |score: f32, x: f32| Detection {
            score,
            face_box: [x, 0.0, x + 0.1, 0.1],
            keypoints: [[x, 0.5]; 4],
        };
        let merged = weighted_nms(vec![make(0.6, 0.02), make(0.9, 0.0), make(0.8, 0.7)]);
        assert_eq!(merged.len(), 2);
        assert_eq!(merged[0].score, 0.9);
        let expected_x = (0.9 * 0.0 + 0.6 * 0.02) / 1.5;
        assert!((merged[0].face_box[0] - expected_x).abs() < 1e-6);
        assert!((merged[0].keypoints[0][0] - expected_x).abs() < 1e-6);
        assert_eq!(merged[1].face_box[0], 0.7);
    }

    #[test]
    fn decode_applies_anchor_offsets_and_threshold() {
        let anchors = vec![[0.25, 0.75], [0.5, 0.5]];
        let mut regressors = vec![0.0; 24];
        regressors[0] = 22.4; // +0.1 in x
        regressors[2] = 44.8; // width 0.2
        regressors[3] = 44.8;
        regressors[4] = -22.4;
        let decoded = decode(&regressors, &[3.0, -3.0], &anchors, 0.5);
        assert_eq!(decoded.len(), 1);
        assert!((decoded[0].face_box[0] - 0.25).abs() < 1e-6);
        assert!((decoded[0].keypoints[0][0] - 0.15).abs() < 1e-6);
        assert!((decoded[0].score - 0.952_574).abs() < 1e-5);
    }
}
