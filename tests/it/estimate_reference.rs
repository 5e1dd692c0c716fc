//! Our BlazePose pipeline against MediaPipe 0.10.14's own outputs on the same decoded pixels
//! (tests/fixtures/mediapipe_reference.json, made by scripts/mediapipe_reference.py).
//!
//! Done-when of issue #5: a pose in ≥ 95 % of the frames where MediaPipe finds one, and a mean world-landmark
//! difference ≤ 10 mm over the 12 landmarks that map directly to SMPL joints.

use esfp::estimate::blazepose::{BlazePose, BlazePoseConfig, PoseLandmarks};
use esfp::estimate::smpl::DIRECT;
use esfp::estimate::source::{Frame, FrameSource, VideoSource, load_image_into};
use serde_json::Value;

const VIDEO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/video/hybrik_taiji.mp4"
);
const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/mediapipe_reference.json"
);

fn fixture() -> Value {
    serde_json::from_str(&std::fs::read_to_string(FIXTURE).unwrap()).unwrap()
}

fn fnv1a64(data: &[u8]) -> String {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &b in data {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3);
    }
    format!("{h:016x}")
}

/// Mean distance (mm) between our and MediaPipe's world landmarks over the directly mapped ones.
fn world_difference_mm(ours: &PoseLandmarks, reference: &Value) -> f64 {
    let world = &reference["world_m"];
    let mut sum = 0.0;
    for (_, landmark) in DIRECT {
        let r = &world[landmark];
        let d: f64 = (0..3)
            .map(|k| (ours.world_m[landmark][k] - r[k].as_f64().unwrap()).powi(2))
            .sum();
        sum += d.sqrt();
    }
    1000.0 * sum / DIRECT.len() as f64
}

#[test]
fn video_matches_mediapipe() {
    if !std::path::Path::new(VIDEO).exists() {
        crate::util::skip(&format!("{VIDEO} is missing"));
        return;
    }
    let fixture = fixture();
    let reference = fixture["video"]["frames"].as_array().unwrap();
    let mut source = VideoSource::open(VIDEO, 0).unwrap();
    let mut pipeline = BlazePose::from_cache(BlazePoseConfig::default()).unwrap();
    let mut frame = Frame::default();
    let (mut reference_poses, mut both, mut ours_only) = (0usize, 0usize, 0usize);
    let mut differences = Vec::new();
    let mut index = 0usize;
    while source.next_frame(&mut frame).unwrap() {
        // mp.solutions feeds frames 33.333 ms apart whatever the video's rate, and the ROI tracker's One-Euro
        // filter depends on that clock; run ours on the same clock for a like-for-like comparison. (On the
        // video's own 23.98 fps clock the mean difference is 7.0 mm.)
        frame.time_s = index as f64 / 30.0;
        if index == 0 {
            assert_eq!(
                fnv1a64(&frame.rgb),
                fixture["video"]["frame0_rgb_fnv1a64"].as_str().unwrap(),
                "Rust and the reference script must decode the same pixels"
            );
        }
        if let Some(rate) = std::env::var("ESFP_DEBUG_RATE")
            .ok()
            .and_then(|r| r.parse::<f64>().ok())
        {
            frame.time_s = index as f64 / rate;
        }
        let ours = pipeline.process(&frame).unwrap();
        let theirs = &reference[index];
        match (&ours, theirs.is_null()) {
            (Some(ours), false) => {
                both += 1;
                reference_poses += 1;
                differences.push(world_difference_mm(ours, theirs));
                if std::env::var_os("ESFP_DEBUG_REFERENCE").is_some() {
                    let img = &theirs["image"];
                    let dx = ours.image[0][0] - img[0][0].as_f64().unwrap();
                    let dy = ours.image[0][1] - img[0][1].as_f64().unwrap();
                    eprintln!(
                        "frame {index}: {:.2} mm, nose image d=({:.5},{:.5}) roi {:?}",
                        differences.last().unwrap(),
                        dx,
                        dy,
                        ours.roi
                    );
                }
            }
            (None, false) => reference_poses += 1,
            (Some(_), true) => ours_only += 1,
            (None, true) => {}
        }
        index += 1;
    }
    assert_eq!(index, reference.len(), "frame count");
    let detected = both as f64 / reference_poses.max(1) as f64;
    let mean = differences.iter().sum::<f64>() / differences.len().max(1) as f64;
    let worst = differences.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "reference: {reference_poses} poses, ours in {both} of them (+{ours_only} extra), detected {:.1} %, \
         world difference mean {mean:.2} mm, worst frame {worst:.2} mm, detector calls {}",
        100.0 * detected,
        pipeline.detector_calls()
    );
    assert!(
        detected >= 0.95,
        "detected in {:.1} % of MediaPipe's frames",
        100.0 * detected
    );
    assert!(mean <= 10.0, "mean world-landmark difference {mean:.2} mm");
}

