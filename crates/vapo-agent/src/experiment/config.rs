//! [`ExperimentConfig`]: every stage's settings, with the `--scale cpu` and `--scale paper`
//! presets. Plain serde structs, so the CLI's `--config FILE` / `--set key=value` layering
//! applies to them (`--set policy.steps=20000`, `--set static_model.run.seed=1`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use vapo_affordance::camera::Camera;
use vapo_affordance::labels::LabelConfig;
use vapo_affordance::model::DeviceChoice;
use vapo_affordance::run::RunConfig;
use vapo_play::recorder::{CollectConfig, Scenes};
use vapo_sim::env::TaskKind;

use super::ExperimentError;
use crate::policy_run::PolicyConfig;
use crate::sac::SacConfig;

/// The budget a preset is sized for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// vapo's preset: 5 seeds of 30 000 steps, a claim's 10 runs in a few hours on 2 cores.
    Cpu,
    /// The paper's budget (400k policy steps, 3 seeds), for a machine with a GPU.
    Paper,
}

vapo_io::named_by_serde!(Scale, "scale");

/// The policy seeds of each method: a count `K` (seeds 0 to K - 1), a half-open range
/// `"A..B"` (A to B - 1), an inclusive one `"A..=B"`, a list `"3,5,8"` or, in TOML, an array.
/// Written out as the array.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "SeedsSpec", into = "Vec<u64>")]
pub struct Seeds(Vec<u64>);

/// How a user may write [`Seeds`].
#[derive(Deserialize)]
#[serde(untagged)]
enum SeedsSpec {
    Count(u64),
    List(Vec<u64>),
    Text(String),
}

/// No experiment trains more policies per method than this.
const MAX_SEEDS: usize = 1000;

impl Seeds {
    /// Seeds 0 to `count - 1`.
    pub fn count(count: u64) -> Result<Self, String> {
        if count > MAX_SEEDS as u64 {
            return Err(format!("{count} seeds; at most {MAX_SEEDS}"));
        }
        Self::checked((0..count).collect())
    }

    /// The one seed `seed`.
    pub fn one(seed: u64) -> Self {
        Self(vec![seed])
    }

    pub fn as_slice(&self) -> &[u64] {
        &self.0
    }

    fn checked(seeds: Vec<u64>) -> Result<Self, String> {
        if seeds.is_empty() {
            return Err("no seed: give a count, a range A..B, or a list".into());
        }
        if seeds.len() > MAX_SEEDS {
            return Err(format!("{} seeds; at most {MAX_SEEDS}", seeds.len()));
        }
        let mut sorted = seeds.clone();
        sorted.sort_unstable();
        if let Some(pair) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("seed {} is given twice", pair[0]));
        }
        Ok(Self(seeds))
    }
}

impl std::str::FromStr for Seeds {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let number = |s: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| format!("'{}' in '{text}' is not a seed (a whole number)", s.trim()))
        };
        let too_many = || format!("'{text}' spans more than {MAX_SEEDS} seeds");
        if let Some((start, end)) = text.split_once("..") {
            let start = number(start)?;
            let end = match end.strip_prefix('=') {
                Some(last) => number(last)?.checked_add(1).ok_or_else(too_many)?,
                None => number(end)?,
            };
            if end.saturating_sub(start) > MAX_SEEDS as u64 {
                return Err(too_many());
            }
            return Self::checked((start..end).collect());
        }
        if text.contains(',') {
            return Self::checked(text.split(',').map(number).collect::<Result<_, _>>()?);
        }
        Self::count(number(text)?)
    }
}

impl TryFrom<SeedsSpec> for Seeds {
    type Error = String;
    fn try_from(spec: SeedsSpec) -> Result<Self, String> {
        match spec {
            SeedsSpec::Count(count) => Self::count(count),
            SeedsSpec::List(seeds) => Self::checked(seeds),
            SeedsSpec::Text(text) => text.parse(),
        }
    }
}

impl From<Seeds> for Vec<u64> {
    fn from(seeds: Seeds) -> Self {
        seeds.0
    }
}

