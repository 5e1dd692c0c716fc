//! Helpers every test module shares: the binary under test and the one rule for a missing input. On a user's
//! clone without `../shared` or the installed models a test skips with a loud message; under
//! `ESFP_REQUIRE_DATA=1` (which `.ci/run` sets: CI always has both) the same skip is a failure naming what is
//! missing, so nothing passes in CI by skipping.
use std::path::Path;
use std::process::Command;

/// The `esfp` binary that this test run built.
pub fn esfp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_esfp"))
}

/// Says loudly that a test did not run, or fails it when the environment promises everything is there.
pub fn skip(why: &str) {
    if required() {
        panic!("ESFP_REQUIRE_DATA is set but this test's input is missing: {why}");
    }
    // Straight to the process's stderr: the test harness captures `eprintln!` of a passing test.
    let _ = std::io::Write::write_all(
        &mut std::io::stderr(),
        format!("SKIPPED: {why}\n").as_bytes(),
    );
}

/// Fails when an atomic write left its temporary `.partial` file behind in `dir`.
pub fn no_partial_files(dir: &Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        assert!(
            !path.to_string_lossy().ends_with(".partial"),
            "left behind: {}",
            path.display()
        );
    }
}

/// Whether a missing input is a failure (`ESFP_REQUIRE_DATA=1`) rather than a skip.
pub fn required() -> bool {
    std::env::var_os("ESFP_REQUIRE_DATA").is_some_and(|v| !v.is_empty() && v != "0")
}
