//! Seeded domain randomisation of the look of a scene: colours, light and camera poses.

use super::camera::CameraRig;
use super::raster::RendererConfig;
use super::RenderError;
use crate::math::{Iso, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, UnitSphere};
use serde::{Deserialize, Serialize};

/// Random-stream layout of one seed: poses and light, the table, then one stream per seg id.
const POSE_STREAM: u64 = 0;
const TABLE_STREAM: u64 = 1;
const FIRST_OBJECT_STREAM: u64 = 2;

/// How much to perturb; every amount is a bound of a uniform draw in [-amount, amount].
/// All zero (the default) changes nothing.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomization {
    /// Per-channel offset of an object's colour, in colour units (0-255).
    pub object_color_jitter: f64,
    /// Per-channel offset of the table's colour, in colour units (0-255).
    pub table_color_jitter: f64,
    /// Rotation of the light direction about a random axis.
    pub light_dir_jitter_deg: f64,
    /// Per-axis offset of each camera, in its own frame.
    pub camera_translation_jitter_mm: f64,
    /// Rotation of each camera about a random axis through its optical centre.
    pub camera_rotation_jitter_deg: f64,
}

impl Randomization {
    /// Draws one perturbation; the same seed always gives the same draw.
    pub fn sample(&self, seed: u64) -> Result<Perturbation, RenderError> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(POSE_STREAM);
        let light_rotation = random_rotation(&mut rng, self.light_dir_jitter_deg);
        let mut camera_offset = || {
            let mm = self.camera_translation_jitter_mm;
            let t = Vector3::from_fn(|_, _| symmetric(&mut rng, mm) / 1000.0);
            let r = random_rotation(&mut rng, self.camera_rotation_jitter_deg);
            Iso::from_parts(Translation3::from(t), r)
        };
        let static_cam_T_moved = camera_offset();
        let gripper_cam_T_moved = camera_offset();
        Ok(Perturbation {
            seed,
            object_color_jitter: self.object_color_jitter,
            table_color_jitter: self.table_color_jitter,
            light_rotation,
            static_cam_T_moved,
            gripper_cam_T_moved,
        })
    }

    pub fn validate(&self) -> Result<(), RenderError> {
        let bounds = [
            ("object_color_jitter", self.object_color_jitter, 255.0),
            ("table_color_jitter", self.table_color_jitter, 255.0),
            ("light_dir_jitter_deg", self.light_dir_jitter_deg, 180.0),
            (
                "camera_translation_jitter_mm",
                self.camera_translation_jitter_mm,
                1000.0,
            ),
            (
                "camera_rotation_jitter_deg",
                self.camera_rotation_jitter_deg,
                180.0,
            ),
        ];
        for (field, value, max) in bounds {
            if !(0.0..=max).contains(&value) {
                return Err(RenderError::config(
                    format!("randomization.{field}"),
                    format!("must be in [0, {max}], got {value}"),
                ));
            }
        }
        Ok(())
    }
}

/// One draw of a [`Randomization`], meant to be held fixed for an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Perturbation {
    seed: u64,
    object_color_jitter: f64,
    table_color_jitter: f64,
    pub light_rotation: UnitQuaternion<f64>,
    /// Static camera displacement in its own frame.
    pub static_cam_T_moved: Iso,
    /// Gripper camera displacement in its own frame (a perturbed mount).
    pub gripper_cam_T_moved: Iso,
}

impl Perturbation {
    /// The renderer config with the light direction rotated.
    pub fn renderer_config(&self, base: &RendererConfig) -> RendererConfig {
        let light = self.light_rotation * Vector3::from(base.light_dir);
        RendererConfig {
            light_dir: light.into(),
            ..base.clone()
        }
    }

    /// Both cameras moved; the gripper camera stays rigid on the hand, only its mount moves.
    pub fn camera_rig(&self, rig: &CameraRig) -> CameraRig {
        let mut moved = rig.clone();
        moved.static_camera = rig.static_camera.moved(&self.static_cam_T_moved);
        moved.gripper.tcp_T_cam = rig.gripper.tcp_T_cam * self.gripper_cam_T_moved;
        moved
    }

    /// An object's colour, offset by a draw that depends only on the seed and its seg id.
    pub fn object_color(&self, color: [u8; 3], seg_id: u32) -> [u8; 3] {
        self.jitter_color(
            color,
            FIRST_OBJECT_STREAM + seg_id as u64,
            self.object_color_jitter,
        )
    }

    pub fn table_color(&self, color: [u8; 3]) -> [u8; 3] {
        self.jitter_color(color, TABLE_STREAM, self.table_color_jitter)
    }

    fn jitter_color(&self, color: [u8; 3], stream: u64, amount: f64) -> [u8; 3] {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(stream);
        color.map(|c| {
            (c as f64 + symmetric(&mut rng, amount))
                .round()
                .clamp(0.0, 255.0) as u8
        })
    }
}

fn symmetric(rng: &mut ChaCha8Rng, amount: f64) -> f64 {
    if amount > 0.0 {
        rng.random_range(-amount..=amount)
    } else {
        0.0
    }
}

fn random_rotation(rng: &mut ChaCha8Rng, max_deg: f64) -> UnitQuaternion<f64> {
    let axis: [f64; 3] = UnitSphere.sample(rng);
    let angle = symmetric(rng, max_deg).to_radians();
    UnitQuaternion::from_scaled_axis(Vector3::from(axis) * angle)
}
