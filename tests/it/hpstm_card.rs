//! The model card does not lie: one of its result rows — the built-in demo motion (SMPL skeleton) with the
//! `complex` profile, the cross-skeleton row (b) — is recomputed here with `esfp eval` on the committed model and
//! must match the card to 0.01 mm. Needs no data files.

use std::process::Command;

const CARD: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/models/hpstm-bodies.json"
);

fn row<'a>(report: &'a serde_json::Value, method: &str) -> &'a serde_json::Value {
    report["methods"]
        .as_array()
        .and_then(|methods| methods.iter().find(|m| m["name"] == method))
        .unwrap_or_else(|| panic!("no `{method}` row"))
}

#[test]
fn the_cards_demo_row_is_what_esfp_eval_measures() {
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(CARD).expect("the card exists"))
            .expect("the card is JSON");
    let recorded = card["results"]["b_demo_complex"]["report"].clone();
    assert!(
        recorded.is_object(),
        "the card holds results.b_demo_complex.report"
    );
    let out = std::env::temp_dir().join(format!("esfp-card-{}.json", std::process::id()));
    let status = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(["eval", "--demo", "--profile", "complex", "--methods"])
        .arg("savgol,hpstm")
        .arg("--json")
        .arg(&out)
        .env_remove("ESFP_HPSTM_MODEL")
        .env_remove("ESFP_HPSTM_RAW_COVARIANCE")
        .status()
        .expect("esfp runs");
    assert!(status.success());
    let measured: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("report written")).unwrap();
    let _ = std::fs::remove_file(&out);
    for method in ["savgol", "hpstm"] {
        for key in ["mpjpe_mm", "accel_error_mm", "bone_std_mm"] {
            let card_value = row(&recorded, method)[key].as_f64().unwrap();
            let now = row(&measured, method)[key].as_f64().unwrap();
            assert!(
                (card_value - now).abs() < 0.01,
                "{method} {key}: card {card_value}, esfp eval now {now}"
            );
        }
    }
    let coverage = row(&measured, "hpstm")["covariance"]["coverage_2sigma"]
        .as_f64()
        .unwrap();
    let card_coverage = row(&recorded, "hpstm")["covariance"]["coverage_2sigma"]
        .as_f64()
        .unwrap();
    assert!((coverage - card_coverage).abs() < 1e-3);
}

/// The card's covariance calibration is what the smoother applies: the network's covariance times
/// `covariance_calibration.scale`, plus `residual_weight` times the local residual term.
#[test]
fn the_smoother_applies_the_cards_covariance_calibration() {
    use esfp::smooth::hpstm::{
        Hpstm, HpstmConfig, card_covariance_scale, card_residual_weight, default_model_path,
    };
    use esfp::smooth::smooth_clip;
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(CARD).expect("the card exists")).unwrap();
    let calibration = &card["covariance_calibration"];
    let scale = calibration["scale"]
        .as_f64()
        .expect("the card holds covariance_calibration.scale");
    let weight = calibration["residual_weight"].as_f64().unwrap_or(0.0);
    if std::env::var_os("ESFP_HPSTM_MODEL").is_some() {
        crate::util::skip("ESFP_HPSTM_MODEL points the smoother at another model than the card's");
        return;
    }
    assert_eq!(card_covariance_scale(&default_model_path()), scale);
    assert_eq!(card_residual_weight(&default_model_path()), weight);
    let frames = esfp::motion::procedural::demo_clip().frames[..60].to_vec();
    let run = |covariance_scale, residual_weight| {
        let mut smoother = Hpstm::new(HpstmConfig {
            covariance_scale,
            residual_weight,
            residual_floor_m2: Some(0.0),
            ..HpstmConfig::default()
        })
        .expect("the committed model loads");
        smooth_clip(&mut smoother, &frames)
    };
    let (calibrated, raw, with_residual) = (
        run(None, Some(0.0)),
        run(Some(1.0), Some(0.0)),
        run(None, Some(1.0)),
    );
    for ((c, r), w) in calibrated.iter().zip(&raw).zip(&with_residual) {
        let c = c.covariance.as_ref().unwrap();
        let r = r.covariance.as_ref().unwrap();
        let w = w.covariance.as_ref().unwrap();
        for ((a, b), d) in c.iter().zip(r.iter()).zip(w.iter()) {
            assert!((a - b * scale).amax() <= 1e-12 * (1.0 + b.amax() * scale));
            // The residual term only ever adds uncertainty.
            assert!(d.trace() >= a.trace() - 1e-15);
        }
    }
}

