//! The nanopositioner's RT side of robust IIC: read every axis's
//! capacitive sensor, play each axis's trial (feedback + feed-forward),
//! write every amplifier input, all in one cycle. Everything that learns
//! runs on the learner thread; each axis exchanges whole buffers with its
//! learner (see [`super::player`] and [`super::link`]).

use std::sync::Arc;

use control_core::iic::IicTrial;
use hal::{
    CapacitiveSensors as _, CycleIo as _, DAC_CHANNELS, DigitalOutputs as _, Error as _, MAX_SENSOR_CHANNELS,
    PiezoDac as _,
};
use protocol::messages::{AxisSample, FLAG_OUTPUT_SATURATED, TelemetrySample};

use super::link::{FromRt, IicLink, ToAxis, ToRt};
use super::player::{AxisPlayer, Ramps};
use crate::rt::{FaultReason, IoRecord, RtStation};
use crate::stations::{DeviceInfo, NanopositionerStage, SetStage, Tap, hold_cycle};

/// What a non-finite reading of each axis's sensor is called (x's as on a
/// stage with one axis), and the axis a following error names on a stage
/// with several.
const SENSOR_NAMES: [&str; MAX_SENSOR_CHANNELS] = ["capacitive sensor", "capacitive sensor y", "capacitive sensor z"];
const AXIS_NAMES: [&str; MAX_SENSOR_CHANNELS] = ["x", "y", "z"];

/// The nanopositioner: its axes (x, then y and z when it has them), each
/// with its trial, in one cycle.
/// Serialised without its stage and links: the flight recorder's checkpoint.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(bound(deserialize = "S: Default"))]
pub struct IicStation<S> {
    #[serde(skip)]
    stage: Tap<S>,
    axes: heapless::Vec<AxisPlayer, MAX_SENSOR_CHANNELS>,
    safe_v: [f64; DAC_CHANNELS],
    last_volts: [f64; DAC_CHANNELS],
    /// Largest |r − y| of any axis before the loop faults (LinuxCNC's FERROR).
    following_error_nm: f64,
    /// The amplifier inputs' range (the device's `limits_v`).
    output_v: (f64, f64),
    k: u64,
}

impl<S: NanopositionerStage> IicStation<S> {
    /// One trial and link per axis, x first: axis i reads sensor channel i
    /// and drives DAC channel i + 1 (index i). Every axis starts on a zero
    /// reference with no feed-forward; its learner's first load follows.
    /// `None` for no axis, or more than the station holds.
    /// A switch of reference or feed-forward is smoothed by `ramps`.
    pub fn new(
        stage: S,
        axes: Vec<(IicTrial, Arc<IicLink>)>,
        safe_v: f64,
        following_error_nm: f64,
        ramps: Ramps,
    ) -> Option<Self> {
        let mut players = heapless::Vec::new();
        for (trial, link) in axes {
            players.push(AxisPlayer::new(trial, link, ramps)).ok()?;
        }
        if players.is_empty() {
            return None;
        }
        let safe_v = [safe_v; DAC_CHANNELS];
        Some(Self {
            output_v: stage.limits_v(),
            stage: Tap::new(stage),
            axes: players,
            safe_v,
            last_volts: safe_v,
            following_error_nm,
            k: 0,
        })
    }
}

impl<S: NanopositionerStage> IicStation<S> {
    /// The device's constants, for the flight recorder's header.
    pub fn device_info(&self) -> DeviceInfo {
        self.stage.axes_info()
    }
}

/// A restored checkpoint's players hand back to links of their own.
impl<S> SetStage<S> for IicStation<S> {
    fn set_stage(&mut self, stage: S) {
        self.stage = Tap::new(stage);
    }
}

impl<S: NanopositionerStage> RtStation for IicStation<S> {
    type Change = ToAxis;
    const LOG_CHANGES: bool = false;