impl std::fmt::Display for Seeds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let seeds = &self.0;
        let contiguous = seeds.windows(2).all(|w| w[1] == w[0] + 1);
        match seeds.as_slice() {
            [one] => write!(f, "{one}"),
            [first, .., last] if contiguous => write!(f, "{first} to {last}"),
            _ => {
                let text: Vec<String> = seeds.iter().map(u64::to_string).collect();
                write!(f, "{}", text.join(", "))
            }
        }
    }
}

/// Everything an experiment runs. In `policy.run`, `method`, `seed` and `objects` are set per
/// run by the experiment and `sac.device` is replaced by `device`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The policy seeds of each method (both methods train on the same seeds, so each pair
    /// sees the same training scenes and the same evaluation scenes).
    pub seeds: Seeds,
    /// Where the affordance models and the policies run.
    pub device: DeviceChoice,
    /// The object sets of the lift claims.
    pub objects: ObjectSets,
    /// Affordance models trained elsewhere for the lift claims (`vapo train-affordance` run
    /// folders); unset, the experiment makes its own from `play`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_models: Option<GivenModels>,
    /// Tabletop play for the affordance models of the lift claims.
    pub play: PlayStage,
    pub labels: LabelConfig,
    pub static_model: ModelStage,
    pub gripper_model: ModelStage,
    pub policy: PolicyStage,
    /// The evaluation of each trained policy on its own object set.
    pub evaluation: EvaluationStage,
    pub zero_shot: ZeroShotStage,
    pub drawer: DrawerStage,
}

/// Object selections (`seen`, `unseen`, names, OBJ paths).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSets {
    /// Lift-seen trains and evaluates on these; the play data shows them.
    pub seen: String,
    /// Lift-unseen trains and evaluates on these, and zero-shot evaluates on them: objects the
    /// affordance models never saw.
    pub unseen: String,
}

/// A static and a gripper affordance model, each a trained `vapo train-affordance` run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GivenModels {
    pub static_model: PathBuf,
    pub gripper_model: PathBuf,
}

/// One `vapo collect`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlayStage {
    pub episodes: usize,
    pub seed: u64,
    pub collect: CollectConfig,
}

/// One `vapo train-affordance`: `epochs` epochs of `run`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelStage {
    pub epochs: usize,
    pub run: RunConfig,
}

/// The policy runs: each method and seed trains `steps` env steps of `run`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyStage {
    pub steps: u64,
    pub run: PolicyConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationStage {
    /// Deterministic episodes with each object as the target.
    pub episodes_per_object: usize,
    pub seed: u64,
}

/// The lift-seen policies on objects no stage trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZeroShotStage {
    /// Attempts per object: an object counts as lifted when one of them succeeds (the
    /// paper's count).
    pub attempts: usize,
    pub seed: u64,
    /// Comma-separated OBJ meshes a user brings (`PATH.obj` or `PATH.obj@SCALE`), evaluated
    /// beside `objects.unseen`; empty for none.
    pub meshes: String,
}

/// The drawer claim: its own play data and models, then the policies on the drawer task in
/// the play's scenes (`play.collect.env.scene`); `policy.run` gives the rest of their
/// settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrawerStage {
    pub play: PlayStage,
    pub steps: u64,
    /// Episodes of each periodic evaluation during training (the authors' drawer test runs
    /// 10).
    #[serde(default = "DrawerStage::default_periodic_eval_episodes")]
    pub periodic_eval_episodes: usize,
    /// Final evaluation episodes per policy (the paper's 100).
    pub evaluation_episodes: usize,
}

impl DrawerStage {
    fn default_periodic_eval_episodes() -> usize {
        10
    }
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self::preset(Scale::Cpu)
    }
}

