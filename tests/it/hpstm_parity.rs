//! The Rust smoother reproduces the PyTorch model it was exported from: raw window outputs and the fused output of
//! the whole smoother (precision and uniform fusion, full look-ahead and k = 2) agree within 1e-4 m with the
//! fixture that training/make_fixtures.py wrote from the checkpoint behind assets/models/hpstm.onnx.

use esfp::filter::Fusion;
use esfp::skeleton::{JOINT_COUNT, Pose};
use esfp::smooth::hpstm::{FULL_LOOKAHEAD, Hpstm, HpstmConfig, WINDOW};
use esfp::smooth::{Smoother, smooth_clip};
use nalgebra::Vector3;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/hpstm_parity.json"
);

fn fixture() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(FIXTURE).unwrap()).unwrap()
}

fn poses(value: &serde_json::Value) -> Vec<Pose> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|frame| {
            let rows = frame.as_array().unwrap();
            std::array::from_fn(|j| {
                let r = rows[j].as_array().unwrap();
                Vector3::new(
                    r[0].as_f64().unwrap(),
                    r[1].as_f64().unwrap(),
                    r[2].as_f64().unwrap(),
                )
            })
        })
        .collect()
}

/// The model the fixture of [`fixture`] was written from: the first one, trained on the clips' own skeletons (the
/// default file is hpstm-bodies.onnx, checked against its own fixture below).
const FIRST_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/hpstm.onnx");

/// The smoother as the reference fusion computes it: fused poses as fusion gives them (no skeleton re-imposed).
fn smoother(lookahead_frames: usize, fusion: Fusion, batch_windows: usize) -> Hpstm {
    Hpstm::new(HpstmConfig {
        model: FIRST_MODEL.into(),
        lookahead_frames,
        fusion,
        batch_windows,
        constant_bones: false,
        // The fixture holds the network's own covariances; the card's calibration factor is checked elsewhere.
        covariance_scale: Some(1.0),
        residual_weight: Some(0.0),
        ..HpstmConfig::default()
    })
    .expect("the committed model loads (assets/models/hpstm.onnx)")
}

fn max_difference(a: &[Pose], b: &[Pose]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| (u - v).amax()))
        .fold(0.0, f64::max)
}

#[test]
fn raw_window_outputs_match_pytorch() {
    check_raw_windows(&fixture(), smoother(FULL_LOOKAHEAD, Fusion::Precision, 1));
}

/// The second committed model (trained on drawn bodies) against its own fixture, written by make_fixtures.py from
/// the checkpoint behind assets/models/hpstm-bodies.onnx.
#[test]
fn the_bodies_models_raw_window_outputs_match_pytorch() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/hpstm_bodies_parity.json"
    );
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let model = Hpstm::new(HpstmConfig {
        model: concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/models/hpstm-bodies.onnx"
        )
        .into(),
        constant_bones: false,
        covariance_scale: Some(1.0),
        residual_weight: Some(0.0),
        ..HpstmConfig::default()
    })
    .expect("assets/models/hpstm-bodies.onnx loads");
    check_raw_windows(&fixture, model);
}

