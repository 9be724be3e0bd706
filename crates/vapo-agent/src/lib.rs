//! `vapo-agent`: SAC, the replay buffer, networks, the model-based approach, VAPO and the
//! local-SAC baseline. Empty until the policy issues are taken up; the crate exists so the
//! workspace shows the whole pipeline and its dependency order.
