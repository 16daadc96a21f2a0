//! The TOML configuration of a stage. Unknown keys are errors (a typo must
//! not silently fall back to a default); every parameter defaults to the
//! paper's value, so a file lists only what differs.

mod blackbox;
mod bounds;
mod budget;
mod check;
mod iic;
mod iic_axes;
mod iic_loop;
mod iic_settings;
mod profile;
mod rate;
mod rules;
mod stages;

pub use blackbox::{BlackboxConfig, DUMP_NAME_SUFFIX_BYTES};
pub use bounds::{Bound, SECTIONS, Section};
pub use budget::{MEMORY_BUDGET_BYTES, MemoryBudget};
pub use iic::{IicConfig, TrialError, trial_samples};
pub use iic_axes::{IicAxisConfig, LearningBins, Raster};
pub use iic_loop::{AxisLoop, IicLoop, POOL_BUFFERS, SPARE_BUFFERS};
pub use iic_settings::{AxisSettings, TrialSettings};
pub use profile::{
    Config, DaemonConfig, DesignConfig, EmulatedFault, EmulatedFaultKind, EmulatorConfig, HalBackend, LoopConfig,
    ON_TARGET_SETTLE_S, ON_TARGET_WINDOW_NM, ReferenceConfig, StageKind,
};
pub use rate::Rate;
pub use rules::MAX_INSTANCE_CHARS;
pub use stages::{Common, NanopositionerProfile, Profile, WalkingProfile};
