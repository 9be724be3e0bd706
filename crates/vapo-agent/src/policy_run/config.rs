//! The settings of a policy run ([`PolicyConfig`], the preset and the paper's, what a task
//! implies) and the affordance models it uses ([`Models`]).

use super::*;

/// Everything a run is made of besides its models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    pub method: Method,
    pub seed: u64,
    /// The lift task's objects, of the training scenes and of the periodic evaluation
    /// (`seen`, `unseen`, names, OBJ paths; unset: `seen`). The drawer task takes none: its
    /// target is the handle, and the objects standing beside the cabinet are
    /// `env.scene.objects`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objects: Option<String>,
    /// `task` lift (the scene `tabletop`) or drawer (the scene `drawer`); the action mode is
    /// the task's own (pickup, relative).
    pub env: EnvConfig,
    pub task: TaskConfig,
    pub sac: SacConfig,
    /// A deterministic evaluation after the first episode to end at or past each multiple of
    /// this many env steps, and at step 0.
    pub eval_every_steps: u64,
    /// Episodes of each evaluation with each object as the target (lift), or in all (drawer,
    /// whose one target is the handle).
    pub eval_episodes_per_object: usize,
    /// A checkpoint after the first episode to end at or past each multiple of this many env
    /// steps (counted in steps, not episodes: early episodes last a step or two, and a
    /// checkpoint holds the replay buffer).
    pub checkpoint_every_steps: u64,
}

/// vapo's preset, the settings that measured best on a CPU (docs/agent.md, "The preset"): the
/// paper's, but R_aff paid as a change of potential weighted 20, a twentieth of the training
/// grippers drawn uniformly, and 30-episode periodic evaluations.
impl Default for PolicyConfig {
    fn default() -> Self {
        let mut config = Self::paper();
        config.task.reward.potential = true;
        config.task.reward.lambda_affordance = 20.0;
        config.sac.gripper_epsilon = 0.05;
        config.eval_episodes_per_object = 2;
        config
    }
}

impl PolicyConfig {
    /// The paper's protocol on the lift task: its reward and plain SAC in the CPU layout
    /// ([`SacConfig::default`]; [`SacConfig::paper`] is the paper's own layout), one
    /// evaluation episode per object.
    pub fn paper() -> Self {
        let task = TaskConfig::default();
        let mut env = EnvConfig {
            task: TaskKind::Lift,
            max_steps: task.env_max_steps(),
            ..EnvConfig::default()
        };
        env.render.static_camera = true;
        env.render.gripper_camera = true;
        Self {
            method: Method::Vapo,
            seed: 0,
            objects: None,
            env,
            task,
            sac: SacConfig::default(),
            eval_every_steps: 2000,
            eval_episodes_per_object: 1,
            checkpoint_every_steps: 1000,
        }
    }

    /// These settings on `task`, the one place that says what a task implies: the lift in
    /// the tabletop scene with the pickup action; the drawer in the drawer scene with the
    /// relative action, no object selection and no scripted lift, training from the most
    /// robust centre (its scenes hold objects the static model also finds, and a random pick
    /// among the centres is the handle 29 % of the time, docs/ablations.md), and with a
    /// gripper that settles (one policy step shuts the hand, as the authors' fast fingers do;
    /// the drawer rows of docs/ablations.md), the env's step budget widened to fit it.
    pub fn on_task(mut self, task: TaskKind) -> Self {
        self.env.task = task;
        self.env.action_mode = None;
        match task {
            TaskKind::Drawer => {
                self.env.scene.kind = SceneKind::Drawer;
                self.env.lift = LiftConfig::default();
                self.objects = None;
                self.task.training_target = TrainingTarget::MostRobust;
                self.task.gripper_settles = true;
                self.env.control.slide = true;
                self.env.max_steps = self.env.max_steps.max(self.task.env_max_steps());
            }
            TaskKind::Lift | TaskKind::Play => self.env.scene.kind = SceneKind::Tabletop,
        }
        self
    }

    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field: &'static str, reason: String| Err(AgentError::Config { field, reason });
        self.sac.validate()?;
        if let Err(reason) = self.task.validate() {
            return bad("task", reason);
        }
        // Checked here too, so that a bad env setting is refused before a model is read.
        if let Err(e) = self.env.validate() {
            return bad("env", e.to_string());
        }
        let mode = match self.env.task {
            TaskKind::Lift => ActionMode::Pickup,
            TaskKind::Drawer => ActionMode::Relative,
            TaskKind::Play => {
                return bad(
                    "env.task",
                    "a policy run trains the lift or the drawer task".into(),
                )
            }
        };
        if self.task.gripper_settles && mode != ActionMode::Relative {
            return bad(
                "task.gripper_settles",
                format!(
                    "applies to the relative action (the drawer); the {} policy's {mode} action \
                     closes and lifts in one step",
                    task_name(self.env.task)
                ),
            );
        }
        if self.env.action_mode() != mode {
            return bad(
                "env.action_mode",
                format!(
                    "the {} policy acts with {mode} actions, not {}",
                    task_name(self.env.task),
                    self.env.action_mode()
                ),
            );
        }
        if self.env.task == TaskKind::Drawer {
            if let Some(objects) = &self.objects {
                return bad(
                    "objects",
                    format!(
                        "is {objects:?}, but the drawer task's target is the handle: no object \
                         selection applies (the objects beside the cabinet are \
                         env.scene.objects)"
                    ),
                );
            }
            if self.env.scene.kind != SceneKind::Drawer {
                return bad(
                    "env.scene.kind",
                    "the drawer task needs the drawer scene".into(),
                );
            }
            if self.env.lift != LiftConfig::default() {
                return bad(
                    "env.lift",
                    "lift-only settings: the drawer task has no scripted lift".into(),
                );
            }
        }
        if self.env.task == TaskKind::Lift && self.env.scene.n_objects == 0 {
            return bad(
                "env.scene.n_objects",
                "is 0, but the lift task needs an object in the scene to lift".into(),
            );
        }
        if self.eval_every_steps == 0 {
            return bad("eval_every_steps", "must be at least 1".into());
        }
        if self.eval_episodes_per_object == 0 {
            return bad("eval_episodes_per_object", "must be at least 1".into());
        }
        if self.checkpoint_every_steps == 0 {
            return bad("checkpoint_every_steps", "must be at least 1".into());
        }
        Ok(())
    }

    /// The lift task's object selection (`objects`, unset: seen).
    pub fn lift_objects(&self) -> &str {
        self.objects.as_deref().unwrap_or("seen")
    }
}

/// The task's name on the command line.
pub fn task_name(task: TaskKind) -> &'static str {
    match task {
        TaskKind::Play => "play",
        TaskKind::Lift => "lift",
        TaskKind::Drawer => "drawer",
    }
}

/// The affordance models a run uses (training-run directories of `vapo train-affordance`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Models {
    pub static_model: PathBuf,
    /// VAPO only.
    pub gripper_model: Option<PathBuf>,
}
