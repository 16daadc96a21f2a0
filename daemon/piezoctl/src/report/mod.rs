//! How runs are shown: text, CSV and PNG plots.

pub mod plot;
pub mod recording;
pub mod sim;
