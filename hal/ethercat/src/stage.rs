//! The walking-piezo stage on EtherCAT, cycle by cycle. `end_cycle` sends
//! the outputs in one DC-synchronised process-data frame (`tx_rx_dc`: LRW +
//! the reference clock's FRMW + each subdevice's AL status) and checks its
//! answer: working counter, states, DC time, freshness. `begin_cycle`
//! decodes the inputs that frame brought back. Bring-up is `bringup.rs`.

use std::time::Duration;

use ethercrab::subdevice_group::{HasDc, Op};
use ethercrab::{DefaultLock, MainDevice, SubDeviceGroup, SubDeviceState};
use hal::{CapacitiveSensor, CycleIo, DAC_CHANNELS, Encoder, ErrorKind, ErrorType, PiezoDac};

use crate::al_status;
use crate::checks::{Breach, DcWindow, MissedFrames, Toggle};
use crate::config::EthercatConfig;
use crate::error::{EcError, Names};
use crate::layout::{Field, Layout};
use crate::link::{Link, Missed, now_ns};

pub const MAX_SUBDEVICES: usize = 16;

/// The per-second breach, named by the frame that tipped it: a late one
/// says "frame late" as the in-a-row breach does (`piezod probe` tells
/// lateness, this host's timing, from other failures by it).
const PER_S_LATE: &str = "frames lost or late, more within a second than ethercat.max_missed_frames_per_s, \
     the last one a frame late (no reply within ethercat.frame_timeout_us)";
const PER_S_LOST: &str =
    "frames lost or late, more within a second than ethercat.max_missed_frames_per_s, the last one lost";

/// A subdevice whose AL status does not come back: cut off, or back from a
/// power loss without the address bring-up gave it (terminals power up in
/// INIT, unaddressed), which this process does not redo.
const NO_ANSWER: &str = "does not answer at its station address (no AL status reply): cut off the bus, or back \
     from a power loss in INIT without its address, which takes a new bring-up (restart piezod)";

/// Counts of ±full scale of the 16-bit analogue terminals.
const FULL_SCALE_COUNTS: f64 = 32767.0;
pub const MAX_PDI: usize = 64;
/// ESC register of the AL status code: why a subdevice is not where it was asked to be.
const AL_STATUS_CODE: u16 = 0x0134;
/// AL control, and its value for "OP, error acknowledged".
const AL_CONTROL: u16 = 0x0120;
const AL_OP_ACKNOWLEDGED: u16 = 0x0018;
pub(crate) type OpGroup = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, Op, HasDc>;

/// The rig's stage.
pub struct EthercatStage {
    pub(crate) md: &'static MainDevice<'static>,
    pub(crate) group: OpGroup,
    pub(crate) link: Link,
    pub(crate) cfg: EthercatConfig,
    /// Where each value sits, from the mappings read over CoE.
    pub(crate) layout: Layout,
    pub(crate) names: Names,
    pub(crate) expected_wkc: u16,
    pub(crate) frame_timeout: Duration,
    pub(crate) period_ns: u64,
    pub(crate) out_counts: [i16; DAC_CHANNELS],
    pub(crate) counts: i64,
    pub(crate) last_raw: u32,
    /// The encoder's and the sensor's TxPDO toggles.
    pub(crate) toggles: [Toggle; 2],
    pub(crate) sensor_v: f64,
    /// The first status bit that says the sensor's or the encoder's value
    /// is invalid, as decoded this cycle.
    pub(crate) sensor_invalid: Option<&'static str>,
    pub(crate) encoder_invalid: Option<&'static str>,
    /// Where DC system time − host clock lies, as far as the cycles so far
    /// tell, and how far it may drift per cycle (1000 ppm of the period).
    pub(crate) dc_window: DcWindow,
    pub(crate) dc_drift_ns: i64,
    /// The cycle shift wanted (ns after SYNC0), and the next deadline's
    /// correction toward it.
    pub(crate) shift_ns: i64,
    pub(crate) phase_correction_ns: i64,
    pub(crate) phase_error_ns: i64,
    /// Lost or late frames, in a row and per second, and whether the last
    /// exchange brought new inputs (`false`: ridden through).
    pub(crate) missed: MissedFrames,
    pub(crate) fresh: bool,
    /// Each subdevice's AL state as the last frame that came back said.
    pub(crate) states: [SubDeviceState; MAX_SUBDEVICES],
    pub(crate) n_states: usize,
    /// Per subdevice, cycles since `recover` asked it back into OP (0: not
    /// asked).
    pub(crate) op_asked: [u32; MAX_SUBDEVICES],
    /// The last exchange's failure, reported again by `begin_cycle`.
    pub(crate) failed: Option<EcError>,
    /// Why each subdevice out of OP left it (its AL status code's text),
    /// read once per departure; cleared when it is back in OP.
    pub(crate) left_op: [Option<&'static str>; MAX_SUBDEVICES],
}

impl core::fmt::Debug for EthercatStage {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("EthercatStage").field("link", &self.link).field("interface", &self.cfg.interface).finish()
    }
}