impl ExperimentConfig {
    /// The preset of a scale. `Cpu`: the affordance recipe of docs/affordance.md (C-decay4),
    /// the policy preset ([`PolicyConfig::default`]), 30k policy steps, 5 seeds, 90 final
    /// episodes. `Paper`: the same play data and models (already above the paper's ~100k
    /// images), the paper's protocol and SAC layout, 400k steps, 3 seeds.
    pub fn preset(scale: Scale) -> Self {
        let play = |scenes, seed| {
            let mut collect = CollectConfig {
                scenes,
                frames_per_episode: 1800,
                ..CollectConfig::default()
            };
            collect.env.scene.objects = "seen".into();
            PlayStage {
                episodes: 480,
                seed,
                collect,
            }
        };
        let mut static_run = RunConfig::for_camera(Camera::Static);
        static_run.read_frame_stride = 6;
        static_run.training_frame_stride = 12;
        static_run.learning_rate_decay_epochs = 4;
        let mut gripper_run = RunConfig::for_camera(Camera::Gripper);
        // 144k gripper frames of C's 864k fit in memory beside everything else; a quarter of
        // them per epoch keeps an epoch near the static model's.
        gripper_run.read_frame_stride = 6;
        gripper_run.training_frame_stride = 4;
        gripper_run.learning_rate_decay_epochs = 6;
        let (seeds, steps, run, episodes_per_object, attempts) = match scale {
            Scale::Cpu => (5, 30_000, PolicyConfig::default(), 6, 3),
            Scale::Paper => {
                let mut run = PolicyConfig::paper();
                run.sac = SacConfig::paper();
                (3, 400_000, run, 5, 5)
            }
        };
        Self {
            seeds: Seeds::count(seeds).expect("a preset's seed count is small"),
            device: DeviceChoice::Auto,
            objects: ObjectSets {
                seen: "seen".into(),
                unseen: "unseen".into(),
            },
            lift_models: None,
            play: play(Scenes::Tabletop, 11_000),
            labels: LabelConfig::default(),
            static_model: ModelStage {
                epochs: 4,
                run: static_run,
            },
            gripper_model: ModelStage {
                epochs: 6,
                run: gripper_run,
            },
            policy: PolicyStage { steps, run },
            evaluation: EvaluationStage {
                episodes_per_object,
                seed: 1000,
            },
            zero_shot: ZeroShotStage {
                attempts,
                seed: 2000,
                meshes: String::new(),
            },
            drawer: DrawerStage {
                play: play(Scenes::Drawer, 12_000),
                steps,
                periodic_eval_episodes: DrawerStage::default_periodic_eval_episodes(),
                evaluation_episodes: 100,
            },
        }
    }

    /// The drawer claim's policy runs (before the method and seed): `policy.run` on the drawer
    /// task, in the scenes the drawer models learnt from (the same cabinet and objects beside
    /// it), each periodic evaluation `drawer.periodic_eval_episodes` episodes.
    pub fn drawer_policy(&self) -> PolicyConfig {
        let mut config = self.policy.run.clone();
        config.env.scene = self.drawer.play.collect.env.scene.clone();
        config.eval_episodes_per_object = self.drawer.periodic_eval_episodes;
        config.on_task(TaskKind::Drawer)
    }

