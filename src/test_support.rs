//! The tests' one rule for a missing input, compiled into the unit tests and, by path, into the integration tests
//! (`tests/it/util.rs`): on a clone without `../shared` a test says loudly that it did not run; under
//! `ESFP_REQUIRE_DATA=1` (which `.ci/run` sets) the same skip is a failure naming what is missing.

use std::io::Write;

/// Skips (loudly) or fails the calling test for a missing input.
pub(crate) fn skip(why: &str) {
    if std::env::var_os("ESFP_REQUIRE_DATA").is_some_and(|v| !v.is_empty() && v != "0") {
        panic!("ESFP_REQUIRE_DATA is set but this test's input is missing: {why}");
    }
    // Straight to the process's stderr: the test harness captures `eprintln!` of a passing test.
    let _ = writeln!(std::io::stderr(), "SKIPPED: {why}");
}
