//! Soft Actor-Critic with a hybrid action, readable top to bottom as CleanRL's
//! sac_continuous_action.py: [`Sac::update`] is the whole algorithm.
//!
//! The gripper head gets its gradient from the critic through an exact expectation over its two
//! values: every place SAC uses `Q(s, a) - alpha log pi(a | s)` at a sampled action sums it over
//! open and close, weighted by the head's probabilities, with the continuous part sampled
//! (reparameterised) once. The authors' code argmaxes the Gumbel sample there, which leaves the
//! head no gradient from Q; an expectation over two values costs one more critic-trunk pass
//! and has no sampling noise or temperature, where a straight-through Gumbel-softmax is biased.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{nn, Device, Kind, Tensor};
use vapo_affordance::model::DeviceChoice;
use vapo_nn::optim::{Adam, AdamSettings};

use crate::buffer::Batch;
use crate::nets::{self, Actor, Encoder, PolicyHeads, TrunkShape, TwinCritic};
use crate::obs::{ActionSpec, Gripper, HybridAction, ObsSpec, ObsTensors, Observation};
use crate::rng::{restore_rng, rng_state};
use crate::AgentError;

/// Where the image encoders are (no difference without images).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncoderLayout {
    /// The paper's: the actor, each critic and each target critic have their own encoder.
    Separate,
    /// SAC-AE / DrQ-v2: one encoder, trained by the critic loss; the actor reads its features
    /// detached, and the target critics read its features of s' (no target encoder). Each
    /// update encodes s once with gradient and s' once without.
    Shared,
}

/// The largest replay capacity, in transitions.
pub const MAX_BUFFER_SIZE: usize = 10_000_000;
/// The most weights `hidden_dim² × layers` of one D2RL trunk (256 MiB of f32).
const MAX_TRUNK_WEIGHTS: usize = 1 << 26;

/// SAC's settings. Defaults are the paper's and the authors' code's, except the CPU layout:
/// one shared encoder, trunks of 128, batch 64 and an update every second step, a step 0.25x
/// the cost of the paper's widths on a CPU core, learning as fast per step within the seeds'
/// spread (docs/agent.md, "Cost of a step"). [`SacConfig::paper`] has the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Discount.
    pub gamma: f64,
    /// Polyak factor of the target critics.
    pub tau: f64,
    pub actor_learning_rate: f64,
    pub critic_learning_rate: f64,
    pub alpha_learning_rate: f64,
    /// The entropy temperature's start (log alpha starts at its log).
    pub initial_alpha: f64,
    /// Target entropy; absent: -|A| (the gripper counts as one dimension).
    pub target_entropy: Option<f64>,
    pub batch_size: usize,
    /// Replay capacity in transitions.
    pub buffer_size: usize,
    /// Env steps of uniform random actions before the first update.
    pub learning_starts: u64,
    /// Gradient steps per round of updates once learning has started.
    pub gradient_steps: usize,
    /// Env steps between rounds of updates (Stable-Baselines3's `train_freq` in steps): 1
    /// updates after every step, 2 after every second one, halving the updates per step.
    pub update_every: u64,
    /// D2RL trunk width and depth (actor and each critic).
    pub hidden_dim: usize,
    pub layers: usize,
    /// Image features from the encoder.
    pub latent_dim: usize,
    pub encoder: EncoderLayout,
    /// Random-shift augmentation of sampled images (pixels of edge padding; 0 for none).
    pub shift_px: usize,
    /// Probability that a training action's gripper value is drawn uniformly instead of from
    /// the policy. One temperature serves the continuous and the gripper parts, so the
    /// gripper's entropy can collapse while the continuous part carries the target entropy;
    /// this keeps closing tried (epsilon-greedy on the discrete head, behaviour only: the
    /// updates are SAC's). 0 is plain SAC.
    pub gripper_epsilon: f64,
    pub device: DeviceChoice,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            tau: 0.005,
            actor_learning_rate: 3e-4,
            critic_learning_rate: 3e-4,
            alpha_learning_rate: 3e-4,
            initial_alpha: 0.01,
            target_entropy: None,
            batch_size: 64,
            buffer_size: 100_000,
            learning_starts: 1000,
            gradient_steps: 1,
            update_every: 2,
            hidden_dim: 128,
            layers: 4,
            latent_dim: 16,
            encoder: EncoderLayout::Shared,
            shift_px: 4,
            gripper_epsilon: 0.0,
            device: DeviceChoice::Auto,
        }
    }
}

