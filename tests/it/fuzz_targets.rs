//! A short run of every fuzz target (the long runs are `scripts/fuzz`, a million inputs each): no input may
//! panic or break a target's invariants, and the mutator must reach beyond the seeds.
use crate::fuzz::{FuzzConfig, TARGETS, run};

#[test]
fn every_target_survives_a_short_run() {
    let mut problems = Vec::new();
    for target in TARGETS {
        let inputs = if target.name == "gcode" { 1500 } else { 3000 };
        let report = run(
            target,
            &FuzzConfig {
                inputs,
                seed: 0x5EED,
                failures_dir: Some(std::env::temp_dir().join("esfp-fuzz-test-failures")),
                ..FuzzConfig::default()
            },
        );
        eprintln!(
            "{}: {} inputs in {:.2} s, {} seeds, {} outcomes",
            report.target,
            report.inputs,
            report.elapsed.as_secs_f64(),
            report.seeds,
            report.distinct_outcomes
        );
        assert_eq!(report.inputs, inputs);
        assert!(
            report.distinct_outcomes >= 3,
            "{}: the mutants all end the same way ({} outcomes): the mutator is not reaching the parser",
            report.target,
            report.distinct_outcomes
        );
        for failure in &report.failures {
            problems.push(format!(
                "{} input #{} ({:?}): {}",
                report.target,
                failure.index,
                String::from_utf8_lossy(&failure.input),
                failure.message
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_targets_cover_every_outside_input() {
    let names: Vec<_> = TARGETS.iter().map(|t| t.name).collect();
    for wanted in [
        "gcode",
        "reply",
        "bvh",
        "joints_json",
        "joints_csv",
        "urdf",
        "config",
        "gcode_log",
    ] {
        assert!(names.contains(&wanted), "no fuzz target for {wanted}");
    }
}

/// Inputs that once crashed a target (kept under fuzz/regressions/, named `<target>-<what>.<ext>`) stay fixed.
#[test]
fn past_crashes_stay_fixed() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/regressions");
    let mut checked = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let target_name = name.split('-').next().unwrap();
        let target =
            crate::fuzz::target(target_name).unwrap_or_else(|| panic!("{name}: no target"));
        let input = std::fs::read(&path).unwrap();
        let outcome = (target.execute)(&input);
        eprintln!("{name}: {outcome}");
        checked += 1;
    }
    assert!(checked >= 2);
}
