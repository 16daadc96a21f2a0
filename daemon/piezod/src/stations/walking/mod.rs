//! The walking piezo's station: one control cycle against any
//! [`WalkingStage`] — read, check, control, write. The daemon's RT loop and
//! `piezoctl simulate` both drive it, so what is simulated is exactly what
//! runs. Its changes ([`WalkingChange`]) are validated off the RT thread by
//! the [`Validator`].

mod change;
mod reference;
mod validator;

use control_core::rt::{ControlChange, ControlOutput, DelayEstimate, RcState, RcTrip, WalkingPiezoController};
use hal::{CapacitiveSensor as _, CycleIo as _, DAC_CHANNELS, Encoder as _, Error as _, PiezoDac as _};
use protocol::messages::{
    FLAG_AT_TRAVEL_LIMIT, FLAG_DELAY_CLAMPED, FLAG_INPUTS_HELD, FLAG_LEARNING_STAGED, FLAG_RC_ACTIVE, FLAG_RC_TRIPPED,
    TelemetrySample,
};

use super::{DeviceInfo, SetStage, Tap, WalkingStage, hold_cycle};
use crate::config::Rate;
use crate::rt::{EventKind, FaultReason, IoRecord, RtStation};
pub use change::{WALKING_CHANGE, WalkingChange};
pub use reference::MotionReference;
pub use validator::{Baseline, Validator};

/// The protective limits of a cycle: sensor plausibility, following
/// error, soft travel.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Largest credible change of the encoder reading in one cycle.
    pub encoder_jump_nm: f64,
    /// Cycles with an identical encoder count, while the legs are commanded
    /// to move, before the encoder counts as stuck (0: never).
    pub stuck_cycles: u64,
    /// Largest |r − y| (LinuxCNC's FERROR).
    pub following_error_nm: f64,
    /// Soft travel limits `[min, max]`: the reference never leaves them.
    pub travel_nm: (f64, f64),
}

/// What one healthy cycle measured and commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleSample {
    pub k: u64,
    pub r_nm: f64,
    pub y_nm: f64,
    pub capacitive_nm: f64,
    pub out: ControlOutput,
    /// The readings were new (not a ridden-through frame's repeat).
    pub fresh: bool,
}

/// The stage, its controller and the reference, as one cycle-able unit.
/// Serialised without its stage: the flight recorder's checkpoint.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(bound(deserialize = "S: Default"))]
pub struct WalkingStation<S> {
    #[serde(skip)]
    stage: Tap<S>,
    controller: WalkingPiezoController,
    reference: MotionReference,
    limits: Limits,
    safe_v: [f64; DAC_CHANNELS],
    k: u64,
    last_counts: Option<i64>,
    same_counts: u64,
    last_volts: [f64; DAC_CHANNELS],
    /// The supervisor's trip already reported (an event per new trip).
    reported_trip: Option<RcTrip>,
}

impl<S: WalkingStage> WalkingStation<S> {
    pub fn new(
        stage: S,
        controller: WalkingPiezoController,
        velocity_nm_s: f64,
        rate: Rate,
        limits: Limits,
        safe_v: f64,
    ) -> Self {
        let safe_v = [safe_v; DAC_CHANNELS];
        Self {
            stage: Tap::new(stage),
            controller,
            reference: MotionReference::ramp(velocity_nm_s, rate, limits.travel_nm),
            limits,
            safe_v,
            k: 0,
            last_counts: None,
            same_counts: 0,
            last_volts: safe_v,
            reported_trip: None,
        }
    }

    /// The device's constants, for the flight recorder's header.
    pub fn device_info(&self) -> DeviceInfo {
        self.stage.walking_info()
    }

    pub fn controller(&self) -> &WalkingPiezoController {
        &self.controller
    }