/// The card's stream steps (`layout_correction`, `classical_fallback`, `speed_bank`) are what the smoother runs, and they keep
/// the smoother's contract: the same values whether windows run one by one or batched, and again after a reset.
#[test]
fn the_cards_stream_steps_run_and_keep_stream_and_batch_alike() {
    use esfp::smooth::Smoother;
    use esfp::smooth::hpstm::{Hpstm, HpstmConfig, Step};
    use esfp::smooth::smooth_clip;
    if std::env::var_os("ESFP_HPSTM_MODEL").is_some() {
        crate::util::skip("ESFP_HPSTM_MODEL points the smoother at another model than the card's");
        return;
    }
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(CARD).expect("the card exists")).unwrap();
    let number = |section: &str, key: &str| {
        card[section][key]
            .as_f64()
            .unwrap_or_else(|| panic!("the card holds {section}.{key}"))
    };
    let build = |batch_windows, lookahead_frames, steps: bool| {
        let mut config = HpstmConfig {
            batch_windows,
            lookahead_frames,
            ..HpstmConfig::default()
        };
        if !steps {
            config.layout_correction = Step::Off;
            config.fallback = Step::Off;
            config.speed_bank = Step::Off;
        }
        Hpstm::new(config).expect("the committed model loads")
    };
    let smoother = build(1, esfp::smooth::hpstm::FULL_LOOKAHEAD, true);
    let Step::On(layout) = smoother.config().layout_correction else {
        panic!("the card's layout_correction is not on");
    };
    assert_eq!(
        layout.horizon_frames,
        number("layout_correction", "horizon_frames")
    );
    assert_eq!(
        layout.correlation_frames,
        number("layout_correction", "correlation_frames")
    );
    let Step::On(fallback) = smoother.config().fallback else {
        panic!("the card's classical_fallback is not on");
    };
    assert_eq!(fallback.onset, number("classical_fallback", "onset"));
    assert_eq!(
        fallback.reference_sigma_m,
        number("classical_fallback", "reference_sigma_m")
    );
    let Step::On(bank) = &smoother.config().speed_bank else {
        panic!("the card's speed_bank is not on");
    };
    assert_eq!(bank.weight, number("speed_bank", "weight"));
    assert!(
        smoother.name().contains("speed bank"),
        "{}",
        smoother.name()
    );
    // Two frames of look-ahead are fewer than the Savitzky–Golay reference and the bank need: neither runs there.
    assert_eq!(build(1, 2, true).config().fallback, Step::Off);
    assert_eq!(build(1, 2, true).config().speed_bank, Step::Off);

    let clean = esfp::motion::procedural::demo_clip().frames[..200].to_vec();
    let profile: esfp::noise::Profile = "blazepose".parse().unwrap();
    let noisy = profile.corrupt(&clean, 5);
    let poses = |smoother: &mut Hpstm| -> Vec<esfp::skeleton::Pose> {
        smooth_clip(smoother, &noisy)
            .into_iter()
            .map(|f| f.pose)
            .collect()
    };
    let largest = |a: &[esfp::skeleton::Pose], b: &[esfp::skeleton::Pose]| {
        a.iter()
            .zip(b)
            .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| (u - v).norm()))
            .fold(0.0, f64::max)
    };
    let mut streaming = build(1, esfp::smooth::hpstm::FULL_LOOKAHEAD, true);
    let once = poses(&mut streaming);
    let again = poses(&mut streaming);
    let batched = poses(&mut build(32, esfp::smooth::hpstm::FULL_LOOKAHEAD, true));
    let without = poses(&mut build(1, esfp::smooth::hpstm::FULL_LOOKAHEAD, false));
    assert_eq!(largest(&once, &again), 0.0, "a reset stream differs");
    // Batched inference differs from single windows by float32 rounding only (about 1e-7 m with or without
    // the steps).
    assert!(
        largest(&once, &batched) < 1e-6,
        "batched windows change the values"
    );
    assert!(
        largest(&once, &without) > 1e-3,
        "the card's steps change nothing"
    );
}

