//! The soak run (`esfp soak`): a live session through a pseudo-terminal emulator at 30 Hz on a looped benchmark
//! clip, checked for lost or duplicated commands, memory growth and drift. The normal suite runs 20 simulated
//! seconds; the 30-minute soak is the ignored test (`cargo test --test it soak -- --ignored`, a few minutes).
use std::process::Command;

fn soak(minutes: &str) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("soak.json");
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .args(["soak", "--minutes", minutes, "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "esfp soak failed: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    eprintln!("{report:#}");
    report
}

fn check(report: &serde_json::Value) {
    let n = |key: &str| report[key].as_f64().unwrap_or_else(|| panic!("no {key}"));
    assert_eq!(report["passed"], true, "{report:#}");
    assert!(n("lines_sent") > 0.0);
    assert_eq!(n("lines_sent"), n("lines_received_by_emulator"));
    assert_eq!(n("lines_sent"), n("answers"));
    for zero in [
        "id_gaps_or_repeats_at_emulator",
        "answers_out_of_order_or_repeated",
        "timed_out",
        "stray",
        "unknown_command",
        "rejected_e22",
        "safety_refused",
        "twin_answers_missing",
    ] {
        assert_eq!(n(zero), 0.0, "{zero}");
    }
    assert!(n("rest_twin_to_home_mm") <= 1.0);
}

#[test]
fn a_short_soak_loses_nothing() {
    let report = soak("0.34");
    check(&report);
    // 0.34 min at the default 40 Hz.
    assert_eq!(report["ticks"].as_u64(), Some(816));
}

#[test]
#[ignore = "30 simulated minutes: several minutes of wall time"]
fn thirty_minutes_lose_nothing_and_stay_bounded() {
    let report = soak("30");
    check(&report);
    assert!(report["memory_samples"].as_u64().unwrap() > 100);
    assert!(report["rss_growth_percent"].as_f64().unwrap() < 5.0);
}
