//! The two cameras of the setup. Labels, models and detections are per camera, and all of
//! them name it with [`Camera`].

use serde::{Deserialize, Serialize};

/// Which of the two cameras: the fixed static camera or the one on the gripper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Camera {
    Static,
    Gripper,
}

impl Camera {
    pub const BOTH: [Camera; 2] = [Camera::Static, Camera::Gripper];

    pub fn name(self) -> &'static str {
        vapo_io::config::serde_name(&self)
    }
}

vapo_io::named_by_serde!(Camera, "camera");
