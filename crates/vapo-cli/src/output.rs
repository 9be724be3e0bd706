//! Reporting: human-readable lines, or one JSON object as the last line of stdout.

use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use vapo_agent::experiment::{Action, Event};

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

/// The stages of an experiment or the demo as they go: a line as each begins, and one bar per
/// stage in progress (with `--jobs` several policy runs train at once).
#[derive(Default)]
pub struct StageBars {
    bars: indicatif::MultiProgress,
    open: BTreeMap<String, indicatif::ProgressBar>,
}

impl StageBars {
    pub fn show(&mut self, event: &Event) {
        match event {
            Event::Stage {
                name,
                action,
                reason,
            } => {
                let what = match action {
                    Action::Ran => "running",
                    Action::Reran => "rerunning",
                    Action::Continued => "continuing",
                    Action::Reused => "reused",
                    Action::Adopted => "adopted (made outside the experiment, its records match)",
                };
                let why = reason.map_or(String::new(), |r| format!(" ({r})"));
                self.bars.suspend(|| eprintln!("{name}: {what}{why}"));
            }
            Event::Progress { stage, done, total } => {
                let bar = self
                    .open
                    .entry(stage.to_string())
                    .or_insert_with(|| self.bars.add(progress(*total, stage)));
                bar.set_length(*total);
                bar.set_position(*done);
                if done >= total {
                    bar.finish_and_clear();
                    self.open.remove(*stage);
                }
            }
        }
    }

    /// Clears the bars of stages that reported no end.
    pub fn finish(self) {
        for bar in self.open.values() {
            bar.finish_and_clear();
        }
    }
}

/// Files that mark a folder as a dataset or run (play data, labels, a training run): a command's
/// output never goes inside one, where it could replace or pollute what a later reader trusts.
const DATA_MARKERS: [&str; 4] = ["manifest.json", "split.json", "run.json", "checkpoint.json"];

/// Refuses an output path inside a dataset or run folder (at any depth).
pub fn check_outside_data(out: &Path) -> Result<()> {
    let absolute =
        std::path::absolute(out).with_context(|| format!("resolving {}", out.display()))?;
    let mut folder = absolute.parent();
    while let Some(dir) = folder {
        let resolved = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
        if let Some(marker) = DATA_MARKERS.iter().find(|m| resolved.join(m).is_file()) {
            bail!(
                "{}: refusing to write inside {}, which holds {marker} (a dataset or run): \
                 choose an output outside it",
                out.display(),
                dir.display()
            );
        }
        folder = dir.parent();
    }
    Ok(())
}

/// The lower-case extension of `out`, which must be one of `allowed` (the formats a command
/// writes there), or an error saying which are.
pub fn output_extension(out: &Path, allowed: &[&str]) -> Result<String> {
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if !allowed.contains(&ext.as_str()) {
        let names: Vec<String> = allowed.iter().map(|a| format!(".{a}")).collect();
        bail!(
            "{}: the extension decides the format; expected {}",
            out.display(),
            names.join(" or ")
        );
    }
    Ok(ext)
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
        let err = anyhow::Error::new(io)
            .context("x.npz: No such file")
            .context("reading");
        assert_eq!(error_chain(&err), "reading: x.npz: No such file");
    }
}
