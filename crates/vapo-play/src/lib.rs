//! vapo-play
