//! Design-time numerics: models, discretisation, frequency responses, ZPETC,
//! FIR design and the DVRC stability criterion (8).
//!
//! Everything here may allocate and returns `Result<_, DesignError>`; the
//! outputs are turned into [`crate::rt`] filters for the real-time loop.
//!
//! Conventions: continuous polynomials are in `s`, discrete ones in `z⁻¹`,
//! both stored with ascending powers (`c[0] + c[1]·x + …`). Frequencies are
//! in Hz, sample times in s.

mod continuous;
mod criterion;
mod discrete;
mod discretize;
mod dvrc;
mod error;
mod fir_design;
mod freq;
mod poly;
mod spectral;
mod walking_controller;
mod zpetc;

pub use continuous::{ContinuousTf, Zpk};
pub use criterion::{CriterionGrid, CriterionReport, DelayRange, MAX_GRID_POINTS};
pub use discrete::DiscreteTf;
pub use discretize::{tustin, zoh};
pub use dvrc::{DvrcDesign, DvrcDesignParams, PiParams, QFilterParams, WalkingPiezoPlant};
pub use error::DesignError;
pub use fir_design::{Window, lowpass_fir};
pub use freq::{ClosedLoop, Margins, Peak, bandwidth_hz, feedback, lin_grid, log_grid, margins, peak};
pub use poly::Poly;
pub use spectral::{CrossSpectra, welch_psd, welch_spectra};
pub use walking_controller::{
    ActuatorParams, ControllerKind, ControllerPlan, RepetitiveParams, build_walking_controller,
};
pub use zpetc::{Zpetc, ZpetcOptions, zpetc};