#[test]
fn photos_match_mediapipe() {
    let fixture = fixture();
    let mut pipeline = BlazePose::from_cache(BlazePoseConfig {
        tracking: false,
        ..BlazePoseConfig::default()
    })
    .unwrap();
    for photo in fixture["photos"].as_array().unwrap() {
        let name = photo["file"].as_str().unwrap();
        let path = esfp::native::cached_file("a test photo", format!("images/{name}")).unwrap();
        let mut frame = Frame::default();
        load_image_into(&path, &mut frame).unwrap();
        let ours = pipeline.process(&frame).unwrap();
        let theirs = &photo["pose"];
        assert_eq!(
            ours.is_some(),
            !theirs.is_null(),
            "{name}: pose found by one side only"
        );
        if let Some(ours) = ours {
            let mean = world_difference_mm(&ours, theirs);
            eprintln!("{name}: world difference {mean:.2} mm");
            // A PNG gives both sides the same pixels; a JPEG does not (PIL's libjpeg-turbo and the `image` crate's
            // decoder differ by a grey level here and there, and the detector's ROI amplifies that).
            let bound = if name.ends_with(".png") { 1.0 } else { 25.0 };
            assert!(
                mean <= bound,
                "{name}: mean world-landmark difference {mean:.2} mm (bound {bound})"
            );
        }
    }
}

/// The per-frame pipeline (crop, network, refinement, projection, world rotation) on the very ROI MediaPipe used,
/// and the tracking step (auxiliary landmarks → One-Euro → next ROI) against the ROI MediaPipe used next.
#[test]
fn per_frame_pipeline_and_tracking_step_match_mediapipe_given_its_roi() {
    use esfp::estimate::blazepose::aux_filter::AuxFilter;
    use esfp::estimate::blazepose::crop::{LANDMARKS_ROI_SCALE, Roi};
    use esfp::estimate::blazepose::landmarks::{AUX_CENTRE, AUX_SCALE};
    use esfp::estimate::blazepose::{LandmarkModel, open_session};
    if !std::path::Path::new(VIDEO).exists() {
        crate::util::skip(&format!("{VIDEO} is missing"));
        return;
    }
    let fixture = fixture();
    let reference = fixture["video"]["frames"].as_array().unwrap();
    let roi_of = |v: &Value| {
        let f = |k: usize| v[k].as_f64().unwrap();
        Roi {
            x_center: f(0),
            y_center: f(1),
            width: f(2),
            height: f(3),
            rotation: f(4),
        }
    };
    let model = esfp::native::model_file("pose_landmark_full.onnx").unwrap();
    let mut landmarks = LandmarkModel::new(open_session(&model, 1).unwrap());
    let mut filter = AuxFilter::<2>::default();
    let mut source = VideoSource::open(VIDEO, 0).unwrap();
    let mut frame = Frame::default();
    let (mut world_sum, mut roi_sum, mut compared) = (0.0, 0.0, 0usize);
    let mut predicted: Option<Roi> = None;
    let mut index = 0;
    while source.next_frame(&mut frame).unwrap() {
        let theirs = &reference[index];
        index += 1;
        let Some(roi) = theirs.get("roi").filter(|r| !r.is_null()) else {
            predicted = None;
            continue;
        };
        let roi = roi_of(roi);
        if let Some(p) = predicted {
            let error_px = ((p.x_center - roi.x_center) * f64::from(frame.width)).abs()
                + ((p.y_center - roi.y_center) * f64::from(frame.height)).abs()
                + ((p.width - roi.width) * f64::from(frame.width)).abs();
            roi_sum += error_px;
        }
        let ours = landmarks.run(&frame, &roi).unwrap();
        world_sum += world_difference_mm(&ours, theirs);
        compared += 1;
        let aux = [ours.image[AUX_CENTRE], ours.image[AUX_SCALE]];
        let [c, s] = filter.apply(aux, (index - 1) as f64 / 30.0, frame.width, frame.height);
        predicted = Some(Roi::from_alignment_points(
            [c[0], c[1]],
            [s[0], s[1]],
            frame.width,
            frame.height,
            LANDMARKS_ROI_SCALE,
        ));
    }
    let world = world_sum / compared as f64;
    let roi_error = roi_sum / (compared - 1) as f64;
    eprintln!(
        "given MediaPipe's ROI: world difference {world:.3} mm (fixture rounds to 0.1 mm); next-ROI error {roi_error:.3} px"
    );
    assert!(compared > 400);
    assert!(
        world < 0.5,
        "world difference {world} mm on MediaPipe's own ROIs"
    );
    assert!(
        roi_error < 0.5,
        "tracking step: next ROI off by {roi_error} px on average"
    );
}
