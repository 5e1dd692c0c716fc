//! The training code re-implements the noise model in torch (training/noise.py) to draw fresh noise every batch.
//! This checks that its statistics match the Rust `esfp::noise` (the one source of truth): the fixture holds the
//! torch statistics on a fixed pose (written by training/make_fixtures.py); the same statistics are computed here
//! from the Rust implementation and compared within sampling tolerance.

use esfp::noise::{NoiseParams, Profile, corrupt};
use esfp::skeleton::{JOINT_COUNT, Pose, bones};
use nalgebra::Vector3;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/hpstm_noise_stats.json"
);

fn load() -> (Pose, usize, serde_json::Value) {
    let text = std::fs::read_to_string(FIXTURE).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = json["pose_m"].as_array().unwrap();
    let pose: Pose = std::array::from_fn(|j| {
        let row = rows[j].as_array().unwrap();
        Vector3::new(
            row[0].as_f64().unwrap(),
            row[1].as_f64().unwrap(),
            row[2].as_f64().unwrap(),
        )
    });
    let frames = json["frames"].as_u64().unwrap() as usize;
    (pose, frames, json["statistics"].clone())
}

fn only(params: impl FnOnce(&mut NoiseParams)) -> NoiseParams {
    let mut none = Profile::None.params();
    params(&mut none);
    none
}

/// Residuals noisy − clean, flattened per (frame, joint, coordinate).
fn residuals(clean: &[Pose], params: &NoiseParams, seed: u64) -> Vec<Pose> {
    let noisy = corrupt(clean, params, seed);
    noisy
        .iter()
        .zip(clean)
        .map(|(n, c)| std::array::from_fn(|j| n[j] - c[j]))
        .collect()
}

fn std_dev(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = values.clone().count() as f64;
    let mean = values.clone().sum::<f64>() / n;
    (values.map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

fn coordinates(poses: &[Pose]) -> impl Iterator<Item = f64> + Clone + '_ {
    poses
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.iter().copied()))
}

fn assert_close(name: &str, rust: f64, torch: &serde_json::Value, relative: f64, absolute: f64) {
    let torch = torch[name]
        .as_f64()
        .unwrap_or_else(|| panic!("fixture lacks {name}"));
    let tolerance = absolute + relative * torch.abs();
    assert!(
        (rust - torch).abs() <= tolerance,
        "{name}: Rust {rust:.6} vs torch {torch:.6} (tolerance {tolerance:.6})"
    );
}

fn autocorrelation(residual: &[Pose], lag: usize) -> f64 {
    let frames = residual.len();
    let mut mean = [Vector3::<f64>::zeros(); JOINT_COUNT];
    for pose in residual {
        for (m, v) in mean.iter_mut().zip(pose) {
            *m += v / frames as f64;
        }
    }
    let centred = |t: usize, j: usize| residual[t][j] - mean[j];
    let (mut product, mut square) = (0.0, 0.0);
    for t in 0..frames {
        for j in 0..JOINT_COUNT {
            square += centred(t, j).norm_squared();
            if t + lag < frames {
                product += centred(t, j).dot(&centred(t + lag, j));
            }
        }
    }
    // Same normalisation as the torch side: mean over the lagged products / mean over the squares.
    (product / ((frames - lag) as f64)) / (square / frames as f64)
}