    /// Applies a validated change between two cycles. Allocation-free.
    pub fn apply(&mut self, change: &WalkingChange) -> Result<(), &'static str> {
        match *change {
            WalkingChange::Control(ref c) => self.controller.apply(c),
            WalkingChange::Velocity { nm_s, delay_range } if nm_s.is_finite() => {
                self.recentre(delay_range)?;
                self.reference.set_velocity(self.k, nm_s);
                Ok(())
            }
            WalkingChange::MoveTo { target_nm, speed_nm_s, delay_range }
                if self.within_travel(target_nm) && speed_nm_s.is_finite() && speed_nm_s > 0.0 =>
            {
                self.recentre(delay_range)?;
                self.reference.move_to(self.k, target_nm, speed_nm_s);
                Ok(())
            }
            WalkingChange::Velocity { .. } | WalkingChange::MoveTo { .. } => {
                Err("non-finite motion or a target beyond the travel limits")
            }
        }
    }

    /// Whether `x_nm` lies within the soft travel limits (NaN does not).
    pub fn within_travel(&self, x_nm: f64) -> bool {
        let (lo, hi) = self.limits.travel_nm;
        (lo..=hi).contains(&x_nm)
    }

    fn recentre(&mut self, delay_range: Option<(usize, usize)>) -> Result<(), &'static str> {
        match delay_range {
            Some((min_samples, max_samples)) => {
                self.controller.apply(&ControlChange::DelayRange { min_samples, max_samples })
            }
            None => Ok(()),
        }
    }

    /// Starts the control over after a fault: the ramp restarts from the
    /// next measurement, the sensor checks forget their history, the
    /// repetitive part starts learning anew.
    pub fn restart(&mut self) {
        self.reference.restart(self.k);
        self.last_counts = None;
        self.same_counts = 0;
        self.controller.restart();
    }

    /// One control cycle. On `Err` nothing was written this cycle: the
    /// caller must drive the outputs safe ([`hold`](Self::hold)).
    #[inline]
    pub fn cycle(&mut self) -> Result<CycleSample, FaultReason> {
        let k = self.k;
        self.k += 1;
        self.stage.begin_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))?;
        let counts = self.stage.counts().map_err(|e| FaultReason::EncoderError(e.kind()))?;
        let capacitive_nm = self.stage.displacement_nm().map_err(|e| FaultReason::CapacitiveError(e.kind()))?;
        let velocity = self.reference.velocity_nm_s(k);
        // A ridden-through frame repeats the last readings: the loop runs
        // on them (its estimate held) and they are not checked again (the
        // same counts twice are no stuck encoder).
        let fresh = self.stage.inputs_fresh();
        if fresh {
            self.check_readings(counts, capacitive_nm, velocity != 0.0)?;
        }
        let y = counts as f64 * self.stage.nm_per_count();
        // Beyond the limits only the start (or a restart) can find the
        // stage: the reference stays inside them and the following-error
        // limit keeps the stage near it.
        if !self.reference.anchored() && !self.within_travel(y) {
            let (min_nm, max_nm) = self.limits.travel_nm;
            return Err(FaultReason::OutsideTravel { position_nm: y, min_nm, max_nm });
        }
        let r = self.reference.at(k, y);
        if (r - y).abs() > self.limits.following_error_nm {
            return Err(FaultReason::FollowingError {
                axis: "",
                error_nm: r - y,
                limit_nm: self.limits.following_error_nm,
            });
        }
        self.controller.set_motion(velocity);
        let out =
            self.controller.step(r, y).map_err(|_| FaultReason::NonFiniteReading { what: "encoder or reference" })?;
        self.stage.write_volts(&out.volts).map_err(|e| FaultReason::DacError(e.kind()))?;
        self.stage.end_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))?;
        // Only outputs the device took and sent are the legs' volts.
        self.last_volts = out.volts;
        Ok(CycleSample { k, r_nm: r, y_nm: y, capacitive_nm, out, fresh })
    }

    /// `moving`: the legs are commanded to move (a held setpoint is not).
    fn check_readings(&mut self, counts: i64, capacitive_nm: f64, moving: bool) -> Result<(), FaultReason> {
        if !capacitive_nm.is_finite() {
            return Err(FaultReason::NonFiniteReading { what: "capacitive sensor" });
        }
        if let Some(last) = self.last_counts {
            let delta_nm = (counts - last) as f64 * self.stage.nm_per_count();
            if delta_nm.abs() > self.limits.encoder_jump_nm {
                return Err(FaultReason::EncoderJump { delta_nm, limit_nm: self.limits.encoder_jump_nm });
            }
            self.same_counts = if counts == last && moving { self.same_counts + 1 } else { 0 };
            if self.limits.stuck_cycles > 0 && self.same_counts >= self.limits.stuck_cycles {
                return Err(FaultReason::EncoderStuck { cycles: self.same_counts });
            }
        }
        self.last_counts = Some(counts);
        Ok(())
    }

    /// A cycle that only writes `volts` (safe values, or a step of the stop
    /// ramp) and keeps the process image running. Errors are returned for the
    /// record; in Fault there is nothing further to do about them.
    #[inline]
    pub fn hold(&mut self, volts: [f64; DAC_CHANNELS]) -> Result<(), FaultReason> {
        self.k += 1;
        hold_cycle(&mut self.stage, volts, &mut self.last_volts, |_| Ok(()))
    }
}

