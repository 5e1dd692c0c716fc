//! Filtering that acts: with `hpstm-bodies` and its calibrated covariance (assets/models/hpstm-bodies.json), the
//! retargeter's default slow/hold thresholds slow or hold the arm while the right arm's estimate is bad — a second
//! in which the arm is hidden and the estimator guesses it — and never on a clean stream, neither noise-free nor
//! with the estimator's ordinary noise (the `blazepose` profile).
//!
//! The motion is the built-in demo (SMPL skeleton, right arm reaching, waving, raising), so no data files are needed.

use esfp::arm::Kinematics;
use esfp::arm::kinematics::EndEffector;
use esfp::motion::procedural::demo_clip;
use esfp::noise::Profile;
use esfp::retarget::{ArmObservation, RetargetConfig, RetargetStats, Retargeter};
use esfp::skeleton::{Pose, joint};
use esfp::smooth::hpstm::{Hpstm, HpstmConfig};
use esfp::smooth::smooth_clip;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// The model whose calibrated covariance the retargeter's thresholds were derived from (its card beside it).
const MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/models/hpstm-bodies.onnx"
);

/// The occluded second: frames [START, START + 30) at 30 fps.
const START: usize = 100;
const FRAMES: usize = 30;

/// What an estimator reports for an arm it cannot see: a guess that jumps from frame to frame by 10-20 cm, more at
/// the hand than at the shoulder.
fn occlude_right_arm(frames: &mut [Pose], seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed);
    let arm = [
        joint::RIGHT_SHOULDER,
        joint::RIGHT_ELBOW,
        joint::RIGHT_WRIST,
        joint::RIGHT_HAND,
    ];
    for pose in frames.iter_mut().skip(START).take(FRAMES) {
        for (depth, &j) in arm.iter().enumerate() {
            let reach = 0.05 * (depth as f64 + 1.0);
            let mut draw = || rng.random_range(-1.0..=1.0) * reach;
            pose[j] += Vector3::new(draw(), draw(), draw());
        }
    }
}

/// The retargeter's uncertainty measure: the largest covariance trace over the right shoulder, elbow, wrist, hand.
fn arm_trace(frame: &esfp::smooth::SmoothedFrame) -> f64 {
    let arm = [
        joint::RIGHT_SHOULDER,
        joint::RIGHT_ELBOW,
        joint::RIGHT_WRIST,
        joint::RIGHT_HAND,
    ];
    frame.covariance.as_ref().map_or(0.0, |c| {
        arm.iter().map(|&j| c[j].trace()).fold(0.0, f64::max)
    })
}

/// The retargeter's counts over a stream smoothed by the committed model, one tick per frame, and the frames that
/// slowed or held the arm.
fn follow(frames: &[Pose]) -> (RetargetStats, Vec<usize>) {
    let mut smoother = Hpstm::new(HpstmConfig {
        model: MODEL.into(),
        ..HpstmConfig::default()
    })
    .expect("the committed model loads (assets/models/hpstm-bodies.onnx)");
    let smoothed = smooth_clip(&mut smoother, frames);
    let traces: Vec<f64> = smoothed.iter().map(arm_trace).collect();
    let inside = traces[START..START + FRAMES]
        .iter()
        .copied()
        .fold(0.0, f64::max);
    let outside = traces[..START]
        .iter()
        .chain(&traces[START + FRAMES..])
        .copied()
        .fold(0.0, f64::max);
    let mut sorted_inside = traces[START..START + FRAMES].to_vec();
    sorted_inside.sort_by(f64::total_cmp);
    eprintln!(
        "right-arm trace: max {outside:.2e} m² outside frames {START}..{}, inside max {inside:.2e}, median {:.2e}",
        START + FRAMES,
        sorted_inside[FRAMES / 2]
    );
    let config = RetargetConfig {
        command_rate_hz: 30.0,
        ..RetargetConfig::default()
    };
    let mut retargeter = Retargeter::new(config, Kinematics::new(EndEffector::Normal))
        .expect("the default retarget configuration is valid");
    let mut affected = Vec::new();
    for (t, frame) in smoothed.iter().enumerate() {
        let before = retargeter.stats();
        retargeter.tick(Some(ArmObservation {
            joints_in_human: &frame.pose,
            covariance_in_human_m2: frame.covariance.as_deref(),
        }));
        let after = retargeter.stats();
        if after.slowed + after.held_uncertain > before.slowed + before.held_uncertain {
            affected.push(t);
        }
    }
    (retargeter.stats(), affected)
}

#[test]
fn an_occluded_right_arm_slows_or_holds_the_arm_and_clean_streams_never_do() {
    let clip = demo_clip();
    assert!(clip.frames.len() > START + FRAMES + 40);
    let noisy = Profile::Blazepose.corrupt(&clip.frames, 11);
    let clean: Vec<(&str, (RetargetStats, Vec<usize>))> =
        [("noise-free", &clip.frames), ("blazepose noise", &noisy)]
            .into_iter()
            .map(|(name, stream)| (name, follow(stream)))
            .collect();
    let mut occluded = noisy.clone();
    occlude_right_arm(&mut occluded, 5);
    let (stats, affected) = follow(&occluded);
    eprintln!(
        "occluded second: {} ticks slowed, {} held, at frames {affected:?}",
        stats.slowed, stats.held_uncertain
    );
    for (name, (stats, affected)) in &clean {
        assert_eq!(
            stats.slowed + stats.held_uncertain,
            0,
            "the {name} stream slowed or held the arm at frames {affected:?}"
        );
    }
    assert!(
        affected.len() >= FRAMES / 2,
        "only {} of the {FRAMES} occluded frames slowed or held the arm: {affected:?}",
        affected.len()
    );
    // The smoother sees a frame from 30 frames before to 30 after it: nothing outside that reach is affected.
    assert!(
        affected
            .iter()
            .all(|&t| t + 30 >= START && t < START + FRAMES + 30),
        "frames outside the occlusion's reach slowed: {affected:?}"
    );
}
