//! Reporting: human-readable lines, or one JSON object as the last line of stdout.

use serde_json::Value;

/// Prints a summary: with `json`, one compact JSON line; otherwise `key: value` lines.
pub fn report(json: bool, summary: &Value) {
    if json {
        println!("{summary}");
        return;
    }
    if let Value::Object(map) = summary {
        for (key, value) in map {
            match value {
                Value::Object(_) | Value::Array(_) => println!("{key}: {value}"),
                Value::String(s) => println!("{key}: {s}"),
                other => println!("{key}: {other}"),
            }
        }
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>12} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}
