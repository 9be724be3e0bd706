//! TOML configs with `--set key=value` overrides.
//!
//! A config is read as a TOML table, overrides are applied to it by dotted key, and the result
//! is deserialised into the typed config, whose structs deny unknown fields: a misspelt key is
//! an error naming it, never silently ignored.

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The `--config FILE` and `--set key=value` options every configurable command takes.
#[derive(Args, Debug, Default)]
pub struct ConfigArgs {
    /// Config file (TOML) over the command's defaults (see README for the sections).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Overrides one key, e.g. `--set physics.solver_iterations=8`; repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl ConfigArgs {
    /// The defaults of `T`, then the file, then the overrides.
    pub fn load<T: DeserializeOwned + Serialize + Default>(&self) -> Result<T> {
        load(self.config.as_deref(), &self.overrides)
    }

    /// `base`, then the file, then the overrides.
    pub fn load_onto<T: DeserializeOwned + Serialize>(&self, base: T) -> Result<T> {
        load_onto(base, self.config.as_deref(), &self.overrides)
    }

    /// Whether a file or any override was given.
    pub fn is_set(&self) -> bool {
        self.config.is_some() || !self.overrides.is_empty()
    }
}

/// Loads `T` from its defaults, then `file` (if given), then each `key=value` override.
pub fn load<T: DeserializeOwned + Serialize + Default>(
    file: Option<&Path>,
    overrides: &[String],
) -> Result<T> {
    load_onto(T::default(), file, overrides)
}

/// Like [`load`], starting from `base` instead of `T::default()` (for configs whose defaults
/// depend on a command-line choice).
pub fn load_onto<T: DeserializeOwned + Serialize>(
    base: T,
    file: Option<&Path>,
    overrides: &[String],
) -> Result<T> {
    let mut table = toml::Table::try_from(base).context("serialising defaults")?;
    if let Some(path) = file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let from_file: toml::Table = text
            .parse()
            .with_context(|| format!("parsing config {}", path.display()))?;
        merge(&mut table, from_file);
    }
    for item in overrides {
        let (key, value) = item
            .split_once('=')
            .ok_or_else(|| anyhow!("--set expects key=value, got '{item}'"))?;
        set(&mut table, key.trim(), parse_value(value.trim()))
            .with_context(|| format!("applying --set {item}"))?;
    }
    let source = file.map_or("defaults and --set".to_string(), |p| {
        p.display().to_string()
    });
    T::deserialize(toml::Value::Table(table)).map_err(|e| anyhow!("config ({source}): {e}"))
}

fn parse_value(text: &str) -> toml::Value {
    // A bare word that is not valid TOML (e.g. `seen`) is taken as a string.
    format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

fn merge(base: &mut toml::Table, other: toml::Table) {
    for (key, value) in other {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn set(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts
        .pop()
        .filter(|s| !s.is_empty())
        .ok_or_else(|| anyhow!("empty key"))?;
    let mut current = table;
    for part in parts {
        let entry = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = match entry {
            toml::Value::Table(t) => t,
            _ => bail!("'{part}' in '{key}' is not a table"),
        };
    }
    // Unknown keys are caught when the typed config is deserialised.
    current.insert(last.to_string(), value);
    Ok(())
}
