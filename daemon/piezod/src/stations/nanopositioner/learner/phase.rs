//! Where a learner is: its [`Phase`], with the learning it runs (the
//! updater, the tuner, the model, the progress that tells a stall).

use control_core::C64;
use control_core::iic::{IicUpdater, Tuner};
use protocol::LearnerState;

/// Where the learner is, with what it has there. The state its stats
/// publish is made from it (the learner's `state`), never read back.
#[derive(Debug)]
pub(super) enum Phase {
    /// The PRBS plays and is recorded: G_m comes from it.
    Identifying,
    /// Identified, holding still until `Learners` starts every axis.
    Waiting,
    /// Learning on the identified model (off while learning is switched
    /// off; stalled when it gets nowhere).
    Learning(Box<Learning>),
    /// Stopped by a failure, with the learning it stopped, if any (a roll
    /// back keeps it: new ρ/φ resume it).
    Halted(Option<Box<Learning>>),
}

impl Phase {
    /// The state published for this phase, with learning switched on or off.
    pub(super) fn state(&self, enabled: bool) -> LearnerState {
        match self {
            Self::Identifying => LearnerState::Identifying,
            Self::Waiting => LearnerState::Waiting,
            Self::Learning(_) if !enabled => LearnerState::Off,
            Self::Learning(l) if l.stalled => LearnerState::Stalled,
            Self::Learning(_) => LearnerState::Learning,
            Self::Halted(_) => LearnerState::Halted,
        }
    }

    /// The learning there is, running or halted.
    pub(super) fn learning(&self) -> Option<&Learning> {
        match self {
            Self::Learning(l) | Self::Halted(Some(l)) => Some(l),
            _ => None,
        }
    }

    pub(super) fn learning_mut(&mut self) -> Option<&mut Learning> {
        match self {
            Self::Learning(l) | Self::Halted(Some(l)) => Some(l),
            _ => None,
        }
    }

    /// The learning there is, taken out (the phase becomes `Halted(None)`
    /// until the caller sets the next).
    pub(super) fn take_learning(&mut self) -> Option<Box<Learning>> {
        match std::mem::replace(self, Self::Halted(None)) {
            Self::Learning(l) | Self::Halted(Some(l)) => Some(l),
            other => {
                *self = other;
                None
            }
        }
    }
}

/// Learning on the model of the last identification (whose Ĥ gives a new
/// G_m when C_fb changes).
#[derive(Debug)]
pub(super) struct Learning {
    pub(super) updater: IicUpdater,
    pub(super) tuner: Tuner,
    /// G_m as identified, or recomputed for a new C_fb gain.
    pub(super) g_m: Vec<C64>,
    pub(super) progress: Progress,
    /// The last trials made no progress (see [`LearnerState::Stalled`]).
    pub(super) stalled: bool,
}

/// Whether learning gets anywhere (see [`LearnerState::Stalled`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Progress {
    pub(super) first_rms_nm: f64,
    pub(super) best_rms_nm: f64,
    pub(super) since_best: u32,
}

impl Progress {
    pub(super) const NONE: Self = Self { first_rms_nm: f64::NAN, best_rms_nm: f64::INFINITY, since_best: 0 };

    /// Takes one trial's error; whether learning is stalled after it.
    pub(super) fn observe(&mut self, rms_nm: f64, stall_iterations: u32) -> bool {
        if self.first_rms_nm.is_nan() {
            self.first_rms_nm = rms_nm;
        }
        if rms_nm < 0.99 * self.best_rms_nm {
            (self.best_rms_nm, self.since_best) = (rms_nm, 0);
        } else {
            self.since_best = self.since_best.saturating_add(1);
        }
        self.since_best >= stall_iterations && self.best_rms_nm > 0.5 * self.first_rms_nm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_published_state_is_made_from_the_phase() {
        let g_m = vec![C64::new(1.0, 0.0); 5];
        let learning = |stalled| {
            let updater = IicUpdater::new(8, &g_m, &[0.5; 5], &[1.0; 5], 3.0).unwrap();
            let tuner = Tuner::new(&[0.5; 5], &[1.0; 5], 1.0);
            Box::new(Learning { updater, tuner, g_m: g_m.clone(), progress: Progress::NONE, stalled })
        };
        assert_eq!(Phase::Learning(learning(false)).state(true), LearnerState::Learning);
        assert_eq!(Phase::Learning(learning(true)).state(true), LearnerState::Stalled);
        assert_eq!(Phase::Learning(learning(true)).state(false), LearnerState::Off);
        assert_eq!(Phase::Halted(Some(learning(false))).state(true), LearnerState::Halted);
        // Taking the learning out of a halt keeps it; a phase without one gives none and stays.
        let mut halted = Phase::Halted(Some(learning(false)));
        assert!(halted.take_learning().is_some() && halted.learning().is_none());
        let mut waiting = Phase::Waiting;
        assert!(waiting.take_learning().is_none());
        assert_eq!(waiting.state(true), LearnerState::Waiting);
    }

    #[test]
    fn no_progress_is_a_stall_and_convergence_is_not() {
        // ρ = 0: the error stays where it started.
        let mut stuck = Progress::NONE;
        let flags: Vec<bool> = (0..12).map(|_| stuck.observe(1563.0, 10)).collect();
        assert!(!flags[9] && flags[10], "stalled after 10 iterations without progress: {flags:?}");
        // Learning down to a floor: the error fell by far more than half.
        let mut learning = Progress::NONE;
        let converged = (0..40).map(|i| learning.observe((1563.0 * 0.5f64.powi(i)).max(2.3), 10)).last();
        assert_eq!(converged, Some(false), "a converged learner is not stalled");
        // New progress ends a stall.
        assert!(!stuck.observe(1000.0, 10));
    }
}