impl<S> SetStage<S> for WalkingStation<S> {
    fn set_stage(&mut self, stage: S) {
        self.stage = Tap::new(stage);
    }
}

impl<S: WalkingStage> RtStation for WalkingStation<S> {
    type Change = WalkingChange;

    fn start(&mut self) -> Result<(), FaultReason> {
        self.stage.start().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))
    }

    fn recover(&mut self) -> Result<bool, FaultReason> {
        self.stage.recover().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))
    }

    fn phase_correction_ns(&self) -> i64 {
        self.stage.phase_correction_ns()
    }

    #[inline]
    fn run_cycle(&mut self, wake_ns: i64) -> Result<TelemetrySample, FaultReason> {
        let s = self.cycle()?;
        Ok(TelemetrySample {
            k: s.k,
            t_ns: wake_ns,
            r_nm: s.r_nm,
            y_nm: s.y_nm,
            e_nm: s.out.e_nm,
            w_nm: s.out.w_nm,
            u_hz: s.out.u_hz,
            alpha_rad: s.out.alpha_rad,
            capacitive_nm: s.capacitive_nm,
            volts: s.out.volts,
            delay_samples: s.out.delay.and_then(DelayEstimate::samples).unwrap_or(0) as u32,
            flags: rc_flags(&self.controller, s.out.delay)
                | if self.reference.at_limit(s.k) { FLAG_AT_TRAVEL_LIMIT } else { 0 }
                | if s.fresh { 0 } else { FLAG_INPUTS_HELD },
            ..TelemetrySample::default()
        })
    }

    fn hold(&mut self, volts: [f64; DAC_CHANNELS]) -> Result<(), FaultReason> {
        WalkingStation::hold(self, volts)
    }

    fn apply(&mut self, change: WalkingChange) -> Result<(), &'static str> {
        WalkingStation::apply(self, &change)
    }

    fn restart(&mut self) {
        WalkingStation::restart(self)
    }

    fn change_name(change: &WalkingChange) -> &'static str {
        change.name()
    }

    fn take_event(&mut self) -> Option<EventKind> {
        let trip = self.controller.repetitive_controller().and_then(|rc| rc.trip());
        if trip == self.reported_trip {
            return None;
        }
        self.reported_trip = trip;
        trip.map(EventKind::RcTripped)
    }

    fn last_volts(&self) -> [f64; DAC_CHANNELS] {
        self.last_volts
    }

    fn safe_volts(&self) -> [f64; DAC_CHANNELS] {
        self.safe_v
    }

    fn take_io(&mut self) -> IoRecord {
        self.stage.take(self.last_volts)
    }
}

fn rc_flags(controller: &WalkingPiezoController, delay: Option<DelayEstimate>) -> u32 {
    let mut flags = 0;
    if let Some(rc) = controller.repetitive_controller() {
        if rc.state() == RcState::Active {
            flags |= FLAG_RC_ACTIVE;
        }
        if rc.trip().is_some() {
            flags |= FLAG_RC_TRIPPED;
        }
        if rc.learning_staged() {
            flags |= FLAG_LEARNING_STAGED;
        }
    }
    if matches!(delay, Some(DelayEstimate::Clamped { .. })) {
        flags |= FLAG_DELAY_CLAMPED;
    }
    flags
}
