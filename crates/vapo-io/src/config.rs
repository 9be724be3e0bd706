//! Layered configs: a typed config's defaults, then a TOML file, then `key = value` overrides
//! by dotted key. The same layering serves the `--config`/`--set` options of the `vapo` command
//! and the keyword arguments of the Python binding.
//!
//! The result is deserialised into the typed config, whose structs deny unknown fields: a
//! misspelt key is an error naming it, never silently ignored.

use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("reading config {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("parsing config {path}: {source}")]
    Parse {
        path: PathBuf,
        source: toml::de::Error,
    },
    #[error("serialising defaults: {0}")]
    Defaults(#[from] toml::ser::Error),
    #[error("override '{key}': empty key")]
    EmptyKey { key: String },
    #[error("override '{key}': '{part}' is not a table")]
    NotATable { key: String, part: String },
    #[error(
        "'{text}' is out of range: a setting's whole numbers go from {} to {}",
        i64::MIN,
        i64::MAX
    )]
    OutOfRange { text: String },
    /// The layered table does not fit the typed config (unknown key, wrong type).
    #[error("config ({source_name}): {message}")]
    Invalid {
        source_name: String,
        message: String,
    },
}

/// Loads `base`, then `file` (if given), then each `(dotted key, value)` override, in order.
/// A table value is merged into the table it replaces, key by key. `overrides_name` says
/// where the overrides came from in errors (e.g. "--set").
pub fn load_onto<T: DeserializeOwned + Serialize>(
    base: T,
    file: Option<&Path>,
    overrides: &[(String, toml::Value)],
    overrides_name: &str,
) -> Result<T, ConfigError> {
    let mut table = toml::Table::try_from(base)?;
    if let Some(path) = file {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let from_file: toml::Table = text.parse().map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        merge(&mut table, from_file);
    }
    for (key, value) in overrides {
        set(&mut table, key, value.clone())?;
    }
    let source_name = file.map_or(format!("defaults and {overrides_name}"), |p| {
        p.display().to_string()
    });
    T::deserialize(toml::Value::Table(table)).map_err(|e| ConfigError::Invalid {
        source_name,
        message: e.to_string(),
    })
}

/// The value of an override written as text: TOML (`8`, `[1, 2]`, `true`, `"a"`), or a bare
/// word that is not valid TOML (e.g. `seen`), taken as a string.
/// A whole number TOML cannot hold (beyond 64 signed bits) is an error, not a string that
/// would then be refused as "a string".
pub fn parse_value(text: &str) -> Result<toml::Value, ConfigError> {
    if let Some(value) = format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
    {
        return Ok(value);
    }
    let digits: String = text
        .strip_prefix(['+', '-'])
        .unwrap_or(text)
        .chars()
        .filter(|&c| c != '_')
        .collect();
    let whole = !digits.is_empty() && digits.chars().all(|c| c.is_ascii_digit());
    if whole && text.replace('_', "").parse::<i64>().is_err() {
        return Err(ConfigError::OutOfRange { text: text.into() });
    }
    Ok(toml::Value::String(text.to_string()))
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

fn set(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), ConfigError> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts
        .pop()
        .filter(|s| !s.is_empty())
        .ok_or_else(|| ConfigError::EmptyKey { key: key.into() })?;
    let mut current = table;
    for part in parts {
        let entry = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(ConfigError::NotATable {
                    key: key.into(),
                    part: part.into(),
                })
            }
        };
    }
    // Unknown keys are caught when the typed config is deserialised.
    match (current.get_mut(last), value) {
        (Some(toml::Value::Table(existing)), toml::Value::Table(new)) => merge(existing, new),
        (_, value) => {
            current.insert(last.to_string(), value);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    /// A nested config of the usual kind: defaults, denied unknown fields.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct EnvConfig {
        max_steps: usize,
        scene: Scene,
        physics: Physics,
    }

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct Scene {
        n_objects: usize,
        objects: String,
    }

    impl Default for Scene {
        fn default() -> Self {
            Self {
                n_objects: 5,
                objects: "seen".into(),
            }
        }
    }

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct Physics {
        solver_iterations: usize,
        control_hz: f64,
    }

    impl Default for Physics {
        fn default() -> Self {
            Self {
                solver_iterations: 4,
                control_hz: 20.0,
            }
        }
    }

    fn overrides(pairs: &[(&str, &str)]) -> Vec<(String, toml::Value)> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), parse_value(v).unwrap()))
            .collect()
    }

    #[test]
    fn a_whole_number_beyond_64_bits_is_out_of_range_and_words_stay_strings() {
        for text in [
            "18446744073709551615",
            "-9223372036854775809",
            "1_000_000_000_000_000_000_000",
        ] {
            let err = parse_value(text).unwrap_err().to_string();
            assert!(err.contains("out of range") && err.contains(text), "{err}");
        }
        assert_eq!(
            parse_value("9223372036854775807").unwrap(),
            toml::Value::Integer(i64::MAX)
        );
        assert_eq!(parse_value("1_000").unwrap(), toml::Value::Integer(1000));
        assert_eq!(
            parse_value("seen").unwrap(),
            toml::Value::String("seen".into())
        );
        assert_eq!(
            parse_value("007").unwrap(),
            toml::Value::String("007".into())
        );
    }

    #[test]
    fn dotted_overrides_and_merged_tables_set_nested_fields() {
        let mut list = overrides(&[("scene.n_objects", "3"), ("scene.objects", "unseen")]);
        let mut physics = toml::Table::new();
        physics.insert("solver_iterations".into(), toml::Value::Integer(8));
        list.push(("physics".into(), toml::Value::Table(physics)));
        let cfg: EnvConfig = load_onto(EnvConfig::default(), None, &list, "--set").unwrap();
        assert_eq!(cfg.scene.n_objects, 3);
        assert_eq!(cfg.scene.objects, "unseen");
        assert_eq!(cfg.physics.solver_iterations, 8);
        // Merging a table keeps the keys it does not name.
        assert_eq!(
            cfg.physics.control_hz,
            EnvConfig::default().physics.control_hz
        );
    }

    #[test]
    fn an_unknown_key_is_an_error_naming_it() {
        let err = load_onto(
            EnvConfig::default(),
            None,
            &overrides(&[("scene.n_objetcs", "3")]),
            "--set",
        )
        .unwrap_err();
        assert!(err.to_string().contains("n_objetcs"), "{err}");
    }

    #[test]
    fn a_key_below_a_value_is_an_error() {
        let err = load_onto(
            EnvConfig::default(),
            None,
            &overrides(&[("max_steps.x", "3")]),
            "--set",
        )
        .unwrap_err();
        assert!(matches!(err, ConfigError::NotATable { .. }), "{err}");
    }
}
