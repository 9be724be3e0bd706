//! Adam whose moments can be saved and restored.
//!
//! tch's optimiser hides its state, so a run resumed from a checkpoint would restart Adam's
//! moments and drift from the uninterrupted run. This one is torch.optim.Adam (coupled L2
//! weight decay, bias correction) written out step for step, with its state as named tensors:
//! `step`, `first_moment.NAME` and `second_moment.NAME`, under an optional prefix so that
//! several optimisers (an actor's, a critic's) can share one checkpoint file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tch::{nn, Device, Kind, Tensor};

/// torch.optim.Adam's defaults.
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPSILON: f64 = 1e-8;

#[derive(Debug, thiserror::Error)]
pub enum OptimError {
    #[error("{path}: {reason}")]
    Unreadable { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: optimiser state does not fit the network: {reason}")]
    State { path: PathBuf, reason: String },
}

/// The optimiser's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamSettings {
    pub learning_rate: f64,
    /// Coupled L2 weight decay (torch.optim.Adam's `weight_decay`), 0 for none.
    pub weight_decay: f64,
}

/// One trainable variable with its moments.
#[derive(Debug)]
struct Parameter {
    name: String,
    value: Tensor,
    first_moment: Tensor,
    second_moment: Tensor,
}

/// Adam over a fixed set of named variables.
#[derive(Debug)]
pub struct Adam {
    settings: AdamSettings,
    parameters: Vec<Parameter>,
    steps: u64,
    /// Multiplies the learning rate (a schedule's factor; 1 by default).
    learning_rate_scale: f64,
}

impl Adam {
    /// Optimises the given variables that require a gradient, in name order.
    pub fn new(
        variables: impl IntoIterator<Item = (String, Tensor)>,
        settings: AdamSettings,
    ) -> Self {
        let sorted: BTreeMap<String, Tensor> = variables.into_iter().collect();
        let parameters = sorted
            .into_iter()
            .filter(|(_, value)| value.requires_grad())
            .map(|(name, value)| Parameter {
                name,
                first_moment: value.zeros_like(),
                second_moment: value.zeros_like(),
                value,
            })
            .collect();
        Self {
            settings,
            parameters,
            steps: 0,
            learning_rate_scale: 1.0,
        }
    }

    /// Optimises every trainable variable of `var_store`.
    pub fn for_var_store(var_store: &nn::VarStore, settings: AdamSettings) -> Self {
        Self::new(var_store.variables(), settings)
    }

    pub fn settings(&self) -> AdamSettings {
        self.settings
    }

    /// Scales the learning rate of the following steps (a schedule recomputes it from
    /// [`steps`](Self::steps) before each step, so it needs no checkpoint).
    pub fn set_learning_rate_scale(&mut self, scale: f64) {
        self.learning_rate_scale = scale;
    }

    /// Steps taken so far (restored with the state).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Clears the gradients of the optimised variables.
    pub fn zero_grad(&mut self) {
        for parameter in &mut self.parameters {
            parameter.value.zero_grad();
        }
    }

    /// Clears the gradients, back-propagates `loss` and takes one step.
    pub fn backward_step(&mut self, loss: &Tensor) {
        self.zero_grad();
        loss.backward();
        self.step();
    }

    /// One step from the gradients the variables hold; a variable without one is left alone.
    pub fn step(&mut self) {
        self.steps += 1;
        let bias_correction1 = 1.0 - BETA1.powf(self.steps as f64);
        let bias_correction2_sqrt = (1.0 - BETA2.powf(self.steps as f64)).sqrt();
        let step_size = self.settings.learning_rate * self.learning_rate_scale / bias_correction1;
        let weight_decay = self.settings.weight_decay;
        tch::no_grad(|| {
            for parameter in &mut self.parameters {
                let gradient = parameter.value.grad();
                if !gradient.defined() {
                    continue;
                }
                let gradient = if weight_decay > 0.0 {
                    gradient + &parameter.value * weight_decay
                } else {
                    gradient
                };
                let _ = parameter.first_moment.lerp_(&gradient, 1.0 - BETA1);
                let _ = parameter.second_moment.g_mul_scalar_(BETA2);
                let _ = parameter
                    .second_moment
                    .g_add_(&(&gradient * &gradient * (1.0 - BETA2)));
                let denominator = parameter.second_moment.sqrt() / bias_correction2_sqrt + EPSILON;
                let _ = parameter
                    .value
                    .g_sub_(&(&parameter.first_moment / denominator * step_size));
            }
        });
    }

