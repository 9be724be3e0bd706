//! `vapo-agent`: SAC, the replay buffer, networks, the model-based approach, VAPO and the
//! local-SAC baseline.
//!
//! [`approach`]: static-camera centres to a target point and the scripted motion above it;
//! [`reward`]: the local policy's reward and the gripper camera's target refinement;
//! [`task`]: one episode of the local task (approach, hand-over, neighbourhood), for VAPO and
//! local-SAC alike.

pub mod approach;
pub mod eval;
pub mod reward;
pub mod task;