impl EthercatStage {
    /// `f` in the inputs of the subdevice at `position`.
    fn input(&self, position: u16, f: Field) -> u64 {
        self.group.subdevice(self.md, usize::from(position)).map_or(0, |sd| f.read(&sd.inputs_raw()))
    }

    /// The first of `flags` set in the inputs at `position`.
    fn first_set(&self, position: u16, flags: &[Option<(&'static str, Field)>]) -> Option<&'static str> {
        flags.iter().flatten().find(|(_, f)| self.input(position, *f) != 0).map(|(name, _)| *name)
    }

    pub(crate) fn read_counter(&mut self) -> u32 {
        let position = self.cfg.encoder.position;
        self.encoder_invalid = self.first_set(position, &self.layout.encoder_invalid);
        self.input(position, self.layout.counter) as u32
    }

    pub(crate) fn decode_sensor(&mut self) {
        let s = &self.cfg.sensor;
        let raw = self.input(s.position, self.layout.value) as u16 as i16;
        self.sensor_v = f64::from(raw) / FULL_SCALE_COUNTS * s.full_scale_v;
        self.sensor_invalid = self.first_set(s.position, &self.layout.sensor_invalid);
    }

    /// One exchange. The first result says whether the outputs reached the
    /// DAC terminal (frame back, DAC in OP, working counter whole); the
    /// second is a problem with the inputs (another terminal gone or out
    /// of OP, DC, stale values), which `begin_cycle` reports: a fault of the
    /// inputs leaves the safe outputs deliverable, and the log says so.
    fn exchange(&mut self) -> (Result<(), EcError>, Option<EcError>) {
        match self.exchange_frame() {
            Err(e) => (Err(e), Some(e)),
            Ok(inputs) => (Ok(()), inputs),
        }
    }

    /// Why subdevice `i` is out of OP: its AL status code, read once per
    /// departure (one more frame, within the frame timeout).
    pub(crate) fn why_not_op(&mut self, i: usize) -> &'static str {
        if let Some(Some(why)) = self.left_op.get(i) {
            return why;
        }
        let Ok(sd) = self.group.subdevice(self.md, i) else { return al_status::UNREAD };
        let read = self.link.run(sd.register_read::<u16>(AL_STATUS_CODE), self.frame_timeout);
        let why = match read {
            Ok(Ok(code)) => al_status::left_op(code),
            _ => return al_status::UNREAD,
        };
        if let Some(slot) = self.left_op.get_mut(i) {
            *slot = Some(why);
        }
        why
    }

    fn exchange_frame(&mut self) -> Result<Option<EcError>, EcError> {
        // No phase information from a failed exchange: no nudge.
        self.phase_correction_ns = 0;
        // Outputs into the PDI.
        if let Ok(sd) = self.group.subdevice(self.md, usize::from(self.cfg.dac.position)) {
            let mut out = sd.outputs_raw_mut();
            for (ch, f) in self.layout.dac.iter().enumerate() {
                if let Some(dst) = out.get_mut(f.byte..f.byte + 2) {
                    dst.copy_from_slice(&self.out_counts[ch].to_le_bytes());
                }
            }
        }
        let host_before = now_ns();
        let response = match self.link.run(self.group.tx_rx_dc(self.md), self.frame_timeout) {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => {
                return Err(EcError::new(ErrorKind::Other, self.names.group, "process-data frame refused", None));
            }
            Err(m) => return self.ride_through(m),
        };
        self.missed.passed();
        self.fresh = true;
        self.n_states = response.subdevice_states.len().min(MAX_SUBDEVICES);
        for (slot, s) in self.states.iter_mut().zip(response.subdevice_states.iter()) {
            *slot = *s;
        }
        let mut inputs = None;
        for (i, state) in response.subdevice_states.iter().enumerate() {
            let device = self.name_of(i as u16);
            let e = if *state == SubDeviceState::None {
                EcError::new(ErrorKind::Disconnected, device, NO_ANSWER, None)
            } else if *state != SubDeviceState::Op {
                let seen = Some((i64::from(u8::from(*state)), 8));
                EcError::new(ErrorKind::Disconnected, device, self.why_not_op(i), seen)
            } else {
                if let Some(why) = self.left_op.get_mut(i) {
                    *why = None;
                }
                continue;
            };
            if i == usize::from(self.cfg.dac.position) {
                return Err(e);
            }
            inputs = inputs.or(Some(e));
        }
        // A short working counter no state explains: who missed the
        // outputs is unknown, so they count as not delivered.
        if response.working_counter != self.expected_wkc && inputs.is_none() {
            return Err(EcError::new(
                ErrorKind::Disconnected,
                self.names.group,
                "working counter of the process data",
                Some((i64::from(response.working_counter), i64::from(self.expected_wkc))),
            ));
        }
        // DC: the reference clock's time was read while the frame passed it,
        // so DC − host lies in [dc − after, dc − before]. Those intervals
        // of successive cycles must overlap (widened by the clocks' drift
        // and the tolerance); a jump or a stopped clock breaks that. No
        // estimate is involved, so a slow or preempted exchange only widens
        // its own interval and is never a false fault.
        let host_after = now_ns();
        let dc = response.extra.dc_system_time as i64;
        let (lo_k, hi_k) = (dc.wrapping_sub(host_after as i64), dc.wrapping_sub(host_before as i64));
        // Phase: where in its SYNC0 period (pulses at whole periods of DC
        // time) this frame passed the reference, against the shift wanted.
        let period = self.period_ns as i64;
        let error = (dc - self.shift_ns).rem_euclid(period);
        let error = if error >= period / 2 { error - period } else { error };
        // Steer an eighth of it per cycle, at most 2 % of a period: a
        // random start phase settles in a few dozen cycles, and 50 ppm of
        // drift between the clocks (12.5 ns a cycle) is followed.
        self.phase_correction_ns = (-error / 8).clamp(-period / 50, period / 50);
        self.phase_error_ns = error;
        let tol = self.cfg.dc_tolerance_ns as i64;
        if let Err(off) = self.dc_window.check(lo_k, hi_k, self.dc_drift_ns, tol) {
            let what = "distributed clock lost sync (ns off the host clock; tolerance)";
            inputs = inputs.or(Some(EcError::new(ErrorKind::Other, self.names.dc_reference, what, Some((off, tol)))));
        }
        // Freshness: each input terminal's toggle moves.
        let terminals = [
            (self.names.encoder, self.cfg.encoder.position, self.layout.encoder_toggle),
            (self.names.sensor, self.cfg.sensor.position, self.layout.sensor_toggle),
        ];
        for (i, (name, position, field)) in terminals.into_iter().enumerate() {
            let bit = self.input(position, field) as u8;
            let toggle = &mut self.toggles[i];
            if toggle.stale(bit, self.cfg.stale_cycles) {
                let seen = (i64::from(toggle.still), i64::from(self.cfg.stale_cycles));
                let what = "stale inputs (TxPDO toggle unchanged, cycles)";
                inputs = inputs.or(Some(EcError::new(ErrorKind::Timeout, name, what, Some(seen))));
            }
        }
        Ok(inputs)
    }

    /// A frame lost or late: ridden through (its outputs go with the next
    /// one, the inputs stay those of the last, `inputs_fresh` says so) up
    /// to `max_missed_frames` in a row and `max_missed_frames_per_s`, a
    /// fault beyond.
    fn ride_through(&mut self, m: Missed) -> Result<Option<EcError>, EcError> {
        self.fresh = false;
        let (lost, late) = (
            "frame lost, more in a row than ethercat.max_missed_frames",
            "frame late (no reply within ethercat.frame_timeout_us), more in a row than ethercat.max_missed_frames",
        );
        let breach = self.missed.missed(self.cfg.max_missed_frames, self.cfg.max_missed_frames_per_s);
        let (what, seen) = match breach {
            Ok(()) => return Ok(None),
            Err(Breach::InRow(n)) => (if m == Missed::Lost { lost } else { late }, (n, self.cfg.max_missed_frames)),
            Err(Breach::PerSecond(n)) => {
                (if m == Missed::Lost { PER_S_LOST } else { PER_S_LATE }, (n, self.cfg.max_missed_frames_per_s))
            }
        };
        Err(EcError::new(ErrorKind::Timeout, self.names.group, what, Some((i64::from(seen.0), i64::from(seen.1)))))
    }

    /// `CycleIo::recover`: ready when the last frame came back with every
    /// subdevice in OP and nothing wrong with the inputs; else each one out
    /// of OP (and answering) is asked back — AL control OP with its error
    /// acknowledged (ETG.1000.6: 0x0120 = 0x08 | 0x10), once a second at
    /// most, the frames of the held cycles meanwhile giving a DC terminal
    /// the SYNC0-phased sequence it grants OP on.
    fn recover_step(&mut self) -> Result<bool, EcError> {
        let states = &self.states[..self.n_states];
        if self.fresh && self.failed.is_none() && !states.is_empty() && states.iter().all(|s| *s == SubDeviceState::Op)
        {
            self.op_asked = [0; MAX_SUBDEVICES];
            return Ok(true);
        }
        let once_a_second = (1_000_000_000 / self.period_ns.max(1)) as u32;
        for i in 0..self.n_states {
            if matches!(self.states[i], SubDeviceState::Op | SubDeviceState::None) {
                continue;
            }
            if self.op_asked[i] != 0 && self.op_asked[i] < once_a_second {
                self.op_asked[i] += 1;
                continue;
            }
            let Ok(sd) = self.group.subdevice(self.md, i) else { continue };
            let write = sd.register_write::<u16>(AL_CONTROL, AL_OP_ACKNOWLEDGED);
            if !matches!(self.link.run(write, self.frame_timeout), Ok(Ok(_))) {
                let what = "no reply to the request back into OP (AL control)";
                return Err(EcError::new(ErrorKind::Timeout, self.name_of(i as u16), what, None));
            }
            self.op_asked[i] = 1;
        }
        Ok(false)
    }

    pub(crate) fn name_of(&self, position: u16) -> &'static str {
        if position == self.cfg.dac.position {
            self.names.dac
        } else if position == self.cfg.encoder.position {
            self.names.encoder
        } else if position == self.cfg.sensor.position {
            self.names.sensor
        } else if position == self.cfg.coupler.position {
            self.names.dc_reference
        } else {
            self.names.group
        }
    }

    /// Frames received that answered none of ours (foreign, damaged, late),
    /// dropped before ethercrab saw them.
    pub fn foreign_frames(&self) -> u64 {
        self.link.foreign_frames()
    }

    /// How far the last frame passed the DC reference from the wanted
    /// shift after SYNC0 (ns).
    pub fn phase_error_ns(&self) -> i64 {
        self.phase_error_ns
    }
}

impl ErrorType for EthercatStage {
    type Error = EcError;
}

impl CycleIo for EthercatStage {
    /// The bring-up's last step, SAFE-OP → OP ([`EthercatStage::enter_op`]),
    /// on the thread that runs the cycles: from the first OP frame on, the
    /// frames do not pause.
    fn start(&mut self) -> Result<(), EcError> {
        self.enter_op()
    }

