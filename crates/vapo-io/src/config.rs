//! Layered configs: a typed config's defaults, then a TOML file, then `key = value` overrides
//! by dotted key. The same layering serves the `--config`/`--set` options of the `vapo` command
//! and the keyword arguments of the Python binding.
//!
//! The result is deserialised into the typed config, whose structs deny unknown fields: a
//! misspelt key is an error naming it, never silently ignored.

use serde::de::{DeserializeOwned, IntoDeserializer, Visitor};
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

/// A word that is none of a unit enum's serde names.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} '{name}' (expected {})", one_of(expected))]
pub struct UnknownName {
    /// What the enum names (e.g. "task").
    pub what: &'static str,
    pub name: String,
    /// The enum's serde names, in declaration order.
    pub expected: &'static [&'static str],
}

/// "a", "a or b", "a, b or c".
fn one_of(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [only] => only.to_string(),
        [first @ .., last] => format!("{} or {last}", first.join(", ")),
    }
}

/// The serde names of `T`, a unit enum, in declaration order (what its derived `Deserialize`
/// hands a deserialiser); empty if `T` is not an enum.
pub fn serde_names<T: DeserializeOwned>() -> &'static [&'static str] {
    /// Answers only `deserialize_enum`, keeping the names it is given.
    struct Names<'a>(&'a mut &'static [&'static str]);
    impl<'de> serde::Deserializer<'de> for Names<'_> {
        type Error = serde::de::value::Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            Err(serde::de::Error::custom("not an enum"))
        }
        fn deserialize_enum<V: Visitor<'de>>(
            self,
            _name: &'static str,
            variants: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Self::Error> {
            *self.0 = variants;
            Err(serde::de::Error::custom("names read"))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
            byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct map struct
            identifier ignored_any
        }
    }
    let mut names: &'static [&'static str] = &[];
    let _ = T::deserialize(Names(&mut names));
    names
}

/// `name` as the variant of `T` that serde names so; the error lists every name.
pub fn from_serde_name<T: DeserializeOwned>(
    what: &'static str,
    name: &str,
) -> Result<T, UnknownName> {
    T::deserialize(name.into_deserializer()).map_err(|_: serde::de::value::Error| UnknownName {
        what,
        name: name.to_owned(),
        expected: serde_names::<T>(),
    })
}

/// The serde name of `value`, a unit variant.
pub fn serde_name<T: Serialize + DeserializeOwned>(value: &T) -> &'static str {
    let written = serde_json::to_value(value).expect("a unit variant serialises");
    serde_names::<T>()
        .iter()
        .find(|name| written.as_str() == Some(name))
        .expect("a unit variant serialises to one of its enum's names")
}

/// `FromStr` and `Display` of a unit enum by its serde names, so each name is written once,
/// in the serde attributes: `vapo_io::named_by_serde!(TaskKind, "task");`. Parsing a word
/// that is no name is an [`UnknownName`] naming `what` and every valid name.
#[macro_export]
macro_rules! named_by_serde {
    ($type:ty, $what:literal) => {
        impl ::std::str::FromStr for $type {
            type Err = $crate::config::UnknownName;
            fn from_str(name: &str) -> ::std::result::Result<Self, Self::Err> {
                $crate::config::from_serde_name($what, name)
            }
        }

        impl ::std::fmt::Display for $type {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str($crate::config::serde_name(self))
            }
        }
    };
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

    #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(rename_all = "kebab-case")]
    enum Method {
        Vapo,
        LocalSac,
        ScriptedGrasp,
    }
    crate::named_by_serde!(Method, "agent");

    #[test]
    fn an_enum_parses_and_prints_by_its_serde_names_and_a_wrong_name_lists_them() {
        assert_eq!(
            serde_names::<Method>(),
            ["vapo", "local-sac", "scripted-grasp"]
        );
        assert!(serde_names::<Physics>().is_empty());
        for method in [Method::Vapo, Method::LocalSac, Method::ScriptedGrasp] {
            assert_eq!(method.to_string().parse::<Method>(), Ok(method));
        }
        assert_eq!(Method::LocalSac.to_string(), "local-sac");
        let error = "LocalSac".parse::<Method>().unwrap_err();
        assert_eq!(
            error.to_string(),
            "unknown agent 'LocalSac' (expected vapo, local-sac or scripted-grasp)"
        );
        assert_eq!(one_of(&["cpu", "paper"]), "cpu or paper");
        assert_eq!(one_of(&["cpu"]), "cpu");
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
