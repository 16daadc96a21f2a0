//! Simulations in virtual time of piezod's own stations against the
//! simulated stages: what is simulated is exactly what runs.

pub mod nanopositioner;
pub mod walking;
pub mod wave;