    /// The state as named CPU tensors, each name starting with `prefix`.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut named = vec![(
            format!("{prefix}step"),
            Tensor::from_slice(&[self.steps as i64]),
        )];
        for parameter in &self.parameters {
            for (moment_name, moment) in [
                ("first_moment", &parameter.first_moment),
                ("second_moment", &parameter.second_moment),
            ] {
                named.push((
                    format!("{prefix}{moment_name}.{}", parameter.name),
                    moment.to_device(Device::Cpu),
                ));
            }
        }
        named
    }

    /// Takes this optimiser's tensors (those [`state`](Self::state) names with `prefix`) out of
    /// `stored` and restores them; nothing changes unless all of them fit. The error says which
    /// tensor is missing or of the wrong shape.
    pub fn restore(
        &mut self,
        stored: &mut BTreeMap<String, Tensor>,
        prefix: &str,
    ) -> Result<(), String> {
        let step_name = format!("{prefix}step");
        let step = take_tensor(stored, &step_name)?;
        if step.kind() != Kind::Int64 || step.numel() != 1 || step.int64_value(&[0]) < 0 {
            return Err(format!("`{step_name}` must hold one non-negative int64"));
        }
        let mut restored = Vec::with_capacity(2 * self.parameters.len());
        for parameter in &self.parameters {
            for moment_name in ["first_moment", "second_moment"] {
                let name = format!("{prefix}{moment_name}.{}", parameter.name);
                let value = take_tensor(stored, &name)?;
                if value.size() != parameter.value.size() || value.kind() != parameter.value.kind()
                {
                    return Err(format!(
                        "tensor `{name}` is {:?} {:?}, the network needs {:?} {:?}",
                        value.kind(),
                        value.size(),
                        parameter.value.kind(),
                        parameter.value.size()
                    ));
                }
                restored.push(value);
            }
        }
        for (parameter, moments) in self.parameters.iter_mut().zip(restored.chunks(2)) {
            let device = parameter.value.device();
            parameter.first_moment = moments[0].to_device(device);
            parameter.second_moment = moments[1].to_device(device);
        }
        self.steps = step.int64_value(&[0]) as u64;
        Ok(())
    }

    /// Writes the state (no prefix) as safetensors, atomically.
    pub fn save(&self, path: &Path) -> Result<(), OptimError> {
        write_safetensors(&self.state(""), path)
    }

    /// Restores a state written by [`save`](Self::save) for the same variables; a tensor that
    /// belongs to no variable is an error too.
    pub fn load(&mut self, path: &Path) -> Result<(), OptimError> {
        let mut stored = read_safetensors(path)?;
        let mismatch = |reason: String| OptimError::State {
            path: path.to_path_buf(),
            reason,
        };
        self.restore(&mut stored, "").map_err(mismatch)?;
        match stored.keys().next() {
            Some(name) => Err(mismatch(format!("tensor `{name}` belongs to no parameter"))),
            None => Ok(()),
        }
    }
}

/// Takes the tensor `name` out of a checkpoint's tensors, or says it is missing.
pub fn take_tensor(stored: &mut BTreeMap<String, Tensor>, name: &str) -> Result<Tensor, String> {
    stored
        .remove(name)
        .ok_or_else(|| format!("tensor `{name}` is missing"))
}

