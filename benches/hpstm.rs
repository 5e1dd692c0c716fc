//! Per-frame cost of the learned smoother: streaming (one inference of a 31-frame window per pushed frame, batch 1,
//! one ONNX Runtime thread) and offline (64 windows per inference), and the steps after the fusion on their own
//! (the layout correction and fallback, the speed bank).
//! Goal: ≤ 2 ms per frame streaming on one core.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use esfp::filter::{Fusion, LayoutCorrection, ModelFallback};
use esfp::skeleton::{JOINT_COUNT, Pose};
use esfp::smooth::Smoother;
use esfp::smooth::hpstm::{FULL_LOOKAHEAD, Hpstm, HpstmConfig, Step};
use esfp::smooth::savgol::{SavGolConfig, SavitzkyGolay};
use esfp::smooth::speed_bank::SpeedBank;
use nalgebra::{Matrix3, Vector3};

/// A standing figure swaying slowly: realistic enough that the canonicalisation and IK see a body.
fn frames(count: usize) -> Vec<Pose> {
    (0..count)
        .map(|t| {
            let sway = (t as f64 * 0.1).sin() * 0.05;
            std::array::from_fn(|j| {
                let j = j as f64;
                Vector3::new(
                    sway + 0.01 * j,
                    0.03 * (j - JOINT_COUNT as f64 / 2.0),
                    1.0 + 0.02 * j,
                )
            })
        })
        .collect()
}

fn smoother(lookahead_frames: usize, batch_windows: usize) -> Hpstm {
    Hpstm::new(HpstmConfig {
        lookahead_frames,
        fusion: Fusion::Precision,
        batch_windows,
        threads: 1,
        ..HpstmConfig::default()
    })
    .expect("assets/models/hpstm-bodies.onnx loads")
}

fn bench(c: &mut Criterion) {
    let input = frames(256);
    let mut group = c.benchmark_group("hpstm");
    group.throughput(Throughput::Elements(1));
    for (label, lookahead) in [("stream_full", FULL_LOOKAHEAD), ("stream_k2", 2)] {
        let mut model = smoother(lookahead, 1);
        let mut out = Vec::with_capacity(64);
        let mut t = 0usize;
        group.bench_function(label, |b| {
            b.iter(|| {
                out.clear();
                model.push(&input[t % input.len()], &mut out);
                t += 1;
            })
        });
    }
    group.finish();

    let mut offline = c.benchmark_group("hpstm_offline");
    offline.throughput(Throughput::Elements(input.len() as u64));
    offline.sample_size(10);
    let mut model = smoother(FULL_LOOKAHEAD, 64);
    offline.bench_function("clip_256_frames_batch64", |b| {
        b.iter(|| esfp::smooth::smooth_clip(&mut model, &input).len())
    });
    offline.finish();

    // The steps after the fusion on their own (the card's settings), per frame: a Savitzky–Golay push for the
    // fallback's reference, the layout correction and the fallback's blend.
    let mut steps = c.benchmark_group("hpstm_steps");
    steps.throughput(Throughput::Elements(1));
    let card_model = smoother(FULL_LOOKAHEAD, 1);
    let (Step::On(layout), Step::On(fallback)) = (
        card_model.config().layout_correction,
        card_model.config().fallback,
    ) else {
        panic!("the default model's card switches both steps on");
    };
    let mut layout = LayoutCorrection::new(layout);
    let mut fallback = ModelFallback::new(fallback);
    let mut reference = SavitzkyGolay::new(SavGolConfig::default());
    let covariance = [Matrix3::identity() * 1e-3; JOINT_COUNT];
    let mut classical = Vec::with_capacity(4);
    let mut t = 0usize;
    steps.bench_function("layout_and_fallback", |b| {
        b.iter(|| {
            let pose = &input[t % input.len()];
            let smoothed = &input[(t + 1) % input.len()];
            classical.clear();
            reference.push(pose, &mut classical);
            let corrected = layout.correct(smoothed, pose);
            t += 1;
            fallback.blend(&corrected, &covariance, pose)
        })
    });
    // The filter bank's estimate of one frame (its speeds and its filter), as the card's bank runs it.
    let Step::On(bank) = &card_model.config().speed_bank else {
        panic!("the default model's card switches the speed bank on");
    };
    let bank = SpeedBank::load(&bank.path).expect("the card's bank loads");
    let mut frame = 0i64;
    steps.bench_function("speed_bank", |b| {
        b.iter(|| {
            frame += 1;
            bank.estimate(frame, |g| input[g.rem_euclid(input.len() as i64) as usize])
        })
    });
    steps.finish();
}

// criterion_group! defines an undocumented public function: inside a private module it is not exported.
mod group {
    use super::*;
    criterion_group!(benches, bench);
}
use group::benches;
criterion_main!(benches);
