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

/// An error and its causes joined by ": ", leaving out a cause whose text an outer message
/// already quotes (most library errors embed their source in their own message).
pub fn error_chain(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let message = cause.to_string();
        if message.is_empty() || text.contains(&message) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&message);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_an_outer_message_already_quotes_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let err = anyhow::Error::new(io).context("x.npz: No such file").context("reading");
        assert_eq!(error_chain(&err), "reading: x.npz: No such file");
    }
}