    fn begin_cycle(&mut self) -> Result<(), EcError> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        let raw = self.read_counter();
        let delta = if self.cfg.encoder.counter_bits == 16 {
            i64::from((raw as u16).wrapping_sub(self.last_raw as u16) as i16)
        } else {
            i64::from(raw.wrapping_sub(self.last_raw) as i32)
        };
        self.counts += delta;
        self.last_raw = raw;
        self.decode_sensor();
        Ok(())
    }

    fn recover(&mut self) -> Result<bool, EcError> {
        self.recover_step()
    }

    fn inputs_fresh(&self) -> bool {
        self.fresh
    }

    fn phase_correction_ns(&self) -> i64 {
        self.phase_correction_ns
    }

    fn end_cycle(&mut self) -> Result<(), EcError> {
        let (outputs, inputs) = self.exchange();
        // Whatever failed stays failed for the next begin; a later good
        // exchange (the safe writes after a fault) clears it.
        self.failed = inputs;
        outputs
    }
}

impl Encoder for EthercatStage {
    fn counts(&mut self) -> Result<i64, EcError> {
        match self.encoder_invalid {
            Some(why) => Err(EcError::new(ErrorKind::Other, self.names.encoder, why, None)),
            None => Ok(self.counts),
        }
    }

    fn nm_per_count(&self) -> f64 {
        self.cfg.encoder.nm_per_count
    }
}

