//! SAC in the style of Stable-Baselines3's tests: determinism, save/load, exact resume, clear
//! checkpoint errors, and learning on Pendulum-v1 (state) and the reaching task (images).

use vapo_affordance::model::DeviceChoice;
use vapo_agent::pendulum::Pendulum;
use vapo_agent::reach::ReachTarget;
use vapo_agent::{mean_return, AgentError, EncoderLayout, Environment, Sac, SacConfig, Trainer};

/// A small, fast configuration, updating after every step (the tests' budgets count updates).
fn small(layout: EncoderLayout) -> SacConfig {
    SacConfig {
        batch_size: 16,
        buffer_size: 2000,
        learning_starts: 60,
        update_every: 1,
        hidden_dim: 32,
        layers: 2,
        encoder: layout,
        device: DeviceChoice::Cpu,
        ..SacConfig::default()
    }
}

fn train<E: Environment>(config: &SacConfig, env: &mut E, seed: u64, steps: u64) -> Trainer {
    let mut run = Trainer::new(config.clone(), env.obs_spec(), env.action_spec(), seed).unwrap();
    while run.step() < steps {
        run.run_episode(env, steps).unwrap();
    }
    run
}

#[test]
fn the_same_seed_gives_bit_identical_weights_and_another_seed_does_not() {
    for layout in [EncoderLayout::Shared, EncoderLayout::Separate] {
        let config = small(layout);
        let a = train(&config, &mut ReachTarget::new(), 3, 120);
        let b = train(&config, &mut ReachTarget::new(), 3, 120);
        let c = train(&config, &mut ReachTarget::new(), 4, 120);
        assert!(a.sac.updates() > 50);
        assert_eq!(a.sac.flat_weights(), b.sac.flat_weights(), "{layout:?}");
        assert_eq!(a.episodes(), b.episodes());
        assert_ne!(a.sac.flat_weights(), c.sac.flat_weights());
    }
}

#[test]
fn updates_run_every_update_every_steps_from_learning_starts() {
    for (every, steps, updates) in [(1, 100, 41), (2, 100, 21), (3, 100, 14)] {
        let config = SacConfig {
            update_every: every,
            ..small(EncoderLayout::Shared)
        };
        let run = train(&config, &mut ReachTarget::new(), 3, steps);
        assert_eq!(run.step(), steps);
        assert_eq!(run.sac.updates(), updates, "update_every = {every}");
    }
}

#[test]
fn a_saved_agent_acts_exactly_as_the_original() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.safetensors");
    let mut env = ReachTarget::new();
    let config = small(EncoderLayout::Separate);
    let mut run = train(&config, &mut env, 5, 100);
    run.save(&path).unwrap();
    let mut loaded = Trainer::load(&path, config, env.obs_spec(), env.action_spec()).unwrap();
    assert_eq!(run.sac.flat_weights(), loaded.sac.flat_weights());
    let obs = env.reset(11).unwrap();
    for deterministic in [true, false, false] {
        assert_eq!(
            run.sac.act(&obs, deterministic).unwrap(),
            loaded.sac.act(&obs, deterministic).unwrap()
        );
    }
    let (original, _) = mean_return(&mut run.sac, &mut env, 2, 1).unwrap();
    let (reloaded, _) = mean_return(&mut loaded.sac, &mut env, 2, 1).unwrap();
    assert_eq!(original, reloaded);
}

#[test]
fn a_resumed_run_equals_the_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.safetensors");
    let config = SacConfig {
        shift_px: 2,
        ..small(EncoderLayout::Shared)
    };
    let mut env = ReachTarget::new();
    let whole = train(&config, &mut env, 7, 160);
    let mut first = Trainer::new(config.clone(), env.obs_spec(), env.action_spec(), 7).unwrap();
    while first.step() < 90 {
        first.run_episode(&mut env, 160).unwrap();
    }
    first.save(&path).unwrap();
    drop(first);
    let mut resumed = Trainer::load(&path, config, env.obs_spec(), env.action_spec()).unwrap();
    let mut other_env = ReachTarget::new();
    while resumed.step() < 160 {
        resumed.run_episode(&mut other_env, 160).unwrap();
    }
    assert_eq!(whole.sac.updates(), resumed.sac.updates());
    assert_eq!(whole.sac.flat_weights(), resumed.sac.flat_weights());
    assert_eq!(whole.episodes(), resumed.episodes());
}

