//! Progress bars for the long per-shard commands (index, verify, stats). indicatif draws them on
//! stderr only when it is a terminal, so logs and pipes stay clean.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `total` bytes, labelled `what`.
pub fn bytes_bar(total: u64, what: &'static str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style = ProgressStyle::with_template("{msg} [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec} eta {eta}")
        .expect("the template is valid")
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what);
    bar
}

/// A bar over `total` frames, labelled `what`.
pub fn frames_bar(total: u64, what: &'static str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames {per_sec} eta {eta}").expect("the template is valid").progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what);
    bar
}