impl SacConfig {
    /// The paper's layout: separate encoders, trunks of 256, batch 256, an update every
    /// step, no augmentation of the depth and mask (the authors crop RGB only; here no shift).
    pub fn paper() -> Self {
        Self {
            batch_size: 256,
            hidden_dim: 256,
            update_every: 1,
            encoder: EncoderLayout::Separate,
            shift_px: 0,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field: &'static str, reason: String| Err(AgentError::Config { field, reason });
        for (field, value) in [
            ("gamma", self.gamma),
            ("tau", self.tau),
            ("gripper_epsilon", self.gripper_epsilon),
        ] {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return bad(field, format!("must be in [0, 1], got {value}"));
            }
        }
        for (field, value) in [
            ("actor_learning_rate", self.actor_learning_rate),
            ("critic_learning_rate", self.critic_learning_rate),
            ("alpha_learning_rate", self.alpha_learning_rate),
            ("initial_alpha", self.initial_alpha),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, format!("must be finite and positive, got {value}"));
            }
        }
        if let Some(entropy) = self.target_entropy.filter(|e| !e.is_finite()) {
            return bad("target_entropy", format!("must be finite, got {entropy}"));
        }
        // The upper bounds keep the networks and the replay within a machine's memory.
        for (field, value, most) in [
            ("batch_size", self.batch_size, 1 << 16),
            ("buffer_size", self.buffer_size, MAX_BUFFER_SIZE),
            ("gradient_steps", self.gradient_steps, 1000),
            ("hidden_dim", self.hidden_dim, 1 << 13),
            ("layers", self.layers, 64),
            ("latent_dim", self.latent_dim, 1 << 12),
            (
                "update_every",
                usize::try_from(self.update_every).unwrap_or(usize::MAX),
                1000,
            ),
        ] {
            if !(1..=most).contains(&value) {
                return bad(field, format!("must be in 1..={most}, got {value}"));
            }
        }
        let trunk = self.hidden_dim * self.hidden_dim * self.layers;
        if trunk > MAX_TRUNK_WEIGHTS {
            return bad(
                "hidden_dim",
                format!(
                    "hidden_dim² × layers is {trunk}, above {MAX_TRUNK_WEIGHTS}: each of the \
                     five trunks would hold {:.1} GiB of weights",
                    trunk as f64 * 4.0 / f64::from(1 << 30)
                ),
            );
        }
        if self.shift_px >= crate::obs::IMAGE_SIZE {
            return bad(
                "shift_px",
                format!("must be below 64, got {}", self.shift_px),
            );
        }
        Ok(())
    }

    fn trunk(&self) -> TrunkShape {
        TrunkShape {
            hidden: self.hidden_dim,
            layers: self.layers,
        }
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    pub critic: f64,
    pub actor: f64,
    pub alpha_loss: f64,
    /// alpha after the update.
    pub alpha: f64,
    /// Mean Q1 of the batch's actions.
    pub q: f64,
    /// Estimated policy entropy, -E[log pi].
    pub entropy: f64,
}

/// The parts of one update, in the order [`Sac::update_marked`] ends them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UpdatePart {
    /// The critic's encoder on s, with gradient (the shared layout; both critics' encoders
    /// in the paper's).
    Encoder,
    /// The TD target without gradient: s' encoded, the actor's sample at s', the target
    /// critics.
    Target,
    /// Q1 and Q2 at the batch's actions and the critic loss.
    CriticForward,
    /// Its backward pass, through the trunks and the encoder.
    CriticBackward,
    CriticAdam,
    /// The actor's trunk and heads, its sample and the frozen critic at it (both gripper
    /// values).
    ActorForward,
    ActorBackward,
    ActorAdam,
    /// The temperature's loss, backward and Adam step.
    Alpha,
    /// The target critics' Polyak step.
    Polyak,
}

