//! The two cameras of the setup. Labels, models and detections are per camera, and all of
//! them name it with [`Camera`].

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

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
        match self {
            Camera::Static => "static",
            Camera::Gripper => "gripper",
        }
    }
}

impl fmt::Display for Camera {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("unknown camera '{0}' (expected static or gripper)")]
pub struct UnknownCamera(pub String);

impl FromStr for Camera {
    type Err = UnknownCamera;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Camera::BOTH
            .into_iter()
            .find(|camera| camera.name() == name)
            .ok_or_else(|| UnknownCamera(name.to_owned()))
    }
}
