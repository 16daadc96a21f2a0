//! [`Config::check`]: everything that can be known of a profile before
//! anything is built or allocated.

use super::bounds;
use super::budget::MemoryBudget;
use super::profile::Config;
use super::rules;
use crate::error::Error;

impl Config {
    /// Every value within its bound, the sizes within the memory budget,
    /// the cross-field rules: what can be known before anything is built
    /// or allocated. Returns the warnings of protective limits switched off.
    pub fn check(&self) -> Result<Checked, Error> {
        let warnings = bounds::check(self)?;
        rules::check(self)?;
        let memory = MemoryBudget::of(self)?;
        Ok(Checked { warnings, memory })
    }
}

/// What [`Config::check`] found: warnings and the memory the profile needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    /// Protective limits the profile switched off, one sentence each.
    pub warnings: Vec<String>,
    pub memory: MemoryBudget,
}
