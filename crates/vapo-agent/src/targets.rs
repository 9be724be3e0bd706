//! Where an episode's target candidates come from: a [`TargetDetector`] reads the scene the
//! env has just been reset to, seen by the static camera, and returns the centres the approach
//! chooses among. The method's detector is the static camera's affordance model; a policy run,
//! its evaluations and the tidy-up protocol always use it. [`GroundTruthTargets`] reads the
//! simulator's ground truth instead, for library callers that test the approach or the scripted
//! rows apart from a model (tests, `vapo bench`).

use nalgebra::Point3;
use vapo_affordance::inference::{AffordanceDetector, DetectedCentre};
use vapo_sim::env::{Env, TaskKind};
use vapo_sim::render::Frame;

use crate::task::TaskError;

/// The target candidates of a scene.
pub trait TargetDetector: Send {
    /// The candidates in the scene `env` has just been reset to, `frame` being the static
    /// camera's view of it.
    fn centres(&mut self, env: &Env, frame: &Frame) -> Result<Vec<DetectedCentre>, TaskError>;
}

/// The method: the static camera's affordance centres.
impl TargetDetector for AffordanceDetector {
    fn centres(&mut self, env: &Env, frame: &Frame) -> Result<Vec<DetectedCentre>, TaskError> {
        let camera = &env.camera_rig().static_camera;
        Ok(self.detect_frame(frame, camera)?.centres)
    }
}

/// The simulator's ground truth as if detected: the drawer handle's centre (drawer task), or
/// the first grasp region of each placed object that has one. A real robot has no such
/// detector, so no policy run uses it: it is for tests, the bench and ablations of the
/// approach.
#[derive(Clone, Copy, Debug, Default)]
pub struct GroundTruthTargets;

impl TargetDetector for GroundTruthTargets {
    fn centres(&mut self, env: &Env, _frame: &Frame) -> Result<Vec<DetectedCentre>, TaskError> {
        let world = env.world().expect("the env was just reset");
        let drawer = (env.config().task == TaskKind::Drawer)
            .then(|| world.drawer().zip(world.drawer_pose()))
            .flatten();
        let points: Vec<Point3<f64>> = match drawer {
            Some((drawer, pose)) => vec![pose * drawer.handle_centre],
            None => world
                .objects()
                .iter()
                .enumerate()
                .filter(|(_, object)| !object.spec.grasp_regions.is_empty())
                .map(|(i, object)| object.spec.grasp_pose_topdown(0, &world.object_pose(i)).0)
                .collect(),
        };
        Ok(points
            .into_iter()
            .map(|point| DetectedCentre {
                pixel: [0.0, 0.0],
                score: 1.0,
                robustness: 1.0,
                n_pixels: 0,
                world: Some(point),
            })
            .collect())
    }
}