impl CapacitiveSensor for EthercatStage {
    fn displacement_nm(&mut self) -> Result<f64, EcError> {
        if let Some(why) = self.sensor_invalid {
            return Err(EcError::new(ErrorKind::OutOfRange, self.names.sensor, why, None));
        }
        Ok(self.cfg.sensor.offset_nm + self.cfg.sensor.nm_per_v * self.sensor_v)
    }

    fn resolution_nm(&self) -> f64 {
        (self.cfg.sensor.nm_per_v * self.cfg.sensor.full_scale_v / FULL_SCALE_COUNTS).abs()
    }
}

impl PiezoDac for EthercatStage {
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), EcError> {
        let d = &self.cfg.dac;
        let (lo, hi) = self.cfg.limits_v();
        let mut counts = [0i16; DAC_CHANNELS];
        for (c, &v) in counts.iter_mut().zip(volts) {
            if !(lo..=hi).contains(&v) {
                return Err(EcError::new(
                    ErrorKind::OutOfRange,
                    self.names.dac,
                    "leg volts outside the amplifier's reach",
                    None,
                ));
            }
            let dac_v = (v - d.amplifier_offset_v) / d.amplifier_gain_v_per_v;
            *c = (dac_v / d.full_scale_v * FULL_SCALE_COUNTS).round().clamp(-FULL_SCALE_COUNTS, FULL_SCALE_COUNTS)
                as i16;
        }
        self.out_counts = counts;
        Ok(())
    }

    fn limits_v(&self) -> (f64, f64) {
        self.cfg.limits_v()
    }
}
