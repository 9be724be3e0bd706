//! [`ExperimentConfig`]: every stage's settings, with the `--scale cpu` and `--scale paper`
//! presets. Plain serde structs, so the CLI's `--config FILE` / `--set key=value` layering
//! applies to them (`--set policy.steps=20000`, `--set static_model.run.seed=1`).

use serde::{Deserialize, Serialize};
use vapo_affordance::camera::Camera;
use vapo_affordance::labels::LabelConfig;
use vapo_affordance::model::DeviceChoice;
use vapo_affordance::run::RunConfig;
use vapo_play::recorder::{CollectConfig, Scenes};
use vapo_sim::env::{LiftConfig, TaskKind};
use vapo_sim::scene::SceneKind;

use super::ExperimentError;
use crate::policy_run::PolicyConfig;
use crate::sac::SacConfig;

/// The budget a preset is sized for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// Lift-seen with 2 seeds in a few hours on a 2-core CPU.
    Cpu,
    /// The paper's budget (400k policy steps, 3 seeds), for a machine with a GPU.
    Paper,
}

impl std::str::FromStr for Scale {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(Self::Cpu),
            "paper" => Ok(Self::Paper),
            other => Err(format!("unknown scale '{other}' (expected cpu or paper)")),
        }
    }
}

/// Everything an experiment runs. Policy runs are seeded 0, 1, ..., `seeds - 1`; in
/// `policy.run`, `method`, `seed` and `objects` are set per run by the experiment and
/// `sac.device` is replaced by `device`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Policy seeds per method.
    pub seeds: u64,
    /// Where the affordance models and the policies run.
    pub device: DeviceChoice,
    /// The object sets of the lift claims.
    pub objects: ObjectSets,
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
    /// 12k policy steps, 2 seeds. `Paper`: the same play data and models (already above the
    /// paper's ~100k images), the paper's SAC layout, 400k steps, 3 seeds.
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
        let (seeds, steps, sac, episodes_per_object, attempts) = match scale {
            Scale::Cpu => (2, 12_000, SacConfig::default(), 2, 3),
            Scale::Paper => (3, 400_000, SacConfig::paper(), 5, 5),
        };
        let run = PolicyConfig {
            sac,
            ..PolicyConfig::default()
        };
        Self {
            seeds,
            device: DeviceChoice::Auto,
            objects: ObjectSets {
                seen: "seen".into(),
                unseen: "unseen".into(),
            },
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
        config.env.task = TaskKind::Drawer;
        config.env.action_mode = None;
        // The lift claims' lift settings are not the drawer's.
        config.env.lift = LiftConfig::default();
        config.env.scene = self.drawer.play.collect.env.scene.clone();
        config.env.scene.kind = SceneKind::Drawer;
        config.objects = None;
        config.eval_episodes_per_object = self.drawer.periodic_eval_episodes;
        config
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
        at_least_one("seeds", self.seeds)?;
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
        assert_eq!((paper.seeds, paper.policy.steps), (3, 400_000));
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
