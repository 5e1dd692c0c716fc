//! Cost of recording on the run loop: the same offline run (4 s of a moving right arm, 60 Hz, MuJoCo twin on the
//! simulated clock) without and with `--record`. Only the loop is timed: building the twin and closing the
//! recording happen outside the measurement, so the ratio is the throughput the live loop loses.
//!
//! `cargo bench --bench record`; the ratio is `run_with_recording / run_without_recording` of one invocation.

use std::hint::black_box;
use std::sync::atomic::AtomicBool;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use esfp::arm::link::Sink;
use esfp::arm::session::{Clock, Session};
use esfp::pipeline::{HumanFrame, Motion, RunConfig, TickReport, run_motion_observed, twin_sink};
use esfp::record::{Recorder, RecorderSettings};
use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::Vector3;

fn motion() -> Motion {
    let fps = 30.0;
    let frames = (0..120)
        .map(|i| {
            let t = i as f64 / fps;
            let mut body = [Vector3::zeros(); JOINT_COUNT];
            for (j, p) in body.iter_mut().enumerate() {
                *p = Vector3::new(0.0, 0.0, 0.05 * j as f64);
            }
            body[joint::RIGHT_SHOULDER] = Vector3::new(0.0, -0.2, 1.4);
            body[joint::RIGHT_ELBOW] = Vector3::new(0.22, -0.3, 1.33);
            body[joint::RIGHT_WRIST] =
                Vector3::new(0.4, -0.25 + 0.12 * (2.0 * t).sin(), 1.45 + 0.1 * t.cos());
            body[joint::RIGHT_HAND] = body[joint::RIGHT_WRIST] + Vector3::new(0.07, 0.0, 0.0);
            Some(HumanFrame {
                joints_in_human: body,
                covariance_in_human_m2: None,
            })
        })
        .collect();
    Motion { fps, frames }
}

fn session(config: &RunConfig) -> Session {
    let twin: Box<dyn Sink> = twin_sink().expect("the MuJoCo twin (run scripts/setup)");
    Session::new(config.session.clone(), twin, Vec::new(), Clock::simulated())
}

fn bench(c: &mut Criterion) {
    let motion = motion();
    let config = RunConfig::default();
    let interrupted = AtomicBool::new(false);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let mut group = c.benchmark_group("record");
    group.sample_size(10);
    group.bench_function("run_without_recording", |b| {
        b.iter_batched(
            || session(&config),
            |mut session| {
                let outcome =
                    run_motion_observed(&motion, &config, &mut session, &interrupted, None);
                black_box(outcome.summary.ticks);
                session
            },
            BatchSize::PerIteration,
        )
    });
    let recording = dir.path().join("bench.rrd");
    group.bench_function("run_with_recording", |b| {
        b.iter_batched(
            || {
                let recorder = Recorder::create(&recording, RecorderSettings::default())
                    .expect("a recording in the temporary folder");
                (session(&config), recorder)
            },
            |(mut session, recorder)| {
                let mut hand_over = |report: TickReport| recorder.tick(report);
                let outcome = run_motion_observed(
                    &motion,
                    &config,
                    &mut session,
                    &interrupted,
                    Some(&mut hand_over),
                );
                black_box(outcome.summary.ticks);
                // Dropping the recorder (outside the timing) waits for its writer.
                (session, recorder)
            },
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

// criterion_group! defines an undocumented public function: inside a private module it is not exported.
mod group {
    use super::*;
    criterion_group!(benches, bench);
}
use group::benches;
criterion_main!(benches);
