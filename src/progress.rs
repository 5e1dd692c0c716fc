//! The one progress-bar style of the project: `<what> [bar] pos/len <message> <elapsed>` on stderr, hidden when
//! the caller asks for quiet (tests, reports piped into files).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `length` steps labelled `what`; a hidden one (draws nothing, counts all the same) when `visible`
/// is false.
pub fn bar(length: u64, what: &str, visible: bool) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let template = format!("{what} {{bar:40}} {{pos}}/{{len}} {{msg}} {{elapsed}}");
    ProgressBar::new(length).with_style(
        // The template is fixed text; a malformed one would only lose the layout, never the count.
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// A bar for a stream of frames whose count may be unknown (a camera): a counter with the rate when `length`
/// is `None`.
pub fn frames(length: Option<u64>, visible: bool) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let bar = match length {
        Some(n) => ProgressBar::new(n),
        None => ProgressBar::new_spinner(),
    };
    if let Ok(style) = ProgressStyle::with_template(
        "{spinner} {pos}/{len} frames [{elapsed_precise}] {per_sec} {msg}",
    ) {
        bar.set_style(style);
    }
    bar
}
