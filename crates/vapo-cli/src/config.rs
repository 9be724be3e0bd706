//! The `--config FILE` and `--set key=value` options, layered by [`vapo_sim::config`].

use anyhow::{anyhow, Result};
use clap::Args;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::PathBuf;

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
        self.load_onto(T::default())
    }

    /// `base`, then the file, then the overrides.
    pub fn load_onto<T: DeserializeOwned + Serialize>(&self, base: T) -> Result<T> {
        let overrides = self
            .overrides
            .iter()
            .map(|item| {
                let (key, value) = item
                    .split_once('=')
                    .ok_or_else(|| anyhow!("--set expects key=value, got '{item}'"))?;
                Ok((
                    key.trim().to_string(),
                    vapo_sim::config::parse_value(value.trim()),
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(vapo_sim::config::load_onto(
            base,
            self.config.as_deref(),
            &overrides,
            "--set",
        )?)
    }

    /// Whether a file or any override was given.
    pub fn is_set(&self) -> bool {
        self.config.is_some() || !self.overrides.is_empty()
    }
}
