//! The training env of a run: its config's env around the loaded affordance detectors.

use super::*;

/// The training env of `config` with the affordance models of `models` loaded.
pub fn build_env(config: &PolicyConfig, models: &Models) -> Result<TrainingTask, AgentError> {
    let device = config.sac.device.resolve()?;
    let load = |field: &'static str,
                dir: &Path,
                camera: Camera|
     -> Result<AffordanceDetector, AgentError> {
        let detector =
            AffordanceDetector::from_run(dir, device).map_err(|e| AgentError::Config {
                field,
                reason: e.to_string(),
            })?;
        let found = detector.model().config().camera;
        if found != camera {
            return Err(AgentError::Config {
                field,
                reason: format!(
                    "{} holds a {found}-camera model: give the {camera}-camera affordance run",
                    dir.display()
                ),
            });
        }
        Ok(detector)
    };
    let static_detector = load("static_model", &models.static_model, Camera::Static)?;
    let gripper_detector = match (config.method, &models.gripper_model) {
        (Method::Vapo, Some(dir)) => Some(load("gripper_model", dir, Camera::Gripper)?),
        (Method::Vapo, None) => {
            return Err(AgentError::Config {
                field: "gripper_model",
                reason: "VAPO needs a gripper-camera affordance model".into(),
            })
        }
        (Method::LocalSac, _) => None,
    };
    build_task(config, Box::new(static_detector), gripper_detector)
}

/// The training env of `config` around loaded detectors: `targets` for the approach (a run's
/// is its static model's affordance detector, as [`build_env`] makes it; library callers that
/// test apart from a model give [`GroundTruthTargets`](crate::targets::GroundTruthTargets)),
/// `gripper_detector` for VAPO.
pub fn build_task(
    config: &PolicyConfig,
    targets: Box<dyn TargetDetector>,
    gripper_detector: Option<AffordanceDetector>,
) -> Result<TrainingTask, AgentError> {
    let mut env_config = config.env.clone();
    if config.env.task == TaskKind::Lift {
        env_config.scene.objects = config.lift_objects().to_string();
    }
    let env = Env::new(env_config).map_err(AgentError::env)?;
    let task = LocalTask::new(
        env,
        config.method,
        config.task.clone(),
        config.sac.gamma,
        targets,
        gripper_detector,
    )
    .map_err(AgentError::env)?;
    Ok(TrainingTask::new(task))
}
