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
    /// or allocated. Returns the warnings of protective limits switched off
    /// and of combinations known to perform badly.
    pub fn check(&self) -> Result<Checked, Error> {
        let mut warnings = bounds::check(self)?;
        rules::check(self)?;
        warnings.extend(rules::warnings(self));
        let memory = MemoryBudget::of(self)?;
        Ok(Checked { warnings, memory })
    }
}

/// What [`Config::check`] found: warnings and the memory the profile needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    /// Protective limits the profile switched off, and combinations known
    /// to perform badly, one sentence each.
    pub warnings: Vec<String>,
    pub memory: MemoryBudget,
}

#[cfg(test)]
mod tests {
    use super::*;
    use control_core::rt::LearningPosition;

    #[test]
    fn l_after_the_memory_with_the_raw_n_is_warned_of_and_the_default_is_not() {
        let mut cfg = Config::default();
        assert_eq!(cfg.check().unwrap().warnings, Vec::<String>::new());
        cfg.repetitive.delay_smoothing_hz = 0.0;
        let warned = cfg.check().unwrap().warnings;
        assert!(warned.len() == 1 && warned[0].contains("after-memory"), "{warned:?}");
        cfg.repetitive.learning_filter_position = LearningPosition::BeforeMemory;
        assert_eq!(cfg.check().unwrap().warnings, Vec::<String>::new(), "the printed realisation takes the raw N");
    }
}
