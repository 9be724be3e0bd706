//! Fixed-capacity replay of transitions with each observation stored once.
//!
//! Observations are frames in a ring of their own; a transition names the frames of `s` and
//! `s'` by serial number. Within an episode the `s` of a step is the `s'` of the one before, so
//! each step writes one frame (two at an episode's start). The frame ring holds
//! `capacity + capacity / 16 + 1` frames; when it wraps, the oldest transitions whose frames it
//! overwrites leave first, so the buffer holds slightly fewer than `capacity` transitions when
//! episodes are shorter than 16 steps. Images stay u8 (5 x 64 x 64 = 20 kB a frame: 1e5
//! transitions in about 2.2 GB), states f32.
//!
//! `terminated` and `truncated` are kept apart: the target bootstraps through a timeout and
//! stops only at a true terminal state (Stable-Baselines3's `handle_timeout_termination`).
//! Sampling is uniform with replacement from the buffer's own seeded generator, which also
//! draws the optional random shift (pad by edge repetition, then crop back: DrQ's
//! augmentation), independently for `s` and `s'`.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use crate::obs::{ActionSpec, HybridAction, ObsSpec, ObsTensors, Observation, IMAGE_SIZE};
use crate::rng::{restore_rng, rng_state};
use crate::AgentError;

/// A sampled batch, on the network's device.
#[derive(Debug)]
pub struct Batch {
    pub obs: ObsTensors,
    pub next_obs: ObsTensors,
    /// The critic's action input `[B, |A|]`: the continuous part, then the signed gripper.
    pub action: Tensor,
    pub reward: Tensor,
    /// 1 where `s'` is terminal (no bootstrap), else 0; `[B, 1]`.
    pub terminated: Tensor,
}

/// The replay buffer.
#[derive(Debug)]
pub struct ReplayBuffer {
    obs_spec: ObsSpec,
    action_dim: usize,
    capacity: usize,
    frame_capacity: usize,
    shift_px: usize,
    frame_images: Vec<u8>,
    frame_states: Vec<f32>,
    /// Serial of the next frame written.
    frames_written: u64,
    /// Per transition slot: frame serials of s and s'.
    obs_frame: Vec<u64>,
    next_frame: Vec<u64>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<u8>,
    truncated: Vec<u8>,
    /// Serial of the oldest live transition and of the next one pushed.
    first: u64,
    pushed: u64,
    rng: ChaCha8Rng,
}

/// Checks that a buffer's arrays fit the machine's memory (RAM and swap, where the system
/// tells it), computed without overflow, so that a buffer too large is an error saying how
/// much it needs rather than an allocation abort.
fn check_memory(
    capacity: usize,
    frame_capacity: usize,
    obs_spec: &ObsSpec,
    action_dim: usize,
) -> Result<(), AgentError> {
    let (frames, transitions) = (frame_capacity as u128, capacity as u128);
    // Images are bytes, states, actions and rewards f32, frame indices u64, flags bytes.
    let per_frame = obs_spec.image_len() as u128 + 4 * obs_spec.state_dim as u128;
    let per_transition = 8 + 8 + 4 * action_dim as u128 + 4 + 1 + 1;
    let bytes = frames * per_frame + transitions * per_transition;
    let available = system_memory();
    if usize::try_from(bytes).is_ok() && available.is_none_or(|a| bytes <= a) {
        return Ok(());
    }
    let gib = |b: u128| b as f64 / f64::from(1 << 30);
    Err(AgentError::Config {
        field: "buffer_size",
        reason: format!(
            "a replay of {capacity} transitions of these observations needs {:.1} GiB{}: \
             lower it",
            gib(bytes),
            available.map_or(String::new(), |a| format!(
                ", more than the {:.1} GiB of memory and swap",
                gib(a)
            ))
        ),
    })
}

