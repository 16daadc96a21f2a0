//! The loop's lifecycle, one cycle at a time and without the clock: what
//! the RT loop does between waking and sleeping (Active → Fault/Stopping,
//! the safe hold, the stop ramp, changes and clear-fault between cycles).
//! The clock's and the signals' decisions come in as arguments, so replay
//! runs exactly this code on a recording's decisions.

use hal::DAC_CHANNELS;
use protocol::State;
use protocol::messages::TelemetrySample;

use super::events::{EventKind, RtEvent};
use super::lifecycle::FaultReason;
use super::shared::RtShared;
use super::station::{LoopCommand, RtStation};

/// What a cycle's step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The Active cycle's sample.
    pub sample: Option<TelemetrySample>,
    /// The loop is done (stopped, or asked to stop in Fault).
    pub end: bool,
    /// Commands taken from the change queue.
    pub changes: u8,
}

/// The lifecycle's bounds, in cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LifecycleLimits {
    /// The stop ramp's length.
    pub stop_ramp_cycles: u64,
    /// In Fault, consecutive cycles whose safe outputs the device did not
    /// confirm (written and sent) before the loop gives up: the link is dead,
    /// the loop ends and says so, and what holds the outputs then is the
    /// device's own watchdog.
    pub dead_link_cycles: u64,
    /// After a clear-fault request, cycles the stage may take to come back
    /// into operation (`RtStation::recover`) before the request lapses.
    pub recover_cycles: u64,
}

/// The lifecycle in a flight-recorder checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LifecycleState {
    /// `protocol::State`.
    pub state: u32,
    pub ramp_from: [f64; DAC_CHANNELS],
    pub ramp_k: u64,
    pub unsafe_cycles: u64,
    pub fault: u8,
    pub faults_cleared: u64,
    pub k: u64,
    /// Cycles left for a clear-fault request's recovery (0: none asked).
    #[serde(default)]
    pub recovering: u64,
}

/// The lifecycle's state between two cycles (fixed size).
#[derive(Debug)]
pub struct Lifecycle {
    state: State,
    ramp_from: [f64; DAC_CHANNELS],
    ramp_k: u64,
    limits: LifecycleLimits,
    /// Consecutive cycles in Fault whose safe write failed (0: it holds).
    unsafe_cycles: u64,
    /// The fault the loop is in (`None` after a cleared one).
    pub fault: Option<FaultReason>,
    /// The code of a fault the loop was resumed in (a checkpoint keeps the
    /// code, not the reason), until it is cleared.
    resumed_fault: u8,
    pub faults_cleared: u64,
    /// Cycles left for a clear-fault request's recovery (0: none asked).
    recovering: u64,
    /// The cycle (the k of the next) and the wake time, for event records.
    pub k: u64,
    pub now_ns: i64,
}

impl Lifecycle {
    /// Enters Active from Inactive, stamped `now_ns`.
    pub fn start<T: RtStation>(
        station: &T,
        limits: LifecycleLimits,
        now_ns: i64,
        shared: &RtShared<T::Change>,
    ) -> Self {
        let mut l = Self {
            state: State::Inactive,
            ramp_from: station.last_volts(),
            ramp_k: 0,
            limits,
            unsafe_cycles: 0,
            fault: None,
            resumed_fault: 0,
            faults_cleared: 0,
            recovering: 0,
            k: 0,
            now_ns,
        };
        l.state = l.enter(State::Active, shared);
        l
    }

    /// What a checkpoint keeps of the lifecycle.
    pub fn checkpoint(&self) -> LifecycleState {
        LifecycleState {
            state: self.state as u32,
            ramp_from: self.ramp_from,
            ramp_k: self.ramp_k,
            unsafe_cycles: self.unsafe_cycles,
            fault: self.fault_code(),
            faults_cleared: self.faults_cleared,
            k: self.k,
            recovering: self.recovering,
        }
    }

    /// The lifecycle where a checkpoint left it.
    pub fn resume(s: &LifecycleState, limits: LifecycleLimits, now_ns: i64) -> Self {
        Self {
            state: State::try_from(s.state).unwrap_or(State::Active),
            ramp_from: s.ramp_from,
            ramp_k: s.ramp_k,
            limits,
            unsafe_cycles: s.unsafe_cycles,
            fault: None,
            resumed_fault: s.fault,
            faults_cleared: s.faults_cleared,
            recovering: s.recovering,
            k: s.k,
            now_ns,
        }
    }

    /// The fault's code ([`FaultReason::code`], 0: none).
    pub fn fault_code(&self) -> u8 {
        self.fault.map_or(self.resumed_fault, |f| f.code())
    }

    pub fn state(&self) -> State {
        self.state
    }

    /// Consecutive cycles, up to now, whose safe outputs the device did not
    /// confirm (0: they hold).
    pub fn unconfirmed_cycles(&self) -> u64 {
        self.unsafe_cycles
    }

