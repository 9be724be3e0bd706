//! The `--config FILE` and `--set key=value` options, layered by [`vapo_io::config`].

use anyhow::{anyhow, Result};
use clap::Args;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::PathBuf;

/// The `--config FILE` and `--set key=value` options every configurable command takes.
#[derive(Args, Debug, Default)]
pub struct ConfigArgs {
    /// Config file (TOML) over the command's defaults; its keys are those of --set.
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
                let value = vapo_io::config::parse_value(value.trim())
                    .map_err(|e| anyhow!("--set {}: {e}", key.trim()))?;
                Ok((key.trim().to_string(), value))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(vapo_io::config::load_onto(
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

#[cfg(test)]
mod tests {
    //! Random extreme values through every numeric key of every command's config: each run
    //! ends in a clean error or a working env, never a panic or a hang.

    use super::ConfigArgs;
    use proptest::prelude::*;
    use serde::Serialize;
    use vapo_affordance::camera::Camera;
    use vapo_affordance::labels::LabelConfig;
    use vapo_affordance::model::DeviceChoice;
    use vapo_affordance::run::RunConfig;
    use vapo_agent::experiment::{ExperimentConfig, Scale};
    use vapo_agent::policy_run::PolicyConfig;
    use vapo_agent::tidy::TidyConfig;
    use vapo_agent::{ActionSpec, ObsSpec, Trainer};
    use vapo_play::recorder::{record_episode, CollectConfig};
    use vapo_sim::control::Action;
    use vapo_sim::env::{Env, EnvConfig};
    use vapo_sim::math::Iso;
    use vapo_sim::scene::SceneKind;

    /// A numeric leaf of a config: its dotted key and, for an array, its length.
    fn numeric_keys(prefix: &str, table: &toml::Table, out: &mut Vec<(String, Option<usize>)>) {
        for (name, value) in table {
            let key = if prefix.is_empty() {
                name.clone()
            } else {
                format!("{prefix}.{name}")
            };
            match value {
                toml::Value::Table(t) => numeric_keys(&key, t, out),
                toml::Value::Integer(_) | toml::Value::Float(_) => out.push((key, None)),
                toml::Value::Array(items)
                    if items.iter().all(|v| v.is_integer() || v.is_float()) =>
                {
                    out.push((key, Some(items.len())))
                }
                _ => {}
            }
        }
    }

    fn keys_of<T: Serialize>(defaults: &T) -> Vec<(String, Option<usize>)> {
        let mut keys = Vec::new();
        numeric_keys("", &toml::Table::try_from(defaults).unwrap(), &mut keys);
        assert!(keys.len() > 5, "found only {keys:?}");
        keys
    }

    const EXTREMES: [&str; 10] = [
        "nan",
        "inf",
        "-inf",
        "-1",
        "0",
        "-9.81",
        "1e300",
        "18446744073709551615",
        "9223372036854775807",
        "2400000",
    ];

    /// The `--set` text of one mutation: a scalar to an extreme, or an array with one element
    /// changed or reversed (min > max).
    fn override_for(
        key: &str,
        len: Option<usize>,
        pick: usize,
        slot: usize,
        defaults: &toml::Table,
    ) -> String {
        let extreme = EXTREMES[pick % EXTREMES.len()];
        let Some(len) = len else {
            return format!("{key}={extreme}");
        };
        let mut items: Vec<String> = lookup(defaults, key)
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.to_string())
            .collect();
        if slot.is_multiple_of(3) {
            items.reverse();
        } else {
            items[slot % len] = extreme.to_string();
        }
        format!("{key}=[{}]", items.join(","))
    }

    fn lookup<'a>(table: &'a toml::Table, key: &str) -> &'a toml::Value {
        let mut parts = key.split('.');
        let mut value = &table[parts.next().unwrap()];
        for part in parts {
            value = &value[part];
        }
        value
    }

    /// Builds, resets and steps an env that validated (the cheap path every command takes).
    fn exercise_env(cfg: EnvConfig) {
        let Ok(mut env) = Env::new(cfg) else { return };
        if env.reset(3).is_err() {
            return;
        }
        for _ in 0..2 {
            let step = env.step(&Action::Absolute {
                tcp: Iso::translation(0.5, 0.0, 0.3),
                close_gripper: true,
            });
            if step.is_err() {
                return;
            }
        }
    }

    fn mutated<T: serde::de::DeserializeOwned + Serialize + Clone>(
        defaults: &T,
        keys: &[(String, Option<usize>)],
        (key_pick, pick, slot): (usize, usize, usize),
    ) -> (String, anyhow::Result<T>) {
        let (key, len) = &keys[key_pick % keys.len()];
        let table = toml::Table::try_from(defaults).unwrap();
        let item = override_for(key, *len, pick, slot, &table);
        let loaded = ConfigArgs {
            config: None,
            overrides: vec![item.clone()],
        }
        .load_onto(defaults.clone());
        (item, loaded)
    }

