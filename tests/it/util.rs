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

/// The one rule for a missing input, shared with the library's unit tests (the same file, compiled here too).
#[path = "../../src/test_support.rs"]
mod test_support;

/// Says loudly that a test did not run, or fails it when the environment promises everything is there.
pub fn skip(why: &str) {
    test_support::skip(why);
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