    #[inline]
    pub fn event<C>(&self, kind: EventKind, shared: &RtShared<C>) {
        shared.events.push(RtEvent { k: self.k, t_ns: self.now_ns, kind });
    }

    /// Moves the lifecycle to `to` and says so.
    fn enter<C>(&mut self, to: State, shared: &RtShared<C>) -> State {
        shared.set_state(to);
        self.event(EventKind::State { from: self.state, to }, shared);
        self.state = to;
        to
    }

    /// A fault while Active: outputs to their safe values in the same
    /// cycle, the reason kept. Not Active: nothing to do (false).
    pub fn fault<T: RtStation>(&mut self, reason: FaultReason, station: &mut T, shared: &RtShared<T::Change>) -> bool {
        if self.state != State::Active {
            return false;
        }
        let held = station.hold(station.safe_volts());
        self.fault = Some(reason);
        self.resumed_fault = 0;
        self.event(EventKind::Fault { reason, safe_written: held.is_ok() }, shared);
        if let Err(e) = held {
            self.unsafe_cycles = 1;
            self.event(EventKind::SafeWriteFailed(e), shared);
        }
        self.enter(State::Fault, shared);
        true
    }

    /// One cycle's work after waking; `stop`: a stop was requested.
    pub fn step<T: RtStation>(&mut self, station: &mut T, stop: bool, shared: &RtShared<T::Change>) -> Step {
        let mut step = Step { sample: None, end: false, changes: 0 };
        match self.state {
            State::Active if stop => {
                self.enter(State::Stopping, shared);
                self.ramp_from = station.last_volts();
            }
            State::Active => {
                // A clear-fault request while active has nothing to clear.
                let _ = self.apply_changes(station, shared, &mut step.changes);
                match station.run_cycle(self.now_ns) {
                    Ok(s) => step.sample = Some(s),
                    Err(reason) => {
                        self.fault(reason, station, shared);
                    }
                }
                if let Some(kind) = station.take_event() {
                    self.event(kind, shared);
                }
            }
            State::Fault if stop => step.end = true,
            State::Fault => {
                if self.apply_changes(station, shared, &mut step.changes) {
                    self.recovering = self.limits.recover_cycles.max(1);
                }
                if self.recovering > 0 && self.try_clear(station, shared) {
                    return step;
                }
                // Retried every cycle: a device that refused the safe
                // write may take it later; the record says when.
                let held = station.hold(station.safe_volts());
                if held.is_ok() && self.unsafe_cycles > 0 {
                    self.event(EventKind::SafeWriteRecovered { cycles: self.unsafe_cycles }, shared);
                    self.unsafe_cycles = 0;
                } else if let Err(reason) = held {
                    if self.unsafe_cycles == 0 {
                        self.event(EventKind::SafeWriteFailed(reason), shared);
                    }
                    self.unsafe_cycles += 1;
                    if self.unsafe_cycles >= self.limits.dead_link_cycles.max(1) {
                        self.event(EventKind::LinkDead { cycles: self.unsafe_cycles, reason }, shared);
                        step.end = true;
                    }
                }
            }
            _ => {}
        }
        if self.state == State::Stopping {
            step.end = self.ramp(station, shared);
        }
        step
    }

    /// A clear-fault request's cycle: the stage asked whether it is back
    /// (`RtStation::recover`); if so the loop starts over, Active, with one
    /// safe hold (true); if not it stays in Fault until the request lapses.
    fn try_clear<T: RtStation>(&mut self, station: &mut T, shared: &RtShared<T::Change>) -> bool {
        let answer = station.recover();
        if let Ok(true) = answer {
            self.recovering = 0;
            station.restart();
            self.fault = None;
            self.resumed_fault = 0;
            self.faults_cleared += 1;
            self.enter(State::Active, shared);
            let _ = station.hold(station.safe_volts());
            return true;
        }
        if self.recovering == self.limits.recover_cycles.max(1) {
            self.event(EventKind::Recovering, shared);
        }
        self.recovering -= 1;
        if self.recovering == 0 {
            let cycles = self.limits.recover_cycles.max(1);
            self.event(EventKind::RecoveryGaveUp { cycles, reason: answer.err() }, shared);
        }
        false
    }

    /// One step of the safe-stop ramp; true when it has arrived.
    fn ramp<T: RtStation>(&mut self, station: &mut T, shared: &RtShared<T::Change>) -> bool {
        self.ramp_k += 1;
        let f = (self.ramp_k as f64 / self.limits.stop_ramp_cycles.max(1) as f64).min(1.0);
        let safe = station.safe_volts();
        let mut v = self.ramp_from;
        for (vi, si) in v.iter_mut().zip(safe) {
            *vi += f * (si - *vi);
        }
        if let Err(reason) = station.hold(v) {
            self.event(EventKind::SafeWriteFailed(reason), shared);
        }
        f >= 1.0
    }

