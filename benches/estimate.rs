//! Pose-estimation throughput on the real 1280×720 video (../shared/data/video/hybrik_taiji.mp4), tracking on,
//! decoding on its own thread (as `esfp estimate` runs): one iteration = the first FRAMES frames, from opening the
//! file to the last SMPL-24 pose. Compares 1 and 2 ONNX Runtime intra-op threads, and decoding alone.
//! Frames per second = FRAMES / (time per iteration). Run: `cargo bench --bench estimate`.

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use esfp::estimate::blazepose::{BlazePose, BlazePoseConfig};
use esfp::estimate::lifting::CameraModel;
use esfp::estimate::source::{Frame, FrameSource, Prefetch, VideoSource};
use esfp::estimate::{BlazePoseModel, Estimator, FrameEstimator};

const VIDEO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/video/hybrik_taiji.mp4"
);
const FRAMES: u64 = 120;

fn run(intra_threads: usize) -> (u64, u64) {
    let source = Prefetch::spawn(|| VideoSource::open(VIDEO, 1), 3).expect("video opens");
    let config = BlazePoseConfig {
        intra_threads,
        ..BlazePoseConfig::default()
    };
    let model = BlazePoseModel::new(
        BlazePose::from_cache(config).expect("models load"),
        CameraModel::default(),
    );
    let mut estimator = FrameEstimator::new(source, model);
    while estimator.stats().frames < FRAMES {
        if estimator
            .next_estimate()
            .expect("estimation runs")
            .is_none()
        {
            break;
        }
    }
    let stats = estimator.stats();
    (stats.frames_with_pose, stats.detector_calls)
}

fn estimate(c: &mut Criterion) {
    if !std::path::Path::new(VIDEO).exists() {
        eprintln!("SKIPPED: {VIDEO} is missing");
        return;
    }
    let mut group = c.benchmark_group("estimate_hybrik_taiji_1280x720");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20))
        .throughput(Throughput::Elements(FRAMES));
    for threads in [1, 2] {
        let (with_pose, detector_calls) = run(threads);
        eprintln!(
            "intra_threads {threads}: {with_pose}/{FRAMES} frames with a pose, detector ran {detector_calls} times"
        );
        group.bench_function(format!("blazepose_tracking_intra{threads}"), |b| {
            b.iter(|| run(threads))
        });
    }
    group.bench_function("decode_only", |b| {
        b.iter(|| {
            let mut source = VideoSource::open(VIDEO, 1).expect("video opens");
            let mut frame = Frame::default();
            let mut n = 0;
            while n < FRAMES && source.next_frame(&mut frame).expect("decodes") {
                n += 1;
            }
            n
        })
    });
    group.finish();
}

// criterion_group! defines an undocumented public function: inside a private module it is not exported.
mod group {
    use super::*;
    criterion_group!(benches, estimate);
}
use group::benches;
criterion_main!(benches);
