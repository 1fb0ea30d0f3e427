//! Simulator (being written).
pub mod radiance;
pub mod rng;