    /// Checks every stage's settings; the error names the field by its `--set` key.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |field: &str, reason: String| {
            Err(ExperimentError::Config {
                field: field.to_string(),
                reason,
            })
        };
        let at_least_one = |field: &str, value: u64| {
            if value == 0 {
                bad(field, "must be at least 1".into())
            } else {
                Ok(())
            }
        };
        for (name, selection) in [
            ("objects.seen", &self.objects.seen),
            ("objects.unseen", &self.objects.unseen),
        ] {
            if let Err(e) = vapo_sim::objects::select(selection) {
                return bad(name, e.to_string());
            }
        }
        if !self.zero_shot.meshes.trim().is_empty() {
            if let Err(e) = vapo_sim::objects::select(&self.zero_shot.meshes) {
                return bad("zero_shot.meshes", e.to_string());
            }
        }
        for (name, play) in [("play", &self.play), ("drawer.play", &self.drawer.play)] {
            if play.episodes < 2 {
                return bad(
                    &format!("{name}.episodes"),
                    format!("labels split by episode: at least 2, got {}", play.episodes),
                );
            }
            if let Err(e) = play.collect.validate() {
                return bad(&format!("{name}.collect"), e.to_string());
            }
        }
        if let Err(e) = self.labels.validate() {
            return bad("labels", e.to_string());
        }
        for (name, stage, camera) in [
            ("static_model", &self.static_model, Camera::Static),
            ("gripper_model", &self.gripper_model, Camera::Gripper),
        ] {
            at_least_one(&format!("{name}.epochs"), stage.epochs as u64)?;
            if stage.run.model.camera != camera {
                return bad(
                    &format!("{name}.run.model.camera"),
                    format!("must be {camera}, got {}", stage.run.model.camera),
                );
            }
            if let Err(e) = stage.run.validate() {
                return bad(&format!("{name}.run"), e.to_string());
            }
        }
        at_least_one("policy.steps", self.policy.steps)?;
        if let Err(e) = self.policy.run.validate() {
            return bad("policy.run", e.to_string());
        }
        at_least_one(
            "evaluation.episodes_per_object",
            self.evaluation.episodes_per_object as u64,
        )?;
        at_least_one("zero_shot.attempts", self.zero_shot.attempts as u64)?;
        at_least_one("drawer.steps", self.drawer.steps)?;
        at_least_one(
            "drawer.periodic_eval_episodes",
            self.drawer.periodic_eval_episodes as u64,
        )?;
        if let Err(e) = self.drawer_policy().validate() {
            return bad("policy.run (on the drawer task)", e.to_string());
        }
        at_least_one(
            "drawer.evaluation_episodes",
            self.drawer.evaluation_episodes as u64,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_presets_validate_and_the_cpu_preset_is_the_documented_recipe() {
        for scale in [Scale::Cpu, Scale::Paper] {
            ExperimentConfig::preset(scale).validate().unwrap();
        }
        let cpu = ExperimentConfig::default();
        assert_eq!((cpu.play.episodes, cpu.play.seed), (480, 11_000));
        assert_eq!(cpu.play.collect.frames_per_episode, 1800);
        let run = &cpu.static_model.run;
        assert_eq!(
            (
                run.read_frame_stride,
                run.training_frame_stride,
                run.learning_rate_decay_epochs
            ),
            (6, 12, 4)
        );
        let paper = ExperimentConfig::preset(Scale::Paper);
        assert_eq!(paper.seeds.as_slice(), [0, 1, 2]);
        assert_eq!(paper.policy.steps, 400_000);
    }

    #[test]
    fn seeds_are_a_count_a_range_or_a_list_and_bad_ones_are_refused() {
        let seeds = |text: &str| text.parse::<Seeds>().map(|s| s.as_slice().to_vec());
        assert_eq!(seeds("3").unwrap(), [0, 1, 2]);
        assert_eq!(seeds("2..5").unwrap(), [2, 3, 4]);
        assert_eq!(seeds("2..=5").unwrap(), [2, 3, 4, 5]);
        assert_eq!(seeds("7, 3,11").unwrap(), [7, 3, 11]);
        for (bad, says) in [
            ("0", "no seed"),
            ("5..5", "no seed"),
            ("9..2", "no seed"),
            ("1,2,1", "seed 1 is given twice"),
            ("a..3", "'a'"),
            ("0..100000000000", "more than 1000"),
            ("0..=18446744073709551615", "more than 1000"),
            ("-1", "'-1'"),
        ] {
            let err = seeds(bad).unwrap_err();
            assert!(err.contains(says), "{bad}: {err}");
        }
        // TOML takes the same forms, and the array it writes reads back.
        #[derive(Deserialize, Serialize)]
        struct File {
            seeds: Seeds,
        }
        for (toml_text, expected) in [
            ("seeds = 2", vec![0, 1]),
            ("seeds = \"10..12\"", vec![10, 11]),
            ("seeds = [4, 6]", vec![4, 6]),
        ] {
            let file: File = toml::from_str(toml_text).unwrap();
            assert_eq!(file.seeds.as_slice(), expected);
            let again: File = toml::from_str(&toml::to_string(&file).unwrap()).unwrap();
            assert_eq!(again.seeds, file.seeds);
        }
        assert!(toml::from_str::<File>("seeds = [1, 1]").is_err());
        assert_eq!("10..15".parse::<Seeds>().unwrap().to_string(), "10 to 14");
        assert_eq!("4,6".parse::<Seeds>().unwrap().to_string(), "4, 6");
    }

    #[test]
    fn an_invalid_setting_is_named_by_its_key() {
        let mut config = ExperimentConfig::default();
        config.gripper_model.run.model.camera = Camera::Static;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("gripper_model.run.model.camera"), "{err}");
        let mut config = ExperimentConfig::default();
        config.play.episodes = 1;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("play.episodes"), "{err}");
        let mut config = ExperimentConfig::default();
        config.objects.unseen = "no_such_object".into();
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("objects.unseen"), "{err}");
    }
}
