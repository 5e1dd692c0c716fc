//! The one configuration file: defaults print and parse back, a partial file keeps the other defaults, and a
//! malformed one names the offending key (library and CLI).

use std::path::Path;
use std::process::Command;

use esfp::config::{Config, default_toml};

#[test]
fn a_partial_file_changes_only_its_keys() {
    let text = "[retarget]\ncommand_rate_hz = 60.0\n[estimate]\nfov_deg = 75.0\n";
    let config = Config::from_toml(text, Path::new("partial.toml")).unwrap();
    assert_eq!(config.retarget.command_rate_hz, 60.0);
    assert_eq!(config.estimate.fov_deg, 75.0);
    let defaults = Config::default();
    assert_eq!(config.session, defaults.session);
    assert_eq!(config.demo, defaults.demo);
    assert_eq!(
        config.retarget.max_speed_mm_s,
        defaults.retarget.max_speed_mm_s
    );
}

#[test]
fn an_unknown_key_is_named_with_its_file() {
    let error = Config::from_toml(
        "[retarget]\ncomand_rate_hz = 60.0\n",
        Path::new("typo.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("typo.toml"), "{error}");
    assert!(error.contains("comand_rate_hz"), "{error}");

    let error = Config::from_toml("[estimat]\nfov_deg = 60.0\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(error.contains("estimat"), "{error}");
}

#[test]
fn a_wrong_type_or_value_is_named() {
    let error = Config::from_toml("[estimate]\nthreads = \"two\"\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(error.contains("threads"), "{error}");

    let error = Config::from_toml("[estimate]\nfov_deg = 500.0\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(error.contains("estimate.fov_deg"), "{error}");

    let error = Config::from_toml("smoother = \"magic\"\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("smoother:") && error.contains("magic"),
        "{error}"
    );

    let error = Config::from_toml("[demo]\nnoise_profile = \"loud\"\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(error.contains("demo.noise_profile"), "{error}");
}

#[test]
fn the_cli_prints_the_default_and_rejects_a_bad_file_by_key() {
    let esfp = env!("CARGO_BIN_EXE_esfp");
    let output = Command::new(esfp)
        .args(["config", "default"])
        .output()
        .unwrap();
    assert!(output.status.success());
    let printed = String::from_utf8(output.stdout).unwrap();
    assert_eq!(printed, default_toml());
    assert!(printed.contains("# Commands per second"));

    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.toml");
    std::fs::write(&good, &printed).unwrap();
    let status = Command::new(esfp)
        .arg("config")
        .arg("check")
        .arg(&good)
        .status()
        .unwrap();
    assert!(status.success());

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[twin]\nreach_tolerance = 3.0\n").unwrap();
    let output = Command::new(esfp)
        .arg("config")
        .arg("check")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8(output.stderr).unwrap();
    assert!(
        stderr.contains("reach_tolerance") && stderr.contains("bad.toml"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");

    // The same file stops `esfp demo` before anything runs.
    let output = Command::new(esfp)
        .arg("demo")
        .arg("--config")
        .arg(&bad)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(
        String::from_utf8(output.stderr)
            .unwrap()
            .contains("reach_tolerance")
    );
    assert!(!dir.path().join("demo.gcode").exists());
}