impl UpdatePart {
    pub const ALL: [UpdatePart; 10] = [
        UpdatePart::Encoder,
        UpdatePart::Target,
        UpdatePart::CriticForward,
        UpdatePart::CriticBackward,
        UpdatePart::CriticAdam,
        UpdatePart::ActorForward,
        UpdatePart::ActorBackward,
        UpdatePart::ActorAdam,
        UpdatePart::Alpha,
        UpdatePart::Polyak,
    ];
}

/// The architecture a checkpoint must match, stored beside its tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Architecture {
    obs: ObsSpec,
    action: ActionSpec,
    encoder: EncoderLayout,
    hidden_dim: usize,
    layers: usize,
    latent_dim: usize,
}

/// A policy sample for a batch: the squashed continuous action, its log-probability, and the
/// gripper head's log-probabilities.
struct PolicySample {
    action: Tensor,
    log_prob: Tensor,
    gripper_log_probs: Option<Tensor>,
}

/// The SAC agent: networks, optimisers, temperature and its generator.
#[derive(Debug)]
pub struct Sac {
    config: SacConfig,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    device: Device,
    actor_vs: nn::VarStore,
    critic_vs: nn::VarStore,
    target_vs: nn::VarStore,
    alpha_vs: nn::VarStore,
    actor: Actor,
    critic: TwinCritic,
    target: TwinCritic,
    log_alpha: Tensor,
    actor_optimizer: Adam,
    critic_optimizer: Adam,
    alpha_optimizer: Adam,
    target_entropy: f64,
    /// Draws the policy's noise (acting and updates) and the warm-up actions.
    rng: ChaCha8Rng,
    updates: u64,
}

