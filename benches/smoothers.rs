//! Per-frame cost of every registered smoother on 300 frames of synthetic noisy motion.

use criterion::{Criterion, criterion_group, criterion_main};
use esfp::noise::{Profile, corrupt};
use esfp::skeleton::{JOINT_COUNT, Pose};
use esfp::smooth::{METHODS, by_name, smooth_clip};
use nalgebra::Vector3;

fn motion(frames: usize) -> Vec<Pose> {
    (0..frames)
        .map(|t| {
            let phase = t as f64 / 30.0;
            std::array::from_fn(|j| {
                let a = j as f64 / JOINT_COUNT as f64;
                Vector3::new(
                    (phase + a).sin() * 0.3,
                    (phase * 1.3 + a).cos() * 0.2,
                    1.0 + a,
                )
            })
        })
        .collect()
}

fn smoothers(c: &mut Criterion) {
    let noisy = corrupt(&motion(300), &Profile::Complex.params(), 1);
    for name in METHODS {
        let Ok(mut smoother) = by_name(name, 1) else {
            continue;
        };
        c.bench_function(&format!("{name} 300 frames"), |b| {
            b.iter(|| smooth_clip(smoother.as_mut(), &noisy))
        });
    }
}

// criterion_group! defines an undocumented public function: inside a private module it is not exported.
mod group {
    use super::*;
    criterion_group!(benches, smoothers);
}
use group::benches;
criterion_main!(benches);