/// Writes named tensors as one safetensors file through a synced temporary file.
pub fn write_safetensors(named: &[(String, Tensor)], path: &Path) -> Result<(), OptimError> {
    vapo_io::io::write_atomic_with(path, |tmp| {
        Tensor::write_safetensors(named, tmp).map_err(std::io::Error::other)
    })
    .map_err(|source| OptimError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads every tensor of a safetensors file, by name; an error names the file and says in
/// words what is wrong with it.
pub fn read_safetensors(path: &Path) -> Result<BTreeMap<String, Tensor>, OptimError> {
    Ok(Tensor::read_safetensors(path)
        .map_err(|e| OptimError::Unreadable {
            path: path.to_path_buf(),
            reason: unreadable_reason(e),
        })?
        .into_iter()
        .collect())
}

/// tch's safetensors errors repeat the path and name the problem by its Rust variant
/// (`InvalidHeaderDeserialization`, `IoError(Os { .. })`): the problem in words instead.
fn unreadable_reason(error: tch::TchError) -> String {
    use safetensors::SafeTensorError as E;
    let tch::TchError::SafeTensorError { err, .. } = error else {
        return error.to_string();
    };
    let not_safetensors = |what: &str| format!("not a safetensors file: {what}");
    match err {
        E::IoError(e) => e.to_string(),
        E::HeaderTooSmall => not_safetensors("shorter than its 8-byte header length"),
        E::InvalidHeaderLength => not_safetensors("its header length runs past the end"),
        E::HeaderTooLarge => not_safetensors("its header length is over 100 MB"),
        E::InvalidHeader => not_safetensors("its header is not UTF-8 text"),
        E::InvalidHeaderStart => not_safetensors("its header does not start with `{`"),
        E::InvalidHeaderDeserialization => not_safetensors("its header is not valid JSON"),
        E::JsonError(e) => not_safetensors(&format!("its header: {e}")),
        E::TensorNotFound(name) => format!("no tensor `{name}`"),
        E::TensorInvalidInfo => "a tensor's dtype, shape and offsets disagree".into(),
        E::InvalidOffset(name) => format!("tensor `{name}` has invalid offsets"),
        E::InvalidTensorView(dtype, shape, bytes) => {
            format!("a {dtype:?} tensor of shape {shape:?} cannot hold {bytes} bytes")
        }
        E::MetadataIncompleteBuffer => {
            "its tensors do not cover the data after the header (truncated or extended)".into()
        }
        E::ValidationOverflow => "a tensor's size overflows".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> AdamSettings {
        AdamSettings {
            learning_rate: 0.01,
            weight_decay: 0.0,
        }
    }

    /// A tiny least-squares problem: one linear layer fitted to fixed data.
    fn problem(seed: i64) -> (nn::VarStore, nn::Linear, Tensor, Tensor) {
        tch::manual_seed(seed);
        let var_store = nn::VarStore::new(Device::Cpu);
        let layer = nn::linear(var_store.root() / "layer", 3, 1, Default::default());
        let inputs = Tensor::randn([16, 3], (Kind::Float, Device::Cpu));
        let targets = inputs.sum_dim_intlist(1, true, Kind::Float);
        (var_store, layer, inputs, targets)
    }

    fn loss(layer: &nn::Linear, inputs: &Tensor, targets: &Tensor) -> Tensor {
        use tch::nn::Module;
        (layer.forward(inputs) - targets).square().mean(Kind::Float)
    }

    fn weights(var_store: &nn::VarStore) -> Vec<f32> {
        let sorted: BTreeMap<String, Tensor> = var_store.variables().into_iter().collect();
        sorted
            .values()
            .flat_map(|t| Vec::<f32>::try_from(t.flatten(0, -1)).unwrap())
            .collect()
    }

    #[test]
    fn the_first_step_moves_every_parameter_by_the_learning_rate() {
        let (var_store, layer, inputs, targets) = problem(0);
        let before = weights(&var_store);
        let mut adam = Adam::for_var_store(&var_store, settings());
        adam.backward_step(&loss(&layer, &inputs, &targets));
        for (b, a) in before.iter().zip(weights(&var_store)) {
            assert!(
                ((b - a).abs() - 0.01).abs() < 1e-5,
                "moved {}",
                (b - a).abs()
            );
        }
        assert_eq!(adam.steps(), 1);
    }

    #[test]
    fn steps_reduce_the_loss() {
        let (var_store, layer, inputs, targets) = problem(1);
        let mut adam = Adam::for_var_store(&var_store, settings());
        let first = loss(&layer, &inputs, &targets).double_value(&[]);
        for _ in 0..400 {
            adam.backward_step(&loss(&layer, &inputs, &targets));
        }
        let last = loss(&layer, &inputs, &targets).double_value(&[]);
        // tch's seed is process-wide and other tests reseed it, so the data vary between runs:
        // the bound leaves room for that.
        assert!(last < first * 0.25, "loss {first} -> {last}");
    }

    #[test]
    fn a_saved_state_continues_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("adam.safetensors");
        let (var_store, layer, inputs, targets) = problem(2);
        let mut adam = Adam::for_var_store(&var_store, settings());
        for _ in 0..5 {
            adam.backward_step(&loss(&layer, &inputs, &targets));
        }
        adam.save(&path).unwrap();
        let mut copy = nn::VarStore::new(Device::Cpu);
        let copy_layer = nn::linear(copy.root() / "layer", 3, 1, Default::default());
        copy.copy(&var_store).unwrap();
        let mut resumed = Adam::for_var_store(&copy, settings());
        resumed.load(&path).unwrap();
        assert_eq!(resumed.steps(), 5);
        for _ in 0..5 {
            adam.backward_step(&loss(&layer, &inputs, &targets));
            resumed.backward_step(&loss(&copy_layer, &inputs, &targets));
        }
        assert_eq!(weights(&var_store), weights(&copy));
    }

    #[test]
    fn a_state_of_other_variables_is_rejected_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("adam.safetensors");
        let (var_store, ..) = problem(3);
        Adam::for_var_store(&var_store, settings())
            .save(&path)
            .unwrap();
        let other = nn::VarStore::new(Device::Cpu);
        let _ = nn::linear(other.root() / "layer", 4, 1, Default::default());
        let error = Adam::for_var_store(&other, settings())
            .load(&path)
            .unwrap_err()
            .to_string();
        assert!(error.contains("adam.safetensors"), "{error}");
        assert!(error.contains("layer.weight"), "{error}");
    }

    #[test]
    fn a_truncated_state_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("adam.safetensors");
        let (var_store, ..) = problem(4);
        let mut adam = Adam::for_var_store(&var_store, settings());
        adam.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let error = adam.load(&path).unwrap_err().to_string();
        assert!(error.contains("adam.safetensors"), "{error}");
    }

    #[test]
    fn an_unreadable_file_is_named_once_and_its_problem_said_in_words() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let (var_store, ..) = problem(5);
        Adam::for_var_store(&var_store, settings())
            .save(&path)
            .unwrap();
        let pristine = std::fs::read(&path).unwrap();
        let mut not_json = pristine.clone();
        not_json[9] = b'#';
        let cases: [(&[u8], &str); 4] = [
            (b"short", "shorter than its 8-byte header length"),
            (&not_json, "its header is not valid JSON"),
            (&pristine[..pristine.len() - 4], "do not cover the data"),
            (&[], "shorter than"),
        ];
        for (bytes, problem) in cases {
            std::fs::write(&path, bytes).unwrap();
            let error = read_safetensors(&path).unwrap_err().to_string();
            assert!(error.contains(problem), "{error}");
            assert_eq!(error.matches("w.safetensors").count(), 1, "{error}");
        }
        std::fs::remove_file(&path).unwrap();
        let error = read_safetensors(&path).unwrap_err().to_string();
        assert!(
            error.contains("(os error 2)") && !error.contains("IoError"),
            "{error}"
        );
        assert_eq!(error.matches("w.safetensors").count(), 1, "{error}");
    }
}
