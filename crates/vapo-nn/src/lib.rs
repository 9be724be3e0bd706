//! `vapo-nn`: the neural-network pieces that the affordance model and the agent share, on tch.
//!
//! [`optim`]: Adam with a state that can be checkpointed, so that a resumed run continues
//! exactly.

pub mod optim;
