//! vapo-agent