impl Sac {
    /// A fresh agent whose weights and noise all follow `seed`.
    pub fn new(
        config: SacConfig,
        obs_spec: ObsSpec,
        action_spec: ActionSpec,
        seed: u64,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        if action_spec.continuous == 0 {
            return Err(AgentError::Config {
                field: "action",
                reason: "needs at least one continuous dimension".into(),
            });
        }
        let device = config.device.resolve()?;
        let trunk = config.trunk();
        let images = obs_spec.has_images();
        let feature_dim = obs_spec.state_dim + if images { config.latent_dim } else { 0 };
        let critic_in = feature_dim + action_spec.dim();
        let encoder =
            |path: nn::Path| Encoder::new(&path, obs_spec.image_channels, config.latent_dim);
        let critic_encoders = |vs: &nn::VarStore, target: bool| -> Vec<Encoder> {
            match (images, config.encoder, target) {
                (false, ..) | (true, EncoderLayout::Shared, true) => vec![],
                (true, EncoderLayout::Shared, false) => vec![encoder(vs.root() / "encoder")],
                (true, EncoderLayout::Separate, _) => vec![
                    encoder(vs.root() / "q1_encoder"),
                    encoder(vs.root() / "q2_encoder"),
                ],
            }
        };
        let actor_vs = nn::VarStore::new(device);
        let actor_encoder = (images && config.encoder == EncoderLayout::Separate)
            .then(|| encoder(actor_vs.root() / "encoder"));
        let actor = Actor::new(
            &actor_vs.root(),
            actor_encoder,
            feature_dim,
            &trunk,
            action_spec.continuous,
            action_spec.gripper,
        );
        let critic_vs = nn::VarStore::new(device);
        let critic = TwinCritic::new(
            &critic_vs.root(),
            critic_encoders(&critic_vs, false),
            critic_in,
            &trunk,
        );
        let mut target_vs = nn::VarStore::new(device);
        let target = TwinCritic::new(
            &target_vs.root(),
            critic_encoders(&target_vs, true),
            critic_in,
            &trunk,
        );
        let alpha_vs = nn::VarStore::new(device);
        let log_alpha = alpha_vs.root().var(
            "log_alpha",
            &[1],
            nn::Init::Const(config.initial_alpha.ln()),
        );
        let mut init_rng = ChaCha8Rng::seed_from_u64(seed);
        nets::initialise(&actor_vs, &mut init_rng);
        nets::initialise(&critic_vs, &mut init_rng);
        nets::polyak(&target_vs, &critic_vs, 1.0);
        target_vs.freeze();
        let adam = |vs: &nn::VarStore, learning_rate| {
            Adam::for_var_store(
                vs,
                AdamSettings {
                    learning_rate,
                    weight_decay: 0.0,
                },
            )
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        Ok(Self {
            actor_optimizer: adam(&actor_vs, config.actor_learning_rate),
            critic_optimizer: adam(&critic_vs, config.critic_learning_rate),
            alpha_optimizer: adam(&alpha_vs, config.alpha_learning_rate),
            target_entropy: config.target_entropy.unwrap_or(-(action_spec.dim() as f64)),
            config,
            obs_spec,
            action_spec,
            device,
            actor_vs,
            critic_vs,
            target_vs,
            alpha_vs,
            actor,
            critic,
            target,
            log_alpha,
            rng,
            updates: 0,
        })
    }

    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    pub fn obs_spec(&self) -> &ObsSpec {
        &self.obs_spec
    }

    pub fn action_spec(&self) -> &ActionSpec {
        &self.action_spec
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// Gradient steps taken.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    pub fn alpha(&self) -> f64 {
        self.log_alpha.exp().double_value(&[0])
    }

    /// Standard normal noise of `shape` from the agent's generator.
    fn normal(&mut self, shape: [i64; 2]) -> Tensor {
        let values: Vec<f32> = (0..shape[0] * shape[1])
            .map(|_| self.rng.sample(StandardNormal))
            .collect();
        Tensor::from_slice(&values)
            .view(shape)
            .to_device(self.device)
    }

    /// Reparameterised sample of the squashed Gaussian, log-probability with the tanh
    /// correction log(1 - tanh(u)^2 + 1e-6).
    fn sample(&mut self, heads: PolicyHeads) -> PolicySample {
        let noise = self.normal([heads.mean.size()[0], heads.mean.size()[1]]);
        let pre_tanh = &heads.mean + heads.log_std.exp() * &noise;
        let action = pre_tanh.tanh();
        let gaussian =
            noise.square() * -0.5 - &heads.log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let log_prob = (gaussian - (-action.square() + 1.0 + 1e-6).log()).sum_dim_intlist(
            1,
            true,
            Kind::Float,
        );
        PolicySample {
            action,
            log_prob,
            gripper_log_probs: heads.gripper_log_probs,
        }
    }

    /// The actor's features: its own encoder's, or the critic's (detached) in the shared layout.
    fn actor_features(&self, obs: &ObsTensors, critic_features: Option<&[Tensor; 2]>) -> Tensor {
        match (&self.actor.encoder, critic_features) {
            (Some(encoder), _) => nets::features(Some(encoder), obs),
            (None, Some(critic)) => critic[0].detach(),
            (None, None) => obs.state.shallow_clone(),
        }
    }

    /// min(Q1, Q2) at the sampled action for each gripper value (`[B, 2]`: open, close), or
    /// at the continuous action alone (`[B, 1]`).
    fn min_q(critic: &TwinCritic, features: &[Tensor; 2], sample: &PolicySample) -> Tensor {
        let q_at = |gripper: Option<f64>| {
            let action = match gripper {
                Some(value) => Tensor::cat(
                    &[
                        sample.action.shallow_clone(),
                        sample.action.ones_like().narrow(1, 0, 1) * value,
                    ],
                    1,
                ),
                None => sample.action.shallow_clone(),
            };
            let [q1, q2] = critic.q_values(features, &action);
            q1.minimum(&q2)
        };
        match sample.gripper_log_probs {
            Some(_) => Tensor::cat(
                &[
                    q_at(Some(Gripper::Open.signed() as f64)),
                    q_at(Some(Gripper::Close.signed() as f64)),
                ],
                1,
            ),
            None => q_at(None),
        }
    }

    /// E over the gripper of `min Q - alpha log pi`, `[B, 1]`.
    fn soft_value(min_q: &Tensor, sample: &PolicySample, alpha: &Tensor) -> Tensor {
        match &sample.gripper_log_probs {
            Some(log_probs) => (log_probs.exp() * (min_q - alpha * (&sample.log_prob + log_probs)))
                .sum_dim_intlist(1, true, Kind::Float),
            None => min_q - alpha * &sample.log_prob,
        }
    }

    /// E over the gripper of log pi (the continuous log-probability plus the head's), `[B, 1]`.
    fn expected_log_prob(sample: &PolicySample) -> Tensor {
        match &sample.gripper_log_probs {
            Some(log_probs) => {
                &sample.log_prob
                    + (log_probs.exp() * log_probs).sum_dim_intlist(1, true, Kind::Float)
            }
            None => sample.log_prob.shallow_clone(),
        }
    }

    /// One gradient step of the critics, the actor and the temperature, then the Polyak
    /// update of the target critics.
    pub fn update(&mut self, batch: &Batch) -> Losses {
        self.update_marked(batch, &mut |_| {})
    }

    /// [`update`](Self::update), calling `mark` as each of its parts ends (`vapo bench nn`
    /// times the parts apart; on the CPU every tensor operation has finished when it returns).
    pub fn update_marked(&mut self, batch: &Batch, mark: &mut dyn FnMut(UpdatePart)) -> Losses {
        let alpha = self.log_alpha.exp().detach();

        // Critic: y = r + gamma (1 - terminated) E_g[min Q'(s', a') - alpha log pi(a' | s')].
        let features = self.critic.features(&batch.obs);
        mark(UpdatePart::Encoder);
        let target = tch::no_grad(|| {
            let online_next =
                (!self.target.has_encoders()).then(|| self.critic.features(&batch.next_obs));
            let next_heads = self
                .actor
                .heads(&self.actor_features(&batch.next_obs, online_next.as_ref()));
            let next = self.sample(next_heads);
            let target_features = match online_next {
                Some(online) => online,
                None => self.target.features(&batch.next_obs),
            };
            let next_value = Self::soft_value(
                &Self::min_q(&self.target, &target_features, &next),
                &next,
                &alpha,
            );
            &batch.reward + (1.0 - &batch.terminated) * self.config.gamma * next_value
        });
        mark(UpdatePart::Target);
        let [q1, q2] = self.critic.q_values(&features, &batch.action);
        let critic_loss =
            q1.mse_loss(&target, tch::Reduction::Mean) + q2.mse_loss(&target, tch::Reduction::Mean);
        mark(UpdatePart::CriticForward);
        self.critic_optimizer.zero_grad();
        critic_loss.backward();
        mark(UpdatePart::CriticBackward);
        self.critic_optimizer.step();
        mark(UpdatePart::CriticAdam);

        // Actor: maximise E_g[min Q(s, a) - alpha log pi(a | s)] through the reparameterised
        // continuous sample and the gripper probabilities. The critic is frozen: its
        // gradients would be discarded, and its features need none (the paper's layout encodes
        // s again with the stepped critic encoders, without gradient).
        self.critic_vs.freeze();
        let critic_features = match self.actor.encoder {
            Some(_) => tch::no_grad(|| self.critic.features(&batch.obs)),
            None => [features[0].detach(), features[1].detach()],
        };
        let heads = self
            .actor
            .heads(&self.actor_features(&batch.obs, Some(&features)));
        let sample = self.sample(heads);
        let actor_loss = -Self::soft_value(
            &Self::min_q(&self.critic, &critic_features, &sample),
            &sample,
            &alpha,
        )
        .mean(Kind::Float);
        mark(UpdatePart::ActorForward);
        self.actor_optimizer.zero_grad();
        actor_loss.backward();
        mark(UpdatePart::ActorBackward);
        self.actor_optimizer.step();
        mark(UpdatePart::ActorAdam);
        self.critic_vs.unfreeze();

        // Temperature: alpha loss = -log alpha (E log pi + target entropy).
        let log_prob = Self::expected_log_prob(&sample).detach();
        let alpha_loss = -(&self.log_alpha * (&log_prob + self.target_entropy)).mean(Kind::Float);
        self.alpha_optimizer.backward_step(&alpha_loss);
        mark(UpdatePart::Alpha);

        nets::polyak(&self.target_vs, &self.critic_vs, self.config.tau);
        self.updates += 1;
        mark(UpdatePart::Polyak);
        Losses {
            critic: critic_loss.double_value(&[]),
            actor: actor_loss.double_value(&[]),
            alpha_loss: alpha_loss.double_value(&[]),
            alpha: self.alpha(),
            q: q1.mean(Kind::Float).double_value(&[]),
            entropy: -log_prob.mean(Kind::Float).double_value(&[]),
        }
    }

    /// The action for one observation: the mode (tanh of the mean, the likelier gripper
    /// value) when `deterministic`, else a sample.
    pub fn act(
        &mut self,
        observation: &Observation,
        deterministic: bool,
    ) -> Result<HybridAction, AgentError> {
        observation.check(&self.obs_spec)?;
        let obs = ObsTensors::single(&self.obs_spec, observation, self.device);
        let heads = tch::no_grad(|| {
            let critic = (self.actor.encoder.is_none() && self.obs_spec.has_images())
                .then(|| self.critic.features(&obs));
            self.actor
                .heads(&self.actor_features(&obs, critic.as_ref()))
        });
        let (continuous, gripper_probs) = if deterministic {
            (heads.mean.tanh(), heads.gripper_log_probs.map(|l| l.exp()))
        } else {
            let probs = heads.gripper_log_probs.as_ref().map(|l| l.exp());
            (self.sample(heads).action, probs)
        };
        let continuous = Vec::<f32>::try_from(continuous.flatten(0, -1).to_device(Device::Cpu))?;
        let gripper = match gripper_probs {
            Some(probs) => {
                let close = probs.double_value(&[0, 1]);
                Some(if deterministic {
                    Gripper::from_index(usize::from(close > 0.5))
                } else {
                    let epsilon = self.config.gripper_epsilon;
                    let close = (1.0 - epsilon) * close + epsilon / 2.0;
                    Gripper::from_index(usize::from(self.rng.random::<f64>() < close))
                })
            }
            None => None,
        };
        Ok(HybridAction {
            continuous,
            gripper,
        })
    }

    /// A uniform random action (the warm-up before `learning_starts`), from the agent's generator.
    pub fn random_action(&mut self) -> HybridAction {
        let continuous = (0..self.action_spec.continuous)
            .map(|_| self.rng.random_range(-1.0f32..=1.0))
            .collect();
        let gripper = self
            .action_spec
            .gripper
            .then(|| Gripper::from_index(self.rng.random_range(0..2)));
        HybridAction {
            continuous,
            gripper,
        }
    }

    fn architecture(&self) -> Architecture {
        Architecture {
            obs: self.obs_spec,
            action: self.action_spec,
            encoder: self.config.encoder,
            hidden_dim: self.config.hidden_dim,
            layers: self.config.layers,
            latent_dim: self.config.latent_dim,
        }
    }

    fn var_stores(&self) -> [(&'static str, &nn::VarStore); 4] {
        [
            ("actor.", &self.actor_vs),
            ("critic.", &self.critic_vs),
            ("target.", &self.target_vs),
            ("alpha.", &self.alpha_vs),
        ]
    }

    /// Everything an exact resume needs (weights, target weights, log alpha, the three Adam
    /// states, the generator, the update count, the architecture) as named CPU tensors.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut named = Vec::new();
        for (store, vs) in self.var_stores() {
            let sorted: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
            named.extend(sorted.into_iter().map(|(name, value)| {
                (
                    format!("{prefix}{store}{name}"),
                    value.to_device(Device::Cpu).detach(),
                )
            }));
        }
        named.extend(self.actor_optimizer.state(&format!("{prefix}adam.actor.")));
        named.extend(
            self.critic_optimizer
                .state(&format!("{prefix}adam.critic.")),
        );
        named.extend(self.alpha_optimizer.state(&format!("{prefix}adam.alpha.")));
        named.push((format!("{prefix}rng"), rng_state(&self.rng)));
        named.push((
            format!("{prefix}updates"),
            Tensor::from_slice(&[self.updates as i64]),
        ));
        let architecture = serde_json::to_vec(&self.architecture()).expect("serialisable");
        named.push((
            format!("{prefix}architecture"),
            Tensor::from_slice(&architecture),
        ));
        named
    }

    /// Restores a [`state`](Self::state) into this agent, taking its tensors out of `stored`.
    /// A checkpoint of another architecture is refused with both described before anything
    /// changes; after a later error (a missing optimiser tensor) the agent is partly restored
    /// and should be dropped, as `Trainer::load` does.
    pub fn restore(
        &mut self,
        stored: &mut BTreeMap<String, Tensor>,
        prefix: &str,
    ) -> Result<(), String> {
        let mut take = |name: &str| vapo_nn::optim::take_tensor(stored, &format!("{prefix}{name}"));
        let architecture = Vec::<u8>::try_from(take("architecture")?).map_err(|e| e.to_string())?;
        let stored_architecture: Architecture = serde_json::from_slice(&architecture)
            .map_err(|e| format!("`{prefix}architecture` is unreadable: {e}"))?;
        if stored_architecture != self.architecture() {
            return Err(format!(
                "the checkpoint is of another architecture: {}, this agent is {}",
                serde_json::to_string(&stored_architecture).unwrap_or_default(),
                serde_json::to_string(&self.architecture()).unwrap_or_default()
            ));
        }
        let rng = restore_rng(&take("rng")?)?;
        let updates = take("updates")?;
        if updates.kind() != Kind::Int64 || updates.numel() != 1 {
            return Err(format!("`{prefix}updates` must hold one int64"));
        }
        let mut weights = Vec::new();
        for (store, vs) in self.var_stores() {
            for (name, value) in vs.variables() {
                let stored_value = take(&format!("{store}{name}"))?;
                if stored_value.size() != value.size() || stored_value.kind() != value.kind() {
                    return Err(format!(
                        "tensor `{prefix}{store}{name}` is {:?} {:?}, the network needs {:?} {:?}",
                        stored_value.kind(),
                        stored_value.size(),
                        value.kind(),
                        value.size()
                    ));
                }
                weights.push((value, stored_value));
            }
        }
        let mut stored_rest = std::mem::take(stored);
        self.actor_optimizer
            .restore(&mut stored_rest, &format!("{prefix}adam.actor."))?;
        self.critic_optimizer
            .restore(&mut stored_rest, &format!("{prefix}adam.critic."))?;
        self.alpha_optimizer
            .restore(&mut stored_rest, &format!("{prefix}adam.alpha."))?;
        *stored = stored_rest;
        tch::no_grad(|| {
            for (mut value, stored_value) in weights {
                value.copy_(&stored_value);
            }
        });
        self.rng = rng;
        self.updates = updates.int64_value(&[0]) as u64;
        Ok(())
    }

    /// Every trainable weight, flattened, in a fixed order (for tests comparing runs).
    pub fn flat_weights(&self) -> Vec<f32> {
        let mut values = Vec::new();
        for (_, vs) in self.var_stores() {
            let sorted: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
            for value in sorted.values() {
                values.extend(
                    Vec::<f32>::try_from(value.flatten(0, -1).to_device(Device::Cpu)).expect("f32"),
                );
            }
        }
        values
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closes among `n` training actions of an agent whose gripper head all but never closes.
    fn closes_of_a_gripper_head_set_open(gripper_epsilon: f64, n: usize) -> usize {
        let config = SacConfig {
            hidden_dim: 8,
            layers: 1,
            device: DeviceChoice::Cpu,
            gripper_epsilon,
            ..SacConfig::default()
        };
        let obs_spec = ObsSpec {
            image_channels: 0,
            state_dim: 3,
        };
        let action_spec = ActionSpec {
            continuous: 2,
            gripper: true,
        };
        let mut sac = Sac::new(config, obs_spec, action_spec, 0).unwrap();
        tch::no_grad(|| {
            let mut bias = sac.actor_vs.variables()["gripper.bias"].shallow_clone();
            bias.copy_(&Tensor::from_slice(&[20.0f32, -20.0]));
        });
        let observation = Observation {
            images: Vec::new(),
            state: vec![0.1, -0.2, 0.3],
        };
        (0..n)
            .filter(|_| {
                let action = sac.act(&observation, false).unwrap();
                action.gripper == Some(Gripper::Close)
            })
            .count()
    }

    #[test]
    fn gripper_epsilon_draws_that_share_of_training_grippers_uniformly() {
        assert_eq!(closes_of_a_gripper_head_set_open(0.0, 400), 0);
        // Half of 40 % of the actions close: 80 expected, +-4 standard deviations.
        let closes = closes_of_a_gripper_head_set_open(0.4, 400);
        assert!((48..=112).contains(&closes), "{closes} of 400 closed");
    }

    #[test]
    fn a_gripper_epsilon_outside_zero_to_one_is_refused_by_name() {
        for epsilon in [-0.1, 1.5, f64::NAN] {
            let config = SacConfig {
                gripper_epsilon: epsilon,
                ..SacConfig::default()
            };
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains("gripper_epsilon"), "{err}");
        }
    }
}