/// A card beside the model that the smoother cannot use stops it with a message naming the card and the mistake,
/// in the library and on the command line, instead of a smoother that silently runs without its calibration or
/// stream steps; a model with no card at all runs as it is.
#[test]
fn a_card_the_smoother_cannot_use_stops_it_with_a_message() {
    use esfp::smooth::hpstm::{Hpstm, HpstmConfig, HpstmError, default_model_path};
    if std::env::var_os("ESFP_HPSTM_MODEL").is_some() {
        crate::util::skip("ESFP_HPSTM_MODEL points the smoother at another model than the card's");
        return;
    }
    let dir = std::env::temp_dir().join(format!("esfp-bad-card-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("copy.onnx");
    let card_path = dir.join("copy.json");
    std::fs::copy(default_model_path(), &model).expect("the committed model copies");
    let smoother = |model: &std::path::Path| {
        Hpstm::new(HpstmConfig {
            model: model.to_path_buf(),
            ..HpstmConfig::default()
        })
    };
    assert!(smoother(&model).is_ok(), "a model without a card runs");

    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(CARD).expect("the card exists")).unwrap();
    let mut without_key = card.clone();
    without_key["layout_correction"]
        .as_object_mut()
        .expect("the card has a layout correction")
        .remove("horizon_frames");
    let mut negative = card.clone();
    negative["covariance_calibration"]["scale"] = serde_json::json!(-1.0);
    let mut median = card.clone();
    median["input_filter"]["median_frames"] = serde_json::json!(5);
    let mut bank_missing = card.clone();
    bank_missing["speed_bank"]["file"] = serde_json::json!("nowhere.bank.json");
    let mut bank_weight = card.clone();
    bank_weight["speed_bank"]["weight"] = serde_json::json!(2.0);
    let cases = [
        ("{ \"scale\": ".to_string(), "not valid JSON"),
        (bank_missing.to_string(), "nowhere.bank.json"),
        (bank_weight.to_string(), "speed_bank"),
        (without_key.to_string(), "layout_correction.horizon_frames"),
        (negative.to_string(), "covariance_calibration.scale"),
        (median.to_string(), "input_filter.median_frames"),
    ];
    for (text, named) in &cases {
        std::fs::write(&card_path, text).unwrap();
        match smoother(&model) {
            Err(error @ HpstmError::Card { .. }) => {
                let message = error.to_string();
                assert!(
                    message.contains("copy.json") && message.contains(named),
                    "{message}"
                );
            }
            Err(other) => panic!("another error than the card's: {other}"),
            Ok(_) => panic!("a smoother started with a card that says {named} wrong"),
        }
    }

    // The command line says it and fails; nothing is evaluated with a half-read card.
    let output = crate::util::esfp()
        .args([
            "eval",
            "--demo",
            "--profile",
            "complex",
            "--methods",
            "hpstm",
        ])
        .arg("--json")
        .arg(dir.join("report.json"))
        .env("ESFP_HPSTM_MODEL", &model)
        .output()
        .expect("esfp runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "esfp eval ran with a broken card");
    assert!(
        stderr.contains("copy.json") && stderr.contains("input_filter.median_frames"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!dir.join("report.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