#[test]
fn torch_noise_matches_the_rust_noise_model() {
    let (pose, frames, torch) = load();
    let clean = vec![pose; frames];
    let complex = Profile::Complex.params();

    let gaussian = residuals(
        &clean,
        &only(|p| p.gaussian_sigma_m = complex.gaussian_sigma_m),
        1,
    );
    assert_close(
        "gaussian_std_m",
        std_dev(coordinates(&gaussian)),
        &torch,
        0.01,
        0.0,
    );

    let jittered = corrupt(
        &clean,
        &only(|p| p.bone_scale_jitter = complex.bone_scale_jitter),
        2,
    );
    let ratios: Vec<f64> = jittered
        .iter()
        .flat_map(|noisy| {
            bones().map(move |(parent, child)| {
                (noisy[child] - noisy[parent]).norm() / (pose[child] - pose[parent]).norm()
            })
        })
        .collect();
    assert_close(
        "bone_ratio_std",
        std_dev(ratios.iter().copied()),
        &torch,
        0.02,
        0.0,
    );
    assert_close(
        "bone_ratio_mean",
        ratios.iter().sum::<f64>() / ratios.len() as f64,
        &torch,
        0.0,
        1e-3,
    );

    let temporal = residuals(
        &clean,
        &only(|p| {
            p.temporal_sigma_m = complex.temporal_sigma_m;
            p.temporal_window_frames = complex.temporal_window_frames;
        }),
        3,
    );
    assert_close(
        "temporal_std_m",
        std_dev(coordinates(&temporal)),
        &torch,
        0.03,
        0.0,
    );
    assert_close(
        "temporal_lag1_autocorrelation",
        autocorrelation(&temporal, 1),
        &torch,
        0.0,
        0.02,
    );
    assert_close(
        "temporal_lag7_autocorrelation",
        autocorrelation(&temporal, 7),
        &torch,
        0.0,
        0.02,
    );

    let outliers = residuals(
        &clean,
        &only(|p| {
            p.outlier_probability = 0.02;
            p.outlier_amplitude_m = complex.outlier_amplitude_m;
        }),
        4,
    );
    let hits: Vec<&Vector3<f64>> = outliers
        .iter()
        .flat_map(|p| p.iter())
        .filter(|v| v.amax() > 0.0)
        .collect();
    let rate = hits.len() as f64 / (frames * JOINT_COUNT) as f64;
    assert_close("outlier_rate_at_p0.02", rate, &torch, 0.0, 0.002);
    let mean_abs = hits.iter().map(|v| v.abs().sum()).sum::<f64>() / (3.0 * hits.len() as f64);
    assert_close("outlier_mean_abs_m", mean_abs, &torch, 0.03, 0.0);

    for (name, profile) in [("train", Profile::Train), ("complex", Profile::Complex)] {
        let residual = residuals(&clean, &profile.params(), 5);
        let mut errors: Vec<f64> = residual
            .iter()
            .flat_map(|p| p.iter().map(|v| v.norm()))
            .collect();
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert_close(&format!("{name}_mean_error_m"), mean, &torch, 0.02, 0.0);
        assert_close(&format!("{name}_median_error_m"), median, &torch, 0.02, 0.0);
    }
}

/// The estimator profile: the torch draw (training) and the Rust one (evaluation) agree in size, vertical spread and
/// bone-length spread on the fixed pose, over as many short sequences (each its own camera azimuth) as the fixture.
#[test]
fn blazepose_statistics_match() {
    let (pose, _, torch) = load();
    let (sequences, frames) = (64, 400);
    let clean = vec![pose; frames];
    let (mut errors, mut vertical, mut bone_std) = (Vec::new(), Vec::new(), 0.0);
    for seed in 0..sequences {
        let noisy = Profile::Blazepose.corrupt(&clean, 1000 + seed);
        for (n, c) in noisy.iter().zip(&clean) {
            for (a, b) in n.iter().zip(c) {
                errors.push((a - b).norm());
                vertical.push(a.z - b.z);
            }
        }
        for (parent, child) in bones() {
            let lengths: Vec<f64> = noisy
                .iter()
                .map(|p| (p[child] - p[parent]).norm())
                .collect();
            bone_std +=
                std_dev(lengths.iter().copied()) / (sequences as f64 * (JOINT_COUNT - 1) as f64);
        }
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert_close("blazepose_mean_error_m", mean, &torch, 0.05, 0.0);
    assert_close("blazepose_median_error_m", median, &torch, 0.05, 0.0);
    assert_close(
        "blazepose_vertical_std_m",
        std_dev(vertical.iter().copied()),
        &torch,
        0.05,
        0.0,
    );
    assert_close("blazepose_bone_std_m", bone_std, &torch, 0.08, 0.0);
}
