//! TOML configs with `--set key=value` overrides.
//!
//! A config is read as a TOML table, overrides are applied to it by dotted key, and the result
//! is deserialised into the typed config, whose structs deny unknown fields: a misspelt key is
//! an error naming it, never silently ignored.

use anyhow::{anyhow, bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

/// Loads `T` from its defaults, then `file` (if given), then each `key=value` override.
pub fn load<T: DeserializeOwned + Serialize + Default>(
    file: Option<&Path>,
    overrides: &[String],
) -> Result<T> {
    let mut table = toml::Table::try_from(T::default()).context("serialising defaults")?;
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