#[test]
fn a_checkpoint_of_another_architecture_or_a_corrupt_file_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.safetensors");
    let env = ReachTarget::new();
    let config = small(EncoderLayout::Shared);
    Trainer::new(config.clone(), env.obs_spec(), env.action_spec(), 1)
        .unwrap()
        .save(&path)
        .unwrap();
    let wider = SacConfig {
        hidden_dim: 48,
        ..config.clone()
    };
    let error = Trainer::load(&path, wider, env.obs_spec(), env.action_spec())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("run.safetensors") && error.contains("another architecture"),
        "{error}"
    );
    let separate = small(EncoderLayout::Separate);
    let error = Trainer::load(&path, separate, env.obs_spec(), env.action_spec())
        .unwrap_err()
        .to_string();
    assert!(error.contains("separate"), "{error}");

    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let error = Trainer::load(&path, config.clone(), env.obs_spec(), env.action_spec())
        .unwrap_err()
        .to_string();
    assert!(error.contains("run.safetensors"), "{error}");
    let missing = dir.path().join("absent.safetensors");
    let error = Trainer::load(&missing, config, env.obs_spec(), env.action_spec())
        .unwrap_err()
        .to_string();
    assert!(error.contains("absent.safetensors"), "{error}");
}

#[test]
fn a_diverging_run_stops_naming_its_step() {
    let config = SacConfig {
        actor_learning_rate: 1e30,
        critic_learning_rate: 1e30,
        ..small(EncoderLayout::Shared)
    };
    let mut env = Pendulum::new();
    let mut run = Trainer::new(config, env.obs_spec(), env.action_spec(), 0).unwrap();
    let error = loop {
        match run.run_episode(&mut env, 1000) {
            Ok(_) => assert!(run.step() < 1000, "no divergence in 1000 steps"),
            Err(error) => break error,
        }
    };
    // Updates start at learning_starts (60): the first lets the weights explode.
    match error {
        AgentError::Diverged { step, .. } => assert!((60..=run.step()).contains(&step), "{step}"),
        other => panic!("not a divergence: {other}"),
    }
    assert!(run.episodes().iter().all(|e| e
        .losses
        .is_none_or(|l| l.critic.is_finite() && l.actor.is_finite())));
}

#[test]
fn the_temperature_starts_at_the_papers_value_and_adapts() {
    let mut env = Pendulum::new();
    let mut sac = Sac::new(
        small(EncoderLayout::Shared),
        env.obs_spec(),
        env.action_spec(),
        0,
    )
    .unwrap();
    assert!((sac.alpha() - 0.01).abs() < 1e-9);
    let run = train(&small(EncoderLayout::Shared), &mut env, 0, 400);
    assert!(
        (run.sac.alpha() - 0.01).abs() > 1e-4,
        "alpha {}",
        run.sac.alpha()
    );
    let obs = env.reset(0).unwrap();
    assert!(sac.act(&obs, true).unwrap().gripper.is_none());
}

/// Pendulum-v1 (random policy: about -1200): the state path must swing up within 4000 steps.
#[test]
fn the_state_path_learns_pendulum() {
    let config = SacConfig {
        batch_size: 64,
        hidden_dim: 64,
        layers: 2,
        update_every: 1,
        learning_starts: 500,
        actor_learning_rate: 1e-3,
        critic_learning_rate: 1e-3,
        device: DeviceChoice::Cpu,
        ..SacConfig::default()
    };
    let mut env = Pendulum::new();
    let mut run = train(&config, &mut env, 0, 4000);
    let (eval_return, returns) = mean_return(&mut run.sac, &mut env, 5, 0).unwrap();
    assert!(
        eval_return > -400.0,
        "eval return {eval_return}: {returns:?}"
    );
}

/// The reaching task (random policy: about -26): the image path must find the disc that only
/// the image shows within 2000 steps.
#[test]
fn the_image_path_learns_to_reach_a_target_it_only_sees() {
    let config = SacConfig {
        batch_size: 32,
        hidden_dim: 64,
        layers: 2,
        update_every: 1,
        learning_starts: 200,
        actor_learning_rate: 1e-3,
        critic_learning_rate: 1e-3,
        device: DeviceChoice::Cpu,
        ..SacConfig::default()
    };
    let mut env = ReachTarget::new();
    let mut run = Trainer::new(config.clone(), env.obs_spec(), env.action_spec(), 0).unwrap();
    let (untrained, _) = mean_return(&mut run.sac, &mut env, 10, 0).unwrap();
    while run.step() < 2000 {
        run.run_episode(&mut env, 2000).unwrap();
    }
    let (trained, returns) = mean_return(&mut run.sac, &mut env, 10, 0).unwrap();
    assert!(
        trained > -16.0 && trained > untrained + 6.0,
        "eval return {untrained} -> {trained}: {returns:?}"
    );
}