    /// Whether a validation error, if there is one, names the last part of the key set.
    fn names_field(item: &str, problem: Option<&str>) -> bool {
        let key = item.split('=').next().unwrap_or(item);
        let field = key.rsplit('.').next().unwrap_or(key);
        problem.is_none_or(|p| p.contains(field))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(0), ..ProptestConfig::default() })]

        #[test]
        fn extreme_env_and_collect_settings_give_a_clean_error_or_a_working_run(
            choice in (0usize..1000, 0usize..1000, 0usize..1000)
        ) {
            let defaults = CollectConfig { frames_per_episode: 2, ..CollectConfig::default() };
            let keys = keys_of(&defaults);
            let (item, loaded) = mutated(&defaults, &keys, choice);
            let Ok(cfg) = loaded else { return Ok(()) };
            if cfg.validate().is_err() {
                exercise_env(cfg.env.clone());
                return Ok(());
            }
            // Collection validates the whole config, then records; an env command builds
            // the env alone.
            let env_cfg = cfg.env_config(SceneKind::Tabletop);
            exercise_env(cfg.env.clone());
            if let Ok(mut env) = Env::new(env_cfg) {
                let _ = record_episode(&mut env, &cfg.teleop, cfg.frames_per_episode.min(2), 0, 1);
            }
            prop_assert!(!item.is_empty());
        }

        #[test]
        fn extreme_label_and_training_settings_give_a_clean_error_naming_the_field(
            choice in (0usize..1000, 0usize..1000, 0usize..1000)
        ) {
            let label = LabelConfig::default();
            let (item, loaded) = mutated(&label, &keys_of(&label), choice);
            let problem = loaded.ok().and_then(|cfg| cfg.validate().err()).map(|e| e.to_string());
            prop_assert!(names_field(&item, problem.as_deref()), "{item}: {problem:?}");
            for camera in [Camera::Static, Camera::Gripper] {
                let run = RunConfig::for_camera(camera);
                let (item, loaded) = mutated(&run, &keys_of(&run), choice);
                let problem = loaded.ok().and_then(|cfg| cfg.validate().err()).map(|e| e.to_string());
                prop_assert!(names_field(&item, problem.as_deref()), "{item}: {problem:?}");
            }
        }

        #[test]
        fn extreme_policy_and_tidy_settings_give_a_clean_error_naming_the_field_or_an_agent(
            choice in (0usize..1000, 0usize..1000, 0usize..1000)
        ) {
            let policy = PolicyConfig::default();
            let (item, loaded) = mutated(&policy, &keys_of(&policy), choice);
            if let Ok(cfg) = loaded {
                match cfg.validate() {
                    Err(e) => prop_assert!(names_field(&item, Some(&e.to_string())), "{item}: {e}"),
                    Ok(()) => {
                        // What a run makes before its first step: the env, its step budget,
                        // and the agent with its replay (the paper's observation sizes).
                        exercise_env(cfg.env.clone());
                        prop_assert!(cfg.task.env_max_steps() >= cfg.task.max_policy_steps);
                        let sac = vapo_agent::SacConfig { device: DeviceChoice::Cpu, ..cfg.sac };
                        let obs = ObsSpec { image_channels: 5, state_dim: 7 };
                        let action = ActionSpec { continuous: 4, gripper: true };
                        let _ = Trainer::new(sac, obs, action, cfg.seed);
                    }
                }
            }
            let tidy = TidyConfig::default();
            let (item, loaded) = mutated(&tidy, &keys_of(&tidy), choice);
            let problem = loaded.ok().and_then(|cfg| cfg.validate().err()).map(|e| e.to_string());
            prop_assert!(names_field(&item, problem.as_deref()), "{item}: {problem:?}");
        }

        #[test]
        fn extreme_experiment_settings_give_a_clean_error_naming_the_field(
            choice in (0usize..1000, 0usize..1000, 0usize..1000)
        ) {
            for scale in [Scale::Cpu, Scale::Paper] {
                let experiment = ExperimentConfig::preset(scale);
                let (item, loaded) = mutated(&experiment, &keys_of(&experiment), choice);
                let problem =
                    loaded.ok().and_then(|cfg| cfg.validate().err()).map(|e| e.to_string());
                prop_assert!(names_field(&item, problem.as_deref()), "{item}: {problem:?}");
            }
        }
    }
}