    fn start(&mut self) -> Result<(), FaultReason> {
        self.stage.start().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))
    }

    #[inline]
    fn run_cycle(&mut self, wake_ns: i64) -> Result<TelemetrySample, FaultReason> {
        let k = self.k;
        self.k += 1;
        self.stage.begin_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))?;
        let mut y = [0.0; MAX_SENSOR_CHANNELS];
        for (i, axis) in self.axes.iter().enumerate() {
            y[i] = self.stage.displacement_nm_at(i).map_err(|e| FaultReason::CapacitiveError(e.kind()))?;
            if !y[i].is_finite() {
                return Err(FaultReason::NonFiniteReading { what: SENSOR_NAMES[i] });
            }
            let r = axis.reference_now();
            if (r - y[i]).abs() > self.following_error_nm {
                let axis = if self.axes.len() > 1 { AXIS_NAMES[i] } else { "" };
                let (error_nm, limit_nm) = (r - y[i], self.following_error_nm);
                return Err(FaultReason::FollowingError { axis, error_nm, limit_nm });
            }
        }
        let trial = self.axes[0].trial().trials_completed();
        let mut volts = [0.0; DAC_CHANNELS];
        let mut played = [None; MAX_SENSOR_CHANNELS];
        let mut flags = 0;
        for (i, axis) in self.axes.iter_mut().enumerate() {
            let p = axis.play(y[i]);
            // The device's range, not an error: a DAC refuses what lies beyond it.
            volts[i] = p.unlimited_v.clamp(self.output_v.0, self.output_v.1);
            flags |= p.flags | if volts[i] == p.unlimited_v { 0 } else { FLAG_OUTPUT_SATURATED };
            played[i] = Some(p);
        }
        let lines = played.iter().flatten().fold(0, |bits, p| bits | p.lines);
        self.stage.write_volts(&volts).map_err(|e| FaultReason::DacError(e.kind()))?;
        self.stage.write_lines(lines).map_err(|e| FaultReason::DacError(e.kind()))?;
        self.stage.end_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))?;
        // Only outputs the device took and sent are the DAC's volts.
        self.last_volts = volts;
        let mut sample = TelemetrySample { k, t_ns: wake_ns, volts, flags, lines, trial, ..TelemetrySample::default() };
        for (i, (axis, p)) in self.axes.iter_mut().zip(played).enumerate() {
            let Some(p) = p else { continue };
            axis.after(&p, volts[i], y[i]);
            let e = AxisSample { r_nm: p.r_nm, y_nm: y[i], e_nm: p.r_nm - y[i], feedforward_v: p.feedforward_v };
            match i {
                0 => {
                    (sample.r_nm, sample.y_nm, sample.e_nm) = (e.r_nm, e.y_nm, e.e_nm);
                    (sample.capacitive_nm, sample.feedforward_v) = (e.y_nm, e.feedforward_v);
                }
                _ => sample.more_axes[i - 1] = e,
            }
        }
        Ok(sample)
    }

    fn hold(&mut self, volts: [f64; DAC_CHANNELS]) -> Result<(), FaultReason> {
        self.k += 1;
        hold_cycle(&mut self.stage, volts, &mut self.last_volts, |s| {
            s.write_lines(0).map_err(|e| FaultReason::DacError(e.kind()))
        })
    }

    /// Never refuses: a load that does not fit goes back to the learner
    /// as `FromRt::Refused` (dropping it here would free on this thread),
    /// and so do the buffers of a message for an axis the station lacks
    /// (to x's learner, which recycles them).
    fn apply(&mut self, change: ToAxis) -> Result<(), &'static str> {
        // A line is driven from one axis: set on one, it leaves the others.
        if let ToRt::Trigger { line, .. } = change.message {
            for a in &mut self.axes {
                a.take(ToRt::Trigger { line, trigger: None });
            }
        }
        match self.axes.get_mut(change.axis.index()) {
            Some(axis) => axis.take(change.message),
            None => change.message.into_buffers(|b| self.axes[0].hand_back(FromRt::Spent(b))),
        }
        Ok(())
    }

    fn change_name(change: &ToAxis) -> &'static str {
        change.message.name()
    }

    /// Every axis's trial starts over (see `AxisPlayer::restart`).
    fn restart(&mut self) {
        self.axes.iter_mut().for_each(AxisPlayer::restart);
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

/// x's messages, for the tests below.
#[cfg(test)]
fn to_x(message: ToRt) -> ToAxis {
    ToAxis { axis: protocol::Axis::X, message }
}

#[cfg(test)]
mod tests {
    use super::super::link::ToRt;
    use super::*;
    use crate::rt::Call;
    use control_core::rt::{Biquad, Sos};
    use protocol::messages::{LINE_FRAME_CLOCK, LINE_LINE_CLOCK, LINE_PIXEL_CLOCK};
    use sim_hal::{NanopositionerSim, NanopositionerSimParams};

    fn station(n: usize, capacity: usize) -> (IicStation<NanopositionerSim>, Arc<IicLink>) {
        let zero = Sos::new(0.0, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: 0.0 }]).unwrap();
        let trial = IicTrial::with_capacity(zero, n, capacity).unwrap();
        let stage = NanopositionerSim::new(&NanopositionerSimParams::default(), 20_000.0).unwrap();
        let link = IicLink::new();
        let ramps = Ramps { reference_nm: 1e9, feedforward_fade_cycles: 1 };
        (IicStation::new(stage, vec![(trial, Arc::clone(&link))], 0.0, 1e9, ramps).unwrap(), link)
    }

    fn returned(link: &IicLink) -> Vec<FromRt> {
        std::iter::from_fn(|| link.from_rt.pop()).collect()
    }

    #[test]
    fn a_references_scan_clocks_drive_the_lines_from_its_boundary_and_a_hold_drives_them_low() {
        let (mut s, _link) = station(8, 8);
        s.run_cycle(0).unwrap();
        // Two pixels of two cycles a trace: a line is 8 cycles, a frame 2 lines.
        let clocks = Some(wave::ScanClocks { pixels: 2, lines: 2, pixel_samples: 2, width_samples: 1 });
        let load = ToRt::Load {
            feedforward: vec![0.0; 8],
            reference: Some(vec![0.0; 8]),
            clocks,
            feedback: None,
            trial_samples: 8,
            generation: 1,
        };
        s.apply(to_x(load)).unwrap();
        let before: Vec<u32> = (0..7).map(|_| s.run_cycle(0).unwrap().lines).collect();
        assert_eq!(before, [0; 7], "nothing before the boundary");
        let lines: Vec<u32> = (0..17).map(|_| s.run_cycle(0).unwrap().lines).collect();
        let (p, l, f) = (LINE_PIXEL_CLOCK, LINE_LINE_CLOCK, LINE_FRAME_CLOCK);
        let line = |first: u32| [first, 0, p, 0, 0, 0, 0, 0];
        let expected: Vec<u32> = line(p | l | f).into_iter().chain(line(p | l)).chain([p | l | f]).collect();
        assert_eq!(lines, expected);
        let io = s.take_io();
        assert!((0..io.n_calls as usize).any(|i| io.call_at(i) == Some((Call::WriteLines, 0))));
        assert_eq!(s.stage.inner().lines(), p | l | f, "the device took them");
        s.hold([0.0; DAC_CHANNELS]).unwrap();
        assert_eq!(s.stage.inner().lines(), 0, "held: every line low");
    }

    #[test]
    fn loads_switch_reference_and_feedforward_together_at_the_boundary() {
        let (mut s, link) = station(4, 8);
        s.run_cycle(0).unwrap();
        let mut ff = vec![0.0; 8];
        ff[..4].copy_from_slice(&[0.1, 0.2, 0.3, 0.4]);
        let reference = Some(vec![7.0; 8]);
        s.apply(to_x(ToRt::Load {
            feedforward: ff,
            reference,
            clocks: None,
            feedback: None,
            trial_samples: 4,
            generation: 1,
        }))
        .unwrap();
        // A later load without a reference keeps the staged one.
        let mut ff2 = vec![0.0; 8];
        ff2[..4].copy_from_slice(&[0.5; 4]);
        s.apply(to_x(ToRt::Load {
            feedforward: ff2,
            reference: None,
            clocks: None,
            feedback: None,
            trial_samples: 4,
            generation: 2,
        }))
        .unwrap();
        let mid: Vec<_> = (0..3).map(|_| s.run_cycle(0).unwrap()).collect();
        assert!(mid.iter().all(|t| t.r_nm == 0.0 && t.feedforward_v == 0.0), "nothing changes inside a trial");
        // The feed-forward continues from where it was and fades (here in one cycle).
        let next = s.run_cycle(0).unwrap();
        assert_eq!((next.r_nm, next.feedforward_v), (7.0, 0.0));
        let after = s.run_cycle(0).unwrap();
        assert_eq!((after.r_nm, after.feedforward_v), (7.0, 0.5));
        assert_eq!(s.axes[0].generation(), 2);
        let spent = returned(&link).iter().filter(|m| matches!(m, FromRt::Spent(_))).count();
        assert_eq!(spent, 3, "the zero feed-forward staged before, the first load's, and the old reference");
    }

    #[test]
    fn the_same_feedforward_loaded_again_plays_on_unchanged_across_the_boundary() {
        // A feed-forward that changes fast from sample to sample, as a
        // learned one does at a turn: a switch must fade from what the old
        // buffer would have played at that sample, not from the one before.
        let a = [0.1, 0.9, -0.4, 0.3];
        let load = |generation| {
            let mut ff = vec![0.0; 8];
            ff[..4].copy_from_slice(&a);
            ToRt::Load { feedforward: ff, reference: None, clocks: None, feedback: None, trial_samples: 4, generation }
        };
        let (mut s, _link) = station(4, 8);
        s.apply(to_x(load(1))).unwrap();
        let first: Vec<f64> = (0..8).map(|_| s.run_cycle(0).unwrap().feedforward_v).collect();
        // From zero: the switch's sample continues the zero buffer, then a.
        assert_eq!(first, [0.0, 0.0, 0.0, 0.0, 0.0, 0.9, -0.4, 0.3]);
        s.apply(to_x(load(2))).unwrap();
        let again: Vec<f64> = (0..4).map(|_| s.run_cycle(0).unwrap().feedforward_v).collect();
        assert_eq!(again, a, "nothing to fade: the played feed-forward is a, sample for sample");
    }

    #[test]
    fn a_load_that_does_not_fit_comes_back_refused_and_changes_nothing() {
        let (mut s, link) = station(4, 8);
        s.apply(to_x(ToRt::Load {
            feedforward: vec![0.0; 3],
            reference: None,
            clocks: None,
            feedback: None,
            trial_samples: 4,
            generation: 1,
        }))
        .unwrap();
        s.apply(to_x(ToRt::Load {
            feedforward: vec![0.0; 8],
            reference: None,
            clocks: None,
            feedback: None,
            trial_samples: 6,
            generation: 2,
        }))
        .unwrap();
        s.run_cycle(0).unwrap();
        let back = returned(&link);
        assert_eq!(back.len(), 2);
        assert!(back.iter().all(|m| matches!(m, FromRt::Refused { .. })), "{back:?}");
        assert!(!s.axes[0].trial().has_staged());
    }

    #[test]
    fn a_measured_trial_comes_back_in_a_spare_with_its_generation() {
        let (mut s, link) = station(4, 8);
        s.apply(to_x(ToRt::Spare(vec![0.0; 8]))).unwrap();
        for _ in 0..8 {
            s.run_cycle(0).unwrap(); // settle, then measure
        }
        match returned(&link).as_slice() {
            [FromRt::Captured { trial_samples: 4, generation: 0, error }] => assert_eq!(error.len(), 8),
            other => panic!("{other:?}"),
        }
    }
}