/// RAM and swap in bytes, from /proc/meminfo where there is one.
fn system_memory() -> Option<u128> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib = |key: &str| -> Option<u128> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        line.split_whitespace().nth(1)?.parse().ok()
    };
    Some((kib("MemTotal:")? + kib("SwapTotal:").unwrap_or(0)) * 1024)
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions; `shift_px` 0 turns augmentation off.
    pub fn new(
        obs_spec: ObsSpec,
        action_spec: ActionSpec,
        capacity: usize,
        shift_px: usize,
        seed: u64,
    ) -> Result<Self, AgentError> {
        if capacity == 0 {
            return Err(AgentError::Config {
                field: "buffer_size",
                reason: "must be at least 1".into(),
            });
        }
        if shift_px >= IMAGE_SIZE {
            return Err(AgentError::Config {
                field: "shift_px",
                reason: format!("must be below {IMAGE_SIZE}, got {shift_px}"),
            });
        }
        let frame_capacity = capacity.saturating_add(capacity / 16 + 1);
        let action_dim = action_spec.dim();
        check_memory(capacity, frame_capacity, &obs_spec, action_dim)?;
        Ok(Self {
            obs_spec,
            action_dim,
            capacity,
            frame_capacity,
            shift_px,
            frame_images: vec![0; frame_capacity * obs_spec.image_len()],
            frame_states: vec![0.0; frame_capacity * obs_spec.state_dim],
            frames_written: 0,
            obs_frame: vec![0; capacity],
            next_frame: vec![0; capacity],
            actions: vec![0.0; capacity * action_dim],
            rewards: vec![0.0; capacity],
            terminated: vec![0; capacity],
            truncated: vec![0; capacity],
            first: 0,
            pushed: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        (self.pushed - self.first) as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions pushed since the start (not only those still held).
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    fn frame_slot(&self, serial: u64) -> usize {
        (serial % self.frame_capacity as u64) as usize
    }

    fn slot(&self, serial: u64) -> usize {
        (serial % self.capacity as u64) as usize
    }

    fn frame_equals(&self, serial: u64, observation: &Observation) -> bool {
        let slot = self.frame_slot(serial);
        let (image_len, state_dim) = (self.obs_spec.image_len(), self.obs_spec.state_dim);
        self.frame_images[slot * image_len..(slot + 1) * image_len] == observation.images[..]
            && self.frame_states[slot * state_dim..(slot + 1) * state_dim] == observation.state[..]
    }

    fn write_frame(&mut self, observation: &Observation) -> u64 {
        let serial = self.frames_written;
        // Transitions whose first frame this write overwrites leave the buffer.
        while self.first < self.pushed
            && self.obs_frame[self.slot(self.first)] + self.frame_capacity as u64 <= serial
        {
            self.first += 1;
        }
        let slot = self.frame_slot(serial);
        let (image_len, state_dim) = (self.obs_spec.image_len(), self.obs_spec.state_dim);
        self.frame_images[slot * image_len..(slot + 1) * image_len]
            .copy_from_slice(&observation.images);
        self.frame_states[slot * state_dim..(slot + 1) * state_dim]
            .copy_from_slice(&observation.state);
        self.frames_written += 1;
        serial
    }

    /// Adds one transition. `obs` is stored again only when it is not the `next_obs` of the
    /// transition pushed before (an episode's first step).
    pub fn push(
        &mut self,
        obs: &Observation,
        action: &HybridAction,
        reward: f32,
        next_obs: &Observation,
        terminated: bool,
        truncated: bool,
    ) -> Result<(), AgentError> {
        obs.check(&self.obs_spec)?;
        next_obs.check(&self.obs_spec)?;
        let action_values = action.critic_input();
        if action_values.len() != self.action_dim {
            return Err(AgentError::Shape(format!(
                "action has {} values, the buffer stores {}",
                action_values.len(),
                self.action_dim
            )));
        }
        if !reward.is_finite() {
            return Err(AgentError::Shape(format!("reward {reward} is not finite")));
        }
        if self.len() == self.capacity {
            self.first += 1;
        }
        let continues = self.pushed > self.first && {
            let previous = self.slot(self.pushed - 1);
            self.terminated[previous] == 0
                && self.truncated[previous] == 0
                && self.next_frame[previous] + 1 == self.frames_written
                && self.frame_equals(self.next_frame[previous], obs)
        };
        let obs_serial = if continues {
            self.frames_written - 1
        } else {
            self.write_frame(obs)
        };
        let next_serial = self.write_frame(next_obs);
        // The frame writes may have evicted transitions; a slot is taken only now.
        let slot = self.slot(self.pushed);
        self.obs_frame[slot] = obs_serial;
        self.next_frame[slot] = next_serial;
        self.actions[slot * self.action_dim..(slot + 1) * self.action_dim]
            .copy_from_slice(&action_values);
        self.rewards[slot] = reward;
        self.terminated[slot] = u8::from(terminated);
        self.truncated[slot] = u8::from(truncated);
        self.pushed += 1;
        Ok(())
    }

    /// Copies frame `serial` into `images` / `state`, shifted by `(dy, dx)` from a padded
    /// copy when augmentation is on.
    fn copy_frame(&self, serial: u64, shift: (usize, usize), images: &mut [u8], state: &mut [f32]) {
        let slot = self.frame_slot(serial);
        let (image_len, state_dim) = (self.obs_spec.image_len(), self.obs_spec.state_dim);
        state.copy_from_slice(&self.frame_states[slot * state_dim..(slot + 1) * state_dim]);
        let source = &self.frame_images[slot * image_len..(slot + 1) * image_len];
        if self.shift_px == 0 {
            images.copy_from_slice(source);
            return;
        }
        // The shift crops a window displaced by (shift - pad) from the edge-padded image: row
        // by row, a run of the clamped first column, a contiguous slice, a run of the last.
        let pad = self.shift_px as isize;
        let last = IMAGE_SIZE as isize - 1;
        let plane = IMAGE_SIZE * IMAGE_SIZE;
        let dx = shift.1 as isize - pad;
        let (left, right) = (
            (-dx).clamp(0, IMAGE_SIZE as isize) as usize,
            dx.clamp(0, IMAGE_SIZE as isize) as usize,
        );
        let middle = IMAGE_SIZE - left - right;
        let from = (dx + left as isize) as usize;
        for (out, input) in images.chunks_mut(plane).zip(source.chunks(plane)) {
            for (y, row) in out.chunks_mut(IMAGE_SIZE).enumerate() {
                let sy = (y as isize + shift.0 as isize - pad).clamp(0, last) as usize;
                let source_row = &input[sy * IMAGE_SIZE..(sy + 1) * IMAGE_SIZE];
                row[..left].fill(source_row[0]);
                row[left..left + middle].copy_from_slice(&source_row[from..from + middle]);
                row[left + middle..].fill(source_row[IMAGE_SIZE - 1]);
            }
        }
    }

    fn draw_shift(&mut self) -> (usize, usize) {
        if self.shift_px == 0 {
            return (0, 0);
        }
        let span = 2 * self.shift_px + 1;
        (
            self.rng.random_range(0..span),
            self.rng.random_range(0..span),
        )
    }

    /// Draws `batch_size` transitions uniformly with replacement.
    pub fn sample(&mut self, batch_size: usize, device: Device) -> Result<Batch, AgentError> {
        if self.is_empty() {
            return Err(AgentError::Shape(
                "sampling from an empty replay buffer".into(),
            ));
        }
        let (image_len, state_dim) = (self.obs_spec.image_len(), self.obs_spec.state_dim);
        let mut images = [
            vec![0u8; batch_size * image_len],
            vec![0u8; batch_size * image_len],
        ];
        let mut states = [
            vec![0f32; batch_size * state_dim],
            vec![0f32; batch_size * state_dim],
        ];
        let mut actions = Vec::with_capacity(batch_size * self.action_dim);
        let mut rewards = Vec::with_capacity(batch_size);
        let mut terminated = Vec::with_capacity(batch_size);
        let len = self.len() as u64;
        for i in 0..batch_size {
            let serial = self.first + self.rng.random_range(0..len);
            let slot = self.slot(serial);
            for (which, frame) in [self.obs_frame[slot], self.next_frame[slot]]
                .into_iter()
                .enumerate()
            {
                let shift = self.draw_shift();
                let (image_out, state_out) = (&mut images[which], &mut states[which]);
                self.copy_frame(
                    frame,
                    shift,
                    &mut image_out[i * image_len..(i + 1) * image_len],
                    &mut state_out[i * state_dim..(i + 1) * state_dim],
                );
            }
            actions.extend_from_slice(
                &self.actions[slot * self.action_dim..(slot + 1) * self.action_dim],
            );
            rewards.push(self.rewards[slot]);
            terminated.push(f32::from(self.terminated[slot]));
        }
        let [obs_images, next_images] = images;
        let [obs_states, next_states] = states;
        let b = batch_size as i64;
        Ok(Batch {
            obs: ObsTensors::from_flat(
                &self.obs_spec,
                batch_size,
                &obs_images,
                &obs_states,
                device,
            ),
            next_obs: ObsTensors::from_flat(
                &self.obs_spec,
                batch_size,
                &next_images,
                &next_states,
                device,
            ),
            action: Tensor::from_slice(&actions)
                .view([b, self.action_dim as i64])
                .to_device(device),
            reward: Tensor::from_slice(&rewards).view([b, 1]).to_device(device),
            terminated: Tensor::from_slice(&terminated)
                .view([b, 1])
                .to_device(device),
        })
    }

    /// The whole buffer (the frames written so far, every slot, counters, generator) as named
    /// CPU tensors under `prefix`.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let frames = (self.frames_written as usize).min(self.frame_capacity);
        let (image_len, state_dim) = (self.obs_spec.image_len(), self.obs_spec.state_dim);
        let as_i64 = |values: &[u64]| {
            Tensor::from_slice(&values.iter().map(|&v| v as i64).collect::<Vec<_>>())
        };
        let named = |name: &str, tensor: Tensor| (format!("{prefix}{name}"), tensor);
        vec![
            named(
                "shape",
                Tensor::from_slice(&[
                    self.obs_spec.image_channels as i64,
                    self.obs_spec.state_dim as i64,
                    self.action_dim as i64,
                    self.capacity as i64,
                ]),
            ),
            named(
                "counters",
                as_i64(&[self.frames_written, self.first, self.pushed]),
            ),
            named(
                "frame_images",
                Tensor::from_slice(&self.frame_images[..frames * image_len]),
            ),
            named(
                "frame_states",
                Tensor::from_slice(&self.frame_states[..frames * state_dim]),
            ),
            named("obs_frame", as_i64(&self.obs_frame)),
            named("next_frame", as_i64(&self.next_frame)),
            named("actions", Tensor::from_slice(&self.actions)),
            named("rewards", Tensor::from_slice(&self.rewards)),
            named("terminated", Tensor::from_slice(&self.terminated)),
            named("truncated", Tensor::from_slice(&self.truncated)),
            named("rng", rng_state(&self.rng)),
        ]
    }

    /// Restores a state written by [`state`](Self::state) for a buffer of the same shape and
    /// capacity; the error names the tensor that is missing or does not fit.
    pub fn restore(
        &mut self,
        stored: &mut BTreeMap<String, Tensor>,
        prefix: &str,
    ) -> Result<(), String> {
        let mut take = |name: &str| vapo_nn::optim::take_tensor(stored, &format!("{prefix}{name}"));
        let shape = i64s(&take("shape")?)?;
        let expected = [
            self.obs_spec.image_channels as i64,
            self.obs_spec.state_dim as i64,
            self.action_dim as i64,
            self.capacity as i64,
        ];
        if shape != expected {
            return Err(format!(
                "replay of (image channels, state, action, capacity) {shape:?}, the run needs {expected:?}"
            ));
        }
        let counters = i64s(&take("counters")?)?;
        let [frames_written, first, pushed] = counters[..] else {
            return Err(format!("`{prefix}counters` must hold 3 values"));
        };
        let (frames_written, first, pushed) = (frames_written as u64, first as u64, pushed as u64);
        let frames = (frames_written as usize).min(self.frame_capacity);
        let (image_len, state_dim) = (self.obs_spec.image_len(), self.obs_spec.state_dim);
        let frame_images: Vec<u8> =
            fixed(take("frame_images")?, frames * image_len, "frame_images")?;
        let frame_states: Vec<f32> =
            fixed(take("frame_states")?, frames * state_dim, "frame_states")?;
        let obs_frame: Vec<i64> = fixed(take("obs_frame")?, self.capacity, "obs_frame")?;
        let next_frame: Vec<i64> = fixed(take("next_frame")?, self.capacity, "next_frame")?;
        let actions: Vec<f32> =
            fixed(take("actions")?, self.capacity * self.action_dim, "actions")?;
        let rewards: Vec<f32> = fixed(take("rewards")?, self.capacity, "rewards")?;
        let terminated: Vec<u8> = fixed(take("terminated")?, self.capacity, "terminated")?;
        let truncated: Vec<u8> = fixed(take("truncated")?, self.capacity, "truncated")?;
        let rng = restore_rng(&take("rng")?)?;
        if first > pushed || pushed - first > self.capacity as u64 {
            return Err(format!("`{prefix}counters` are inconsistent: {counters:?}"));
        }
        self.frame_images[..frames * image_len].copy_from_slice(&frame_images);
        self.frame_states[..frames * state_dim].copy_from_slice(&frame_states);
        self.obs_frame = obs_frame.into_iter().map(|v| v as u64).collect();
        self.next_frame = next_frame.into_iter().map(|v| v as u64).collect();
        self.actions = actions;
        self.rewards = rewards;
        self.terminated = terminated;
        self.truncated = truncated;
        (self.frames_written, self.first, self.pushed) = (frames_written, first, pushed);
        self.rng = rng;
        Ok(())
    }
}

fn i64s(tensor: &Tensor) -> Result<Vec<i64>, String> {
    Vec::<i64>::try_from(tensor.to_kind(Kind::Int64).flatten(0, -1)).map_err(|e| e.to_string())
}

/// The values of a stored tensor that must hold `len` elements of `T`'s kind.
fn fixed<T: tch::kind::Element>(tensor: Tensor, len: usize, name: &str) -> Result<Vec<T>, String>
where
    Vec<T>: TryFrom<Tensor, Error = tch::TchError>,
{
    if tensor.kind() != T::KIND || tensor.numel() != len {
        return Err(format!(
            "replay tensor `{name}` is {:?} with {} values, the buffer needs {:?} with {len}",
            tensor.kind(),
            tensor.numel(),
            T::KIND
        ));
    }
    Vec::<T>::try_from(tensor.flatten(0, -1)).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obs::Gripper;

    fn spec() -> (ObsSpec, ActionSpec) {
        (
            ObsSpec {
                image_channels: 1,
                state_dim: 1,
            },
            ActionSpec {
                continuous: 1,
                gripper: true,
            },
        )
    }

    #[test]
    fn a_buffer_larger_than_memory_is_an_error_saying_how_much_it_needs() {
        let (_, action_spec) = spec();
        let huge = ObsSpec {
            image_channels: 1000,
            state_dim: 1,
        };
        for capacity in [10_000_000, usize::MAX] {
            let Err(error) = ReplayBuffer::new(huge, action_spec, capacity, 0, 0) else {
                panic!("a buffer of {capacity} transitions is refused");
            };
            let message = error.to_string();
            assert!(
                message.contains("buffer_size") && message.contains("GiB"),
                "{message}"
            );
        }
    }

    /// Observation `k`: every pixel and the state hold k.
    fn obs(k: usize) -> Observation {
        Observation {
            images: vec![k as u8; IMAGE_SIZE * IMAGE_SIZE],
            state: vec![k as f32],
        }
    }

    fn action(k: usize) -> HybridAction {
        HybridAction {
            continuous: vec![k as f32 / 100.0],
            gripper: Some(Gripper::Close),
        }
    }

    /// Pushes steps k = from..to of one episode (s = k, s' = k + 1, reward k); the last one
    /// ends it by `terminated` or by time limit.
    fn episode(buffer: &mut ReplayBuffer, from: usize, to: usize, terminated: bool) {
        for k in from..to {
            let last = k + 1 == to;
            buffer
                .push(
                    &obs(k),
                    &action(k),
                    k as f32,
                    &obs(k + 1),
                    last && terminated,
                    last && !terminated,
                )
                .unwrap();
        }
    }

    #[test]
    fn each_observation_is_stored_once() {
        let (obs_spec, action_spec) = spec();
        let mut buffer = ReplayBuffer::new(obs_spec, action_spec, 100, 0, 0).unwrap();
        episode(&mut buffer, 0, 10, false);
        assert_eq!(buffer.frames_written, 11);
        episode(&mut buffer, 20, 25, true);
        assert_eq!(buffer.frames_written, 17);
        assert_eq!(buffer.len(), 15);
    }

    #[test]
    fn samples_pair_each_observation_with_its_successor_and_keep_timeouts_apart() {
        let (obs_spec, action_spec) = spec();
        let mut buffer = ReplayBuffer::new(obs_spec, action_spec, 100, 0, 1).unwrap();
        episode(&mut buffer, 0, 5, false);
        episode(&mut buffer, 10, 15, true);
        let batch = buffer.sample(64, tch::Device::Cpu).unwrap();
        let state = Vec::<f32>::try_from(batch.obs.state.flatten(0, -1)).unwrap();
        let next = Vec::<f32>::try_from(batch.next_obs.state.flatten(0, -1)).unwrap();
        let reward = Vec::<f32>::try_from(batch.reward.flatten(0, -1)).unwrap();
        let terminated = Vec::<f32>::try_from(batch.terminated.flatten(0, -1)).unwrap();
        let action = Vec::<f32>::try_from(batch.action.flatten(0, -1)).unwrap();
        for i in 0..64 {
            assert_eq!(next[i], state[i] + 1.0);
            assert_eq!(reward[i], state[i]);
            // Only the last step of the second episode is terminal; the timeout at 4 is not.
            assert_eq!(terminated[i] == 1.0, state[i] == 14.0, "state {}", state[i]);
            assert_eq!(action[2 * i + 1], -1.0, "the gripper is stored signed");
        }
        let images = batch.obs.images.unwrap();
        let pixel = images.double_value(&[5, 0, 10, 10]);
        assert!((pixel - (f64::from(state[5]) / 127.5 - 1.0)).abs() < 1e-6);
    }

    #[test]
    fn the_oldest_transitions_leave_first() {
        let (obs_spec, action_spec) = spec();
        let mut buffer = ReplayBuffer::new(obs_spec, action_spec, 8, 0, 2).unwrap();
        for start in [0, 20, 40] {
            episode(&mut buffer, start, start + 6, false);
        }
        // 9 frames hold the last episode (7 frames) and one step of the one before.
        assert_eq!(buffer.len(), 7);
        let batch = buffer.sample(200, tch::Device::Cpu).unwrap();
        let states = Vec::<f32>::try_from(batch.obs.state.flatten(0, -1)).unwrap();
        let next = Vec::<f32>::try_from(batch.next_obs.state.flatten(0, -1)).unwrap();
        for (s, n) in states.iter().zip(&next) {
            assert!(*s >= 25.0, "an evicted transition was sampled: {s}");
            assert_eq!(
                *n,
                s + 1.0,
                "a frame was overwritten under a live transition"
            );
        }
    }

    #[test]
    fn sampling_follows_the_seed_and_a_restored_buffer_continues_it() {
        let (obs_spec, action_spec) = spec();
        let fill = |seed| {
            let mut buffer = ReplayBuffer::new(obs_spec, action_spec, 50, 3, seed).unwrap();
            episode(&mut buffer, 0, 30, true);
            buffer
        };
        let draw = |buffer: &mut ReplayBuffer| {
            let batch = buffer.sample(32, tch::Device::Cpu).unwrap();
            Vec::<f32>::try_from(batch.obs.images.unwrap().flatten(0, -1)).unwrap()
        };
        let (mut a, mut b, mut c) = (fill(1), fill(1), fill(2));
        assert_eq!(draw(&mut a), draw(&mut b));
        assert_ne!(draw(&mut a), draw(&mut c));
        let mut stored: BTreeMap<String, Tensor> = a.state("r.").into_iter().collect();
        let mut restored = ReplayBuffer::new(obs_spec, action_spec, 50, 3, 9).unwrap();
        restored.restore(&mut stored, "r.").unwrap();
        assert!(stored.is_empty());
        assert_eq!(draw(&mut a), draw(&mut restored));
        let mut other = ReplayBuffer::new(obs_spec, action_spec, 60, 3, 9).unwrap();
        let mut stored: BTreeMap<String, Tensor> = a.state("r.").into_iter().collect();
        assert!(other
            .restore(&mut stored, "r.")
            .unwrap_err()
            .contains("capacity"));
    }

    #[test]
    fn a_shift_moves_the_whole_image_by_whole_pixels() {
        let (obs_spec, action_spec) = spec();
        let mut buffer = ReplayBuffer::new(obs_spec, action_spec, 4, 2, 0).unwrap();
        let mut ramp = obs(0);
        for (i, p) in ramp.images.iter_mut().enumerate() {
            *p = (i % IMAGE_SIZE) as u8;
        }
        let mut out = vec![0u8; IMAGE_SIZE * IMAGE_SIZE];
        let mut state = [0f32];
        buffer
            .push(&ramp, &action(0), 0.0, &ramp, true, false)
            .unwrap();
        buffer.copy_frame(0, (2, 3), &mut out, &mut state);
        // Shift (dy, dx) = (2, 3) against a pad of 2: columns move by one, the last repeats.
        assert_eq!(out[10], 11);
        assert_eq!(out[IMAGE_SIZE - 1], (IMAGE_SIZE - 1) as u8);
        buffer.copy_frame(0, (2, 0), &mut out, &mut state);
        assert_eq!(out[0], 0);
        assert_eq!(out[5], 3);
    }

    #[test]
    fn every_shift_is_the_edge_padded_crop() {
        let (obs_spec, action_spec) = spec();
        let pad = 4;
        let mut buffer = ReplayBuffer::new(obs_spec, action_spec, 4, pad, 0).unwrap();
        let mut image = obs(0);
        for (i, p) in image.images.iter_mut().enumerate() {
            *p = (i * 7 % 251) as u8;
        }
        buffer
            .push(&image, &action(0), 0.0, &image, true, false)
            .unwrap();
        let (mut out, mut state) = (vec![0u8; image.images.len()], [0f32]);
        let clamp = |v: usize, d: usize| (v + d).saturating_sub(pad).min(IMAGE_SIZE - 1);
        for dy in 0..=2 * pad {
            for dx in 0..=2 * pad {
                buffer.copy_frame(0, (dy, dx), &mut out, &mut state);
                for (c, plane) in out.chunks(IMAGE_SIZE * IMAGE_SIZE).enumerate() {
                    for (i, &value) in plane.iter().enumerate() {
                        let (y, x) = (i / IMAGE_SIZE, i % IMAGE_SIZE);
                        let source =
                            c * IMAGE_SIZE * IMAGE_SIZE + clamp(y, dy) * IMAGE_SIZE + clamp(x, dx);
                        assert_eq!(
                            value, image.images[source],
                            "shift ({dy}, {dx}) at {c}, {y}, {x}"
                        );
                    }
                }
            }
        }
    }
}