fn check_raw_windows(fixture: &serde_json::Value, mut model: Hpstm) {
    let tolerance = fixture["tolerance_m"].as_f64().unwrap();
    let noisy = poses(&fixture["noisy_m"]);
    let ends: Vec<usize> = fixture["raw_windows"]["ends"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_u64().unwrap() as usize)
        .collect();
    // Windows as the streaming smoother builds them: frame 0 repeated before the stream.
    let windows: Vec<Vec<Pose>> = ends
        .iter()
        .map(|&end| {
            (0..WINDOW)
                .map(|i| noisy[(end + i).saturating_sub(WINDOW - 1).min(noisy.len() - 1)])
                .collect()
        })
        .collect();
    let views: Vec<&[Pose]> = windows.iter().map(Vec::as_slice).collect();
    let predictions = model.predict_windows(&views).unwrap();
    let expected_joints = fixture["raw_windows"]["joints_m"].as_array().unwrap();
    let expected_covariance = fixture["raw_windows"]["covariance_m2"].as_array().unwrap();
    for (w, prediction) in predictions.iter().enumerate() {
        let joints = poses(&expected_joints[w]);
        let difference = max_difference(&prediction.joints, &joints);
        assert!(
            difference < tolerance,
            "window {w}: joints differ by {difference} m"
        );
        for (position, frame) in expected_covariance[w]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
        {
            for joint in 0..JOINT_COUNT {
                let expected = &frame[joint];
                let actual = prediction.covariances[position][joint];
                for r in 0..3 {
                    for c in 0..3 {
                        let e = expected[r][c].as_f64().unwrap();
                        // Covariances are ~1e-4 m²: compare relative to the joint's variance scale.
                        let scale = actual.diagonal().max();
                        assert!(
                            (actual[(r, c)] - e).abs() <= 1e-3 * scale + 1e-12,
                            "window {w} position {position} joint {joint} [{r},{c}]: {} vs {e}",
                            actual[(r, c)]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn fused_stream_matches_the_reference_fusion_at_any_batch_size() {
    let fixture = fixture();
    let tolerance = fixture["tolerance_m"].as_f64().unwrap();
    let noisy = poses(&fixture["noisy_m"]);
    for (name, lookahead, fusion) in [
        ("hpstm", FULL_LOOKAHEAD, Fusion::Precision),
        ("hpstm-uniform", FULL_LOOKAHEAD, Fusion::Uniform),
        ("hpstm-k2", 2, Fusion::Precision),
        ("hpstm-k2-uniform", 2, Fusion::Uniform),
    ] {
        let expected = poses(&fixture["fused"][name]);
        for batch in [1, 7] {
            let mut model = smoother(lookahead, fusion, batch);
            assert_eq!(model.method_name(), name);
            assert!(model.name().starts_with(&format!("{name} (")));
            let out = smooth_clip(&mut model, &noisy);
            assert!(out.iter().enumerate().all(|(k, f)| f.index == k as u64));
            assert!(out.iter().all(|f| f.covariance.is_some()));
            let fused: Vec<Pose> = out.into_iter().map(|f| f.pose).collect();
            let difference = max_difference(&fused, &expected);
            assert!(
                difference < tolerance,
                "{name} batch {batch}: {difference} m from the reference"
            );
        }
    }
}

/// Per-bone standard deviation of the length over the clip, mean over bones (m).
fn bone_spread(poses: &[Pose]) -> f64 {
    let lengths: Vec<_> = poses.iter().map(esfp::skeleton::bone_lengths).collect();
    let n = lengths.len() as f64;
    let mut total = 0.0;
    for bone in 0..esfp::skeleton::BONE_COUNT {
        let mean = lengths.iter().map(|l| l[bone]).sum::<f64>() / n;
        let variance = lengths
            .iter()
            .map(|l| (l[bone] - mean).powi(2))
            .sum::<f64>()
            / n;
        total += variance.sqrt();
    }
    total / esfp::skeleton::BONE_COUNT as f64
}

#[test]
fn constant_bones_keep_one_skeleton_and_stay_near_the_fused_pose() {
    let noisy = poses(&fixture()["noisy_m"]);
    for lookahead in [2, FULL_LOOKAHEAD] {
        let free: Vec<Pose> = smooth_clip(&mut smoother(lookahead, Fusion::Precision, 1), &noisy)
            .into_iter()
            .map(|f| f.pose)
            .collect();
        let mut constrained = Hpstm::new(HpstmConfig {
            model: FIRST_MODEL.into(),
            lookahead_frames: lookahead,
            constant_bones: true,
            covariance_scale: Some(1.0),
            residual_weight: Some(0.0),
            ..HpstmConfig::default()
        })
        .unwrap();
        let fixed: Vec<Pose> = smooth_clip(&mut constrained, &noisy)
            .into_iter()
            .map(|f| f.pose)
            .collect();
        let (spread_free, spread_fixed) = (bone_spread(&free), bone_spread(&fixed));
        assert!(
            spread_fixed < 0.5 * spread_free,
            "k {lookahead}: bone spread {spread_fixed} m with the prior, {spread_free} m without"
        );
        let displacements: Vec<f64> = free
            .iter()
            .zip(&fixed)
            .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| (u - v).norm()))
            .collect();
        let mean = displacements.iter().sum::<f64>() / displacements.len() as f64;
        assert!(
            mean < 0.01,
            "k {lookahead}: the skeleton moved joints by {mean} m on average"
        );
    }
}

#[test]
fn streaming_emits_each_frame_after_exactly_its_lookahead() {
    let noisy = poses(&fixture()["noisy_m"]);
    for lookahead in [0, 2, FULL_LOOKAHEAD] {
        let mut model = smoother(lookahead, Fusion::Precision, 1);
        let mut out = Vec::new();
        for (t, pose) in noisy.iter().enumerate() {
            model.push(pose, &mut out);
            // Frame t − k is out as soon as frame t is in, not later and not earlier.
            let expected = (t + 1).saturating_sub(lookahead);
            assert_eq!(out.len(), expected, "k {lookahead} after frame {t}");
        }
        model.flush(&mut out);
        assert_eq!(out.len(), noisy.len());
        // A reset stream gives the same output again.
        let again = smooth_clip(&mut model, &noisy);
        let first: Vec<Pose> = out.into_iter().map(|f| f.pose).collect();
        let second: Vec<Pose> = again.into_iter().map(|f| f.pose).collect();
        assert_eq!(max_difference(&first, &second), 0.0);
    }
}

/// The input median: one frame more look-ahead, every frame out once and in order, and a one-frame glitch of the
/// input (a joint 40 cm off) gone before the model sees it.
#[test]
fn the_input_median_removes_a_one_frame_glitch_for_one_frame_of_look_ahead() {
    let clean = poses(&fixture()["noisy_m"]);
    let with_median = |lookahead_frames| {
        Hpstm::new(HpstmConfig {
            input_median: Some(true),
            ..smoother(lookahead_frames, Fusion::Precision, 1)
                .config()
                .clone()
        })
        .expect("the committed model loads")
    };
    for lookahead in [2, FULL_LOOKAHEAD] {
        let mut model = with_median(lookahead);
        assert_eq!(model.lookahead_frames(), lookahead + 1);
        let mut out = Vec::new();
        for (t, pose) in clean.iter().enumerate() {
            model.push(pose, &mut out);
            assert_eq!(
                out.len(),
                (t + 1).saturating_sub(lookahead + 1),
                "k {lookahead} after frame {t}"
            );
        }
        model.flush(&mut out);
        assert!(out.iter().enumerate().all(|(i, f)| f.index == i as u64));
        assert_eq!(out.len(), clean.len());
    }
    // A person standing still: with a glitch at frame 20 the median gives exactly the same input again.
    let still = vec![clean[0]; 60];
    let mut glitched = still.clone();
    glitched[20][esfp::skeleton::joint::RIGHT_WRIST].x += 0.4;
    // How far the glitch moves the output of `model`.
    let glitch_effect = |model: &mut Hpstm| {
        let mut poses = |frames: &[Pose]| -> Vec<Pose> {
            smooth_clip(model, frames)
                .into_iter()
                .map(|f| f.pose)
                .collect()
        };
        let (a, b) = (poses(&still), poses(&glitched));
        max_difference(&a, &b)
    };
    assert!(
        glitch_effect(&mut with_median(FULL_LOOKAHEAD)) < 1e-9,
        "the glitch reached the output"
    );
    // Without the median the same glitch moves the output.
    assert!(glitch_effect(&mut smoother(FULL_LOOKAHEAD, Fusion::Precision, 1)) > 1e-3);
}

#[test]
fn registry_names_and_errors() {
    assert!(esfp::smooth::by_name("hpstm-k2-uniform", 0).is_ok());
    assert!(esfp::smooth::by_name("hpstm-k31", 0).is_err());
    let missing = Hpstm::new(HpstmConfig {
        model: "/nonexistent/hpstm.onnx".into(),
        ..HpstmConfig::default()
    });
    let message = missing.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("/nonexistent/hpstm.onnx"), "{message}");
}

#[test]
fn the_residual_term_of_the_covariance_is_the_same_at_any_batch_size() {
    use esfp::skeleton::joint::{RIGHT_ELBOW, RIGHT_HAND, RIGHT_WRIST};
    // 160 continuous frames: the fixture played forward and back, twice.
    let fixture = poses(&fixture()["noisy_m"]);
    let there_and_back: Vec<Pose> = fixture
        .iter()
        .chain(fixture.iter().rev())
        .copied()
        .collect();
    let mut stream: Vec<Pose> = there_and_back
        .iter()
        .chain(&there_and_back)
        .copied()
        .collect();
    // A right arm the estimator guesses for a second: it jumps by 30 cm from frame to frame, so the raw input strays
    // far beyond ordinary noise from the smoothed pose and the card's residual term must raise the covariance.
    for (k, pose) in stream.iter_mut().enumerate().skip(70).take(30) {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        for joint in [RIGHT_ELBOW, RIGHT_WRIST, RIGHT_HAND] {
            pose[joint].x += sign * 0.3;
        }
    }
    let run = |batch_windows| {
        let mut model = Hpstm::new(HpstmConfig {
            batch_windows,
            ..HpstmConfig::default()
        })
        .expect("the committed default model loads");
        let weight = model.config().residual_weight.unwrap_or(0.0);
        assert!(weight > 0.0, "the default card has a residual term");
        smooth_clip(&mut model, &stream)
    };
    let streaming = run(1);
    let batched = run(32);
    assert_eq!(streaming.len(), stream.len());
    assert_eq!(batched.len(), stream.len());
    let trace = |frame: &esfp::SmoothedFrame, joint: usize| {
        frame
            .covariance
            .as_ref()
            .map_or(f64::NAN, |c| c[joint].trace())
    };
    let glitch = trace(&streaming[90], RIGHT_WRIST);
    let quiet = trace(&streaming[20], RIGHT_WRIST);
    assert!(
        glitch > 10.0 * quiet,
        "guessed arm {glitch} m² vs quiet {quiet} m²"
    );
    for (k, (a, b)) in streaming.iter().zip(&batched).enumerate() {
        for joint in 0..JOINT_COUNT {
            let (ta, tb) = (trace(a, joint), trace(b, joint));
            assert!(
                (ta - tb).abs() <= 1e-4 * ta.abs() + 1e-9,
                "frame {k} joint {joint}: streaming {ta} m², batched {tb} m²"
            );
        }
    }
}
