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

/// Settings that parse but cannot work: each is refused by the validation `esfp config check` and
/// `esfp run --config` share, with a message that names the key and the allowed range.
const OUT_OF_RANGE: &[(&str, &str)] = &[
    (
        "[session.stream]\nmax_in_flight = 0\n",
        "session.stream.max_in_flight = 0 is out of range: it must lie in [1, 4]",
    ),
    (
        "[session.stream]\nmax_in_flight = 99999999999999\n",
        "session.stream.max_in_flight = 99999999999999 is out of range: it must lie in [1, 4]",
    ),
    (
        "[session.stream]\nreply_timeout_s = 0\n",
        "session.stream.reply_timeout_s = 0 is out of range: it must lie in [1.5, 60]",
    ),
    (
        "[session.stream]\nreply_timeout_s = inf\n",
        "session.stream.reply_timeout_s = inf is out of range",
    ),
    (
        "[session.stream]\nbusy_backoff_s = -1\n",
        "session.stream.busy_backoff_s = -1 is out of range: it must lie in [0.01, 10]",
    ),
    (
        "[session.stream]\nmove_reply_timeout_s = nan\n",
        "session.stream.move_reply_timeout_s = NaN is out of range: it must lie in [0.1, 60]",
    ),
    (
        "[session.stream]\nmax_stop_latency_s = 0\n",
        "session.stream.max_stop_latency_s = 0 is out of range: it must lie in [0.01, 5]",
    ),
    (
        "[session]\nmotion_timeout_s = 0\n",
        "session.motion_timeout_s = 0 is out of range: it must lie in [5, 600]",
    ),
    (
        "[session]\nhello_timeout_s = -3\n",
        "session.hello_timeout_s = -3 is out of range: it must lie in [0.1, 60]",
    ),
    (
        "[session.safety]\nmax_speed_mm_s = -1\n",
        "session.safety.max_speed_mm_s = -1 is out of range: it must lie in [1, 2500]",
    ),
    (
        "[session.safety]\nstep_slack_mm = -1\n",
        "session.safety.step_slack_mm = -1 is out of range: it must lie in [0, 100]",
    ),
    (
        "[session.safety]\nmax_feed_mm_min = 1e9\n",
        "session.safety.max_feed_mm_min = 1000000000 is out of range: it must lie in [1, 120000]",
    ),
    (
        "[session.safety]\nslow_feed_mm_min = 20000\n",
        "session.safety.slow_feed_mm_min = 20000 is out of range: it must lie in [1, 15000]",
    ),
    (
        "reach_tolerance_mm = -1\n",
        "reach_tolerance_mm = -1 is out of range: it must lie in [0.01, 100]",
    ),
    (
        "[twin]\nsettle_s = -1\n",
        "twin.settle_s = -1 is out of range: it must lie in [0, 10]",
    ),
    (
        "[twin]\nreach_tolerance_mm = 0\n",
        "twin.reach_tolerance_mm = 0 is out of range: it must lie in [0.01, 100]",
    ),
    (
        "[live]\nlost_person_s = nan\n",
        "live.lost_person_s = NaN is out of range: it must lie in [0.1, 3600]",
    ),
    (
        "[live]\nstall_ms = -5\n",
        "live.stall_ms = -5 is out of range: it must lie in [50, 60000]",
    ),
    (
        "[live]\nstall_stop_s = -1\n",
        "live.stall_stop_s = -1 is out of range: it must lie in [0.1, 600]",
    ),
    (
        "[retarget.calibration]\nrobot_from_human = { matrix = [[1e300, 0, 0], [0, 0, 1], [0, -1, 0]] }\n",
        "retarget.calibration.robot_from_human matrix is not usable: it has an entry outside [-10, 10]",
    ),
    // The workspace mapping's fit runs at validation: a floor above the arm's reach leaves it no room.
    (
        "[retarget]\nmin_tool_height_mm = 1000\n",
        "no room for the workspace mapping",
    ),
];

#[test]
fn a_setting_out_of_its_range_is_refused_with_its_key_and_range() {
    for (text, expected) in OUT_OF_RANGE {
        let error = Config::from_toml(text, Path::new("range.toml"))
            .expect_err(text)
            .to_string();
        assert!(
            error.contains("range.toml") && error.contains(expected),
            "{text}: {error}"
        );
    }
}

#[test]
fn the_bounds_themselves_are_accepted() {
    let text = "reach_tolerance_mm = 0.01\n\
                [session]\nmotion_timeout_s = 5\nhello_timeout_s = 0.1\n\
                [session.stream]\nmax_in_flight = 4\nreply_timeout_s = 1.5\nbusy_backoff_s = 10\n\
                move_reply_timeout_s = 0.1\nmax_stop_latency_s = 5\n\
                [session.safety]\nmax_speed_mm_s = 2500\nstep_slack_mm = 0\nmax_feed_mm_min = 120000\n\
                [twin]\nsettle_s = 0\nreach_tolerance_mm = 100\n\
                [live]\nstall_ms = 50\nstall_stop_s = 600\nlost_person_s = 0.1\n\
                [retarget.calibration]\nrobot_from_human = { matrix = [[10, 0, 0], [0, 0, 1], [0, -1, 0]] }\n";
    Config::from_toml(text, Path::new("bounds.toml")).unwrap();
    // One past each of two bounds, so that the accepted ones above are the edges.
    for text in [
        "[session.stream]\nmax_in_flight = 5\n",
        "[session.stream]\nreply_timeout_s = 1.49\n",
    ] {
        assert!(
            Config::from_toml(text, Path::new("t.toml")).is_err(),
            "{text}"
        );
    }
}

#[test]
fn the_cli_refuses_an_out_of_range_setting_as_a_configuration_error() {
    let esfp = env!("CARGO_BIN_EXE_esfp");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    for (text, expected) in [OUT_OF_RANGE[0], OUT_OF_RANGE[OUT_OF_RANGE.len() - 1]] {
        std::fs::write(&bad, text).unwrap();
        let output = Command::new(esfp)
            .arg("config")
            .arg("check")
            .arg(&bad)
            .output()
            .unwrap();
        let stderr = String::from_utf8(output.stderr).unwrap();
        assert_eq!(output.status.code(), Some(3), "{text}: {stderr}");
        assert!(stderr.contains(expected), "{text}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}
