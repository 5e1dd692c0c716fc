//! Subcommand implementations of the `esfp` binary, one file each.
pub mod bench;
pub mod config;
pub mod dataset;
pub mod demo;
pub mod emulate;
pub mod estimate;
pub mod eval;
pub mod exit;
pub mod run;
pub mod run_frames;
pub mod smooth;
pub mod soak;
pub mod twin;

/// A count given on the command line (frames, clips): a whole number of at least 1, since 0 would only make an empty
/// run that looks like a result.
pub fn count<T: std::str::FromStr + PartialOrd + From<u8>>(text: &str) -> Result<T, String> {
    match text.parse::<T>() {
        Ok(n) if n >= T::from(1) => Ok(n),
        _ => Err(format!("`{text}` is not a whole number of at least 1")),
    }
}