    /// The safe point: between two cycles, before the sensors are read.
    /// Returns whether a clear-fault request was among the changes.
    fn apply_changes<T: RtStation>(&self, station: &mut T, shared: &RtShared<T::Change>, taken: &mut u8) -> bool {
        let mut clear = false;
        while let Some(command) = shared.changes.pop() {
            *taken = taken.saturating_add(1);
            match command {
                LoopCommand::ClearFault => clear = true,
                LoopCommand::Station(change) => {
                    let what = T::change_name(&change);
                    // Validated off this thread; a refusal here would be a
                    // bug there, and leaves the station unchanged.
                    match station.apply(change) {
                        Ok(()) => {
                            shared.changes_applied.fetch_add(1, std::sync::atomic::Ordering::Release);
                            if T::LOG_CHANGES {
                                self.event(EventKind::ChangeApplied { what }, shared);
                            }
                        }
                        Err(reason) => self.event(EventKind::ChangeRefused { what, reason }, shared),
                    }
                }
            }
        }
        clear
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stations::walking::WalkingChange;

    /// A station whose cycles fail while `failing` and whose stage says
    /// "not yet" to the first `not_ready` recover calls.
    struct Flaky {
        failing: bool,
        not_ready: u32,
        asked: u32,
    }

    impl RtStation for Flaky {
        type Change = WalkingChange;
        fn start(&mut self) -> Result<(), FaultReason> {
            Ok(())
        }
        fn run_cycle(&mut self, _: i64) -> Result<TelemetrySample, FaultReason> {
            if self.failing {
                Err(FaultReason::NonFiniteReading { what: "test" })
            } else {
                Ok(TelemetrySample::default())
            }
        }
        fn hold(&mut self, _: [f64; DAC_CHANNELS]) -> Result<(), FaultReason> {
            Ok(())
        }
        fn apply(&mut self, _: WalkingChange) -> Result<(), &'static str> {
            Ok(())
        }
        fn recover(&mut self) -> Result<bool, FaultReason> {
            self.asked += 1;
            Ok(self.asked > self.not_ready)
        }
        fn restart(&mut self) {}
        fn last_volts(&self) -> [f64; DAC_CHANNELS] {
            [0.0; DAC_CHANNELS]
        }
        fn safe_volts(&self) -> [f64; DAC_CHANNELS] {
            [0.0; DAC_CHANNELS]
        }
        fn take_io(&mut self) -> super::super::blackbox::IoRecord {
            super::super::blackbox::IoRecord::default()
        }
        fn change_name(_: &WalkingChange) -> &'static str {
            "test"
        }
    }

    const LIMITS: LifecycleLimits = LifecycleLimits { stop_ramp_cycles: 1, dead_link_cycles: 100, recover_cycles: 5 };

    /// A lifecycle in Fault and its station, which now could run again.
    fn in_fault(not_ready: u32) -> (Lifecycle, Flaky, std::sync::Arc<RtShared<WalkingChange>>) {
        let shared = RtShared::new(16, 16);
        let mut station = Flaky { failing: true, not_ready, asked: 0 };
        let mut life = Lifecycle::start(&station, LIMITS, 0, &shared);
        life.step(&mut station, false, &shared);
        assert_eq!(life.state(), State::Fault);
        station.failing = false;
        (life, station, shared)
    }

    fn events(shared: &RtShared<WalkingChange>) -> Vec<EventKind> {
        std::iter::from_fn(|| shared.events.pop()).map(|e| e.kind).collect()
    }

    #[test]
    fn a_clear_fault_resumes_only_once_the_stage_says_it_is_ready() {
        let (mut life, mut station, shared) = in_fault(3);
        assert!(shared.submit(LoopCommand::ClearFault).is_ok());
        for cycle in 0..3 {
            life.step(&mut station, false, &shared);
            assert_eq!(life.state(), State::Fault, "cycle {cycle}: the stage is not back yet");
        }
        assert!(events(&shared).contains(&EventKind::Recovering));
        life.step(&mut station, false, &shared);
        assert_eq!((life.state(), life.faults_cleared, station.asked), (State::Active, 1, 4));
    }

    #[test]
    fn a_clear_fault_the_stage_does_not_answer_in_time_lapses_and_a_new_one_asks_again() {
        let (mut life, mut station, shared) = in_fault(u32::MAX);
        assert!(shared.submit(LoopCommand::ClearFault).is_ok());
        for _ in 0..10 {
            life.step(&mut station, false, &shared);
        }
        assert_eq!((life.state(), station.asked), (State::Fault, 5), "asked for recover_cycles (5) cycles only");
        let gave_up = EventKind::RecoveryGaveUp { cycles: 5, reason: None };
        assert!(events(&shared).contains(&gave_up));
        assert!(shared.submit(LoopCommand::ClearFault).is_ok());
        life.step(&mut station, false, &shared);
        assert_eq!(station.asked, 6, "a new request asks again");
    }
}
