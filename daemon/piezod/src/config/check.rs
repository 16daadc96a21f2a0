//! [`Config::check`]: everything that can be known of a profile before
//! anything is built or allocated, and the profile by stage it makes.

use super::bounds;
use super::profile::{Config, StageKind};
use super::rules;
use super::stages::{NanopositionerProfile, Profile, WalkingProfile};
use crate::error::Error;

impl Config {
    /// Every value within its bound, the cross-field rules, the sizes
    /// within the memory budget: what can be known before anything is built
    /// or allocated. Returns the profile by stage, with the warnings of
    /// protective limits switched off and of combinations known to perform
    /// badly. The one place the stage is decided.
    pub fn check(&self) -> Result<Profile, Error> {
        let warnings = bounds::check(self)?;
        rules::check(self)?;
        Ok(match self.stage {
            StageKind::WalkingPiezo => Profile::WalkingPiezo(Box::new(WalkingProfile::of(self, warnings)?)),
            StageKind::Nanopositioner => Profile::Nanopositioner(Box::new(NanopositionerProfile::of(self, warnings)?)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use control_core::rt::LearningPosition;

    #[test]
    fn l_after_the_memory_with_the_raw_n_is_warned_of_and_the_default_is_not() {
        let mut cfg = Config::default();
        let warnings = |cfg: &Config| cfg.check().unwrap().common().warnings.clone();
        assert_eq!(warnings(&cfg), Vec::<String>::new());
        cfg.repetitive.delay_smoothing_hz = 0.0;
        let warned = warnings(&cfg);
        assert!(warned.len() == 1 && warned[0].contains("after-memory"), "{warned:?}");
        cfg.repetitive.learning_filter_position = LearningPosition::BeforeMemory;
        assert_eq!(warnings(&cfg), Vec::<String>::new(), "the printed realisation takes the raw N");
    }
}
