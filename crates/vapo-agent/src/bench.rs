//! Timing of SAC's update and of one action, for `vapo bench nn` (speed is measured there,
//! never in tests).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::buffer::ReplayBuffer;
use crate::obs::{ActionSpec, Gripper, HybridAction, ObsSpec, Observation};
use crate::sac::{Sac, SacConfig};
use crate::AgentError;

/// The paper's observation (RGB, depth, affordance mask; robot state and target distance)
/// and action (4 continuous and the gripper).
pub const PAPER_OBS: ObsSpec = ObsSpec {
    image_channels: 5,
    state_dim: 7,
};
pub const PAPER_ACTION: ActionSpec = ActionSpec {
    continuous: 4,
    gripper: true,
};

fn random_observation(spec: &ObsSpec, rng: &mut ChaCha8Rng) -> Observation {
    Observation {
        images: (0..spec.image_len()).map(|_| rng.random()).collect(),
        state: (0..spec.state_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
    }
}

/// Milliseconds of one update (batch sampling excluded) averaged over `reps` after one
/// warm-up, and of one deterministic action, for an agent under `config` with random weights
/// and a buffer of random transitions.
pub fn bench_update(
    config: &SacConfig,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    reps: usize,
) -> Result<(f64, f64), AgentError> {
    let mut sac = Sac::new(config.clone(), obs_spec, action_spec, 0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let transitions = 2 * config.batch_size;
    let mut buffer = ReplayBuffer::new(obs_spec, action_spec, transitions, config.shift_px, 0)?;
    let mut obs = random_observation(&obs_spec, &mut rng);
    for step in 0..transitions {
        let next = random_observation(&obs_spec, &mut rng);
        let action = HybridAction {
            continuous: (0..action_spec.continuous)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            gripper: action_spec.gripper.then(|| Gripper::from_index(step % 2)),
        };
        buffer.push(&obs, &action, rng.random(), &next, step % 50 == 49, false)?;
        obs = next;
    }
    let mut total = 0.0;
    for rep in 0..=reps {
        let batch = buffer.sample(config.batch_size, sac.device())?;
        let start = Instant::now();
        sac.update(&batch);
        if rep > 0 {
            total += start.elapsed().as_secs_f64();
        }
    }
    let update_ms = 1000.0 * total / reps as f64;
    let act_reps = 10 * reps;
    sac.act(&obs, true)?;
    let start = Instant::now();
    for _ in 0..act_reps {
        sac.act(&obs, true)?;
    }
    let act_ms = 1000.0 * start.elapsed().as_secs_f64() / act_reps as f64;
    Ok((update_ms, act_ms))
}
