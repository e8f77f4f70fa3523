//! Progress bars for long work (DESIGN "Conventions"): shown on a terminal,
//! hidden otherwise, so logs and pipes stay clean. Shared by the operator's
//! assembly and the tracer; the one place `indicatif` is used.

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar of `len` steps labelled `what` on stderr, hidden when
/// `show` is false or stderr is not a terminal.
pub fn progress_bar(show: bool, len: u64, what: &str) -> ProgressBar {
    use std::io::IsTerminal;
    if !show || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len} ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}
