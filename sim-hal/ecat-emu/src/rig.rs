//! The emulated rig: EK1100, EL4134, EL5101 and EL3102 in a line, with the
//! walking-piezo simulator behind their process data. The EL4134's four
//! outputs drive the piezo amplifier (gain, offset, rails) into the legs;
//! the EL5101 counts the stage's encoder (16 or 32 bit as the master
//! assigns, wrapping); channel 1 of the EL3102 reads the capacitive
//! sensor's analogue output. Each terminal puts its values into the objects
//! its maps name (`terminals.rs`) wherever the master's PDO assignment
//! placed them, and honours the settings the master left in its dictionary
//! (the EL4134's watchdog reaction and default output, the EL3102's
//! presentation).
//!
//! Timing is the SyncManager-event kind: the terminals apply their outputs
//! and latch new inputs once per process-data frame, after the frame has
//! read the previous inputs — so one fieldbus cycle lies between a sample
//! and the outputs computed from it (real DC terminals take one cycle more:
//! see the EtherCAT review's delay note). SYNC0 is generated from the DC
//! registers and the terminals' firmware checks the frames against it
//! ([`crate::firmware`]): a master whose frames pause loses OP here as on
//! the rig. Nothing here says anything about hardware timing.
//!
//! What the legs get is logged here, on the terminals' side of the wire
//! ([`WireEvent`]): every process-data frame's DAC words and the volts the
//! amplifier then drives, and the moment the EL4134 drops them — what a
//! test holds the master to, never the master's own report.

use hal::{CapacitiveSensor, CycleIo, DAC_CHANNELS, Encoder, PiezoDac};
use sim_hal::WalkingPiezoSim;

use crate::esc::Esc;
use crate::segment::{NotEtherCat, Segment};
use crate::terminals::{self, Description, FULL_SCALE_COUNTS, FULL_SCALE_V, ai, el5101_status};

/// Each terminal's quartz against the emulator's time (ppm): as crystals
/// are, within ±50 ppm, so the master's drift compensation has something to
/// follow (ours: no terminal's figure is published).
const DRIFT_PPM: [i64; 4] = [20, -30, 45, -10];

/// Wiring positions.
pub const COUPLER: usize = 0;
pub const DAC: usize = 1;
pub const ENCODER: usize = 2;
pub const ADC: usize = 3;

/// The analogue side of the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigParams {
    /// Leg volts per volt of DAC output, and at 0 V.
    pub amplifier_gain_v_per_v: f64,
    pub amplifier_offset_v: f64,
    /// Capacitive sensor: nm per volt of its output, and nm at 0 V.
    pub sensor_nm_per_v: f64,
    pub sensor_offset_nm: f64,
    /// The EL5101's counter when the stage's encoder reads 0.
    pub encoder_preset_counts: u16,
    /// Every terminal's sync error counter limit (0x10F1:02): the SSC's 4
    /// by default, what the terminals' firmware checks against.
    pub sync_error_limit: u16,
}

impl Default for RigParams {
    fn default() -> Self {
        RigParams {
            amplifier_gain_v_per_v: 4.8,
            amplifier_offset_v: 0.0,
            sensor_nm_per_v: 1000.0,
            sensor_offset_nm: 0.0,
            encoder_preset_counts: 0,
            sync_error_limit: crate::firmware::DEFAULT_SYNC_ERROR_LIMIT,
        }
    }
}

/// What the emulator is told to do wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Faults {
    /// Frames vanish on the wire.
    pub drop_frames: bool,
    /// The next this many frames vanish.
    pub drop_next: u32,
    /// Terminals whose inputs stop updating (their toggle stands still).
    pub frozen: [bool; 4],
    /// The segment's supply has failed and [`Rig::cut_power`] is due: it
    /// re-creates every terminal, which allocates, so its owner calls it
    /// off the thread that passes the frames.
    pub power_cut_due: bool,
}

/// What happened to the legs, as the terminals saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireWhat {
    /// A process-data frame passed: the EL4134 took its words.
    Frame,
    /// The EL4134 left OP (its watchdog, a sync error, a request): its
    /// outputs dropped to 0 V.
    Dropped,
    /// A note of the rig's owner (a fault injected or passed).
    Note(&'static str),
}

/// One entry of the wire log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WireEvent {
    /// Emulator time.
    pub t_ns: u64,
    pub what: WireWhat,
    /// Process-data frames so far.
    pub frame: u64,
    /// The EL4134's output words in its process RAM.
    pub dac_counts: [i16; DAC_CHANNELS],
    /// Whether the terminal drives them (OP, watchdog not expired).
    pub live: bool,
    /// Leg volts the amplifier drives after the event.
    pub legs_v: [f64; DAC_CHANNELS],
}

/// The rig.
#[derive(Debug)]
pub struct Rig {
    pub segment: Segment,
    sim: WalkingPiezoSim,
    params: RigParams,
    pub faults: Faults,
    toggle: bool,
    /// A process-data frame was lost since the inputs were last latched:
    /// the terminals' next inputs carry the sync error bit.
    missed_since_latch: bool,
    applied_v: [f64; DAC_CHANNELS],
    frames: u64,
    /// The wire log, at most `log_capacity` entries between two takes (0:
    /// off); entries beyond are counted, never allocated for.
    log: Vec<WireEvent>,
    log_capacity: usize,
    log_lost: u64,
    /// The EL4134 drove its outputs when last looked at.
    dac_live: bool,
}

impl Rig {
    /// The rig with the stage `sim` (its DAC range is the amplifier's
    /// rails). Terminals get different clock offsets, as powered up apart.
    pub fn new(mut sim: WalkingPiezoSim, params: RigParams) -> Self {
        let specs = [terminals::ek1100(), terminals::el4134(), terminals::el5101(), terminals::el3102()];
        let escs = specs
            .into_iter()
            .enumerate()
            .map(|(i, s)| {
                let mut esc = Esc::new(s, 1_000_000 * (i as u64 + 1));
                esc.drift_ppm = DRIFT_PPM[i];
                esc.firmware.sync_error_limit = params.sync_error_limit;
                if i == COUPLER {
                    esc.downstream_port = terminals::EK1100_EBUS_PORT;
                }
                esc
            })
            .collect();
        sim.begin_cycle().unwrap_or(());
        let mut rig = Rig {
            segment: Segment::new(escs),
            sim,
            params,
            faults: Faults::default(),
            toggle: false,
            missed_since_latch: false,
            applied_v: [0.0; DAC_CHANNELS],
            frames: 0,
            log: Vec::new(),
            log_capacity: 0,
            log_lost: 0,
            dac_live: false,
        };
        rig.latch_inputs();
        rig
    }

    /// Replaces the terminal at `position` by one with another product ID
    /// (a wrongly wired rig).
    pub fn replace_product(&mut self, position: usize, product_id: u32) {
        self.replace_terminal(position, |t| t.sii.product_id = product_id);
    }

    /// Replaces the terminal at `position` by one whose description
    /// `change` edits (another revision, another edition of its SII,
    /// settings another master left in its dictionary).
    pub fn replace_terminal(&mut self, position: usize, change: impl FnOnce(&mut Description)) {
        let mut terminal = self.segment.escs[position].description();
        change(&mut terminal);
        self.install(position, terminal);
    }

    /// The segment's supply fails: every terminal is as at power-on —
    /// INIT, no station address, SyncManagers, FMMUs and DC off, outputs at
    /// 0 V — with the CoE settings it had (Beckhoff's terminals keep them
    /// across a power cycle). Frames are the owner's to drop meanwhile.
    pub fn cut_power(&mut self) {
        for position in 0..self.segment.escs.len() {
            // Its description unchanged, the terminal new.
            self.replace_terminal(position, |_| {});
        }
        self.faults.power_cut_due = false;
    }

    /// Each terminal an ESI file of `files` describes — the same product
    /// and revision — as it describes it ([`crate::esi`]); a note per
    /// terminal says where its description came from.
    pub fn load_esi(&mut self, files: &[std::path::PathBuf]) -> Result<Vec<String>, String> {
        let mut devices = Vec::new();
        for f in files {
            devices.extend(crate::esi::load(f)?.into_iter().map(|d| (f, d)));
        }
        let mut notes = Vec::new();
        for position in 0..self.segment.escs.len() {
            let mut terminal = self.segment.escs[position].description();
            let (product, revision) = (terminal.sii.product_id, terminal.sii.revision);
            let name = terminal.sii.name;
            match devices.iter().find(|(_, d)| (d.product_id, d.revision) == (product, revision)) {
                Some((file, d)) => {
                    crate::esi::apply(&mut terminal, d);
                    self.install(position, terminal);
                    notes.push(format!("terminal {position} ({name}, revision {revision:#010x}): SyncManagers, PDOs, default assignment and DC mode from {}", file.display()));
                }
                None => notes.push(format!("terminal {position} ({name}, revision {revision:#010x}): the emulator's own description (no ESI device of that revision)")),
            }
        }
        Ok(notes)
    }

    /// Puts `terminal` at `position` (a terminal swapped for another).
    pub fn install(&mut self, position: usize, terminal: Description) {
        let mut esc = Esc::new(terminal, 1_000_000);
        esc.firmware.sync_error_limit = self.params.sync_error_limit;
        esc.downstream_port = self.segment.escs[position].downstream_port;
        esc.drift_ppm = self.segment.escs[position].drift_ppm;
        self.segment.escs[position] = esc;
        let n = self.segment.escs.len();
        self.segment.escs[position].set_links(position + 1 < n);
    }

    /// Passes one frame at emulator time `now_ns`. `Ok(false)`: it was
    /// lost on the wire (no reply).
    pub fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> Result<bool, NotEtherCat> {
        self.idle(now_ns);
        if self.faults.drop_frames || self.faults.drop_next > 0 {
            self.faults.drop_next = self.faults.drop_next.saturating_sub(1);
            self.missed_since_latch = true;
            return Ok(false);
        }
        let passed = self.segment.pass(frame, now_ns)?;
        if passed.process_data {
            self.frames += 1;
            self.apply_outputs();
            self.note(now_ns, WireWhat::Frame);
            self.sim.end_cycle().unwrap_or(());
            self.sim.begin_cycle().unwrap_or(());
            self.latch_inputs();
        }
        Ok(true)
    }

    /// Runs the terminals' clocks to `now_ns`, frame or not (time passing,
    /// the master gone): an EL4134 that leaves OP drops the legs at once.
    pub fn idle(&mut self, now_ns: u64) {
        self.segment.run_firmware(now_ns);
        let live = self.segment.escs[DAC].outputs_live();
        if self.dac_live && !live {
            self.apply_outputs();
            self.note(now_ns, WireWhat::Dropped);
        }
        self.dac_live = live;
    }

    /// Keeps a wire log of at most `capacity` entries between two
    /// [`take_log`](Self::take_log)s (allocated here, once).
    pub fn keep_log(&mut self, capacity: usize) {
        self.log = Vec::with_capacity(capacity);
        self.log_capacity = capacity;
    }

    /// The log since the last take, replaced by `spare` (cleared; its
    /// capacity is the next batch's), and the entries lost for want of room
    /// so far.
    pub fn take_log(&mut self, mut spare: Vec<WireEvent>) -> (Vec<WireEvent>, u64) {
        spare.clear();
        (std::mem::replace(&mut self.log, spare), self.log_lost)
    }

    /// Logs `what` with the DAC's state now (nothing while the log is off).
    pub fn note(&mut self, now_ns: u64, what: WireWhat) {
        if self.log_capacity == 0 {
            return;
        }
        if self.log.len() >= self.log.capacity() {
            self.log_lost += 1;
            return;
        }
        let dac = &self.segment.escs[DAC];
        let dac_counts = std::array::from_fn(|ch| dac_word(dac, ch));
        let live = dac.outputs_live();
        self.log.push(WireEvent { t_ns: now_ns, what, frame: self.frames, dac_counts, live, legs_v: self.applied_v });
    }

    /// DAC counts → volts → amplifier → legs. Out of OP (after its
    /// watchdog, a sync error) each channel does what its 0x80n0:05 says
    /// ([InfoSys] EL41xx): 0 = the default output 0x80n0:13, 1 = a ramp to
    /// it (here: reached at once), 2 = hold the last value.
    fn apply_outputs(&mut self) {
        let dac = &self.segment.escs[DAC];
        let live = dac.outputs_live();
        let (lo, hi) = self.sim.limits_v();
        let mut legs = [0.0; DAC_CHANNELS];
        for (ch, leg) in legs.iter_mut().enumerate() {
            let settings = 0x8000 + 0x10 * ch as u16;
            let reaction = dac.dictionary().number(settings, 0x05).unwrap_or(0);
            let counts = if live || reaction == 2 {
                dac_word(dac, ch)
            } else {
                dac.dictionary().number(settings, 0x13).unwrap_or(0) as u16 as i16
            };
            let dac_v = f64::from(counts) / FULL_SCALE_COUNTS * FULL_SCALE_V;
            // The amplifier saturates at its rails.
            *leg = (self.params.amplifier_gain_v_per_v * dac_v + self.params.amplifier_offset_v).clamp(lo, hi);
        }
        self.applied_v = legs;
        self.sim.write_volts(&legs).unwrap_or(());
    }

    /// The sensors into the input terminals' objects, with a fresh TxPDO
    /// toggle. The encoder's counter goes to the MDP 511 object 0x6010:11
    /// and the legacy one 0x6000:02: whichever is mapped, at its width.
    /// After a lost frame the sync error bit is set for one cycle, as
    /// Beckhoff documents it ("a synchronisation error has occurred during
    /// the previous cycle": a SYNC0 without new data).
    fn latch_inputs(&mut self) {
        self.toggle = !self.toggle;
        let toggle = u64::from(self.toggle);
        let sync_error = u64::from(std::mem::take(&mut self.missed_since_latch));
        self.segment.escs[ENCODER].set_input(0x6010, el5101_status::SYNC_ERROR, sync_error);
        self.segment.escs[ADC].set_input(0x1c32, 0x20, sync_error);
        let counts = self.sim.counts().unwrap_or(0);
        let nm = self.sim.displacement_nm().unwrap_or(0.0);
        if !self.faults.frozen[ENCODER] {
            let counter = counts.wrapping_add(i64::from(self.params.encoder_preset_counts)) as u64;
            let enc = &mut self.segment.escs[ENCODER];
            enc.set_input(0x6010, 0x11, counter);
            enc.set_input(0x6000, 0x02, counter);
            enc.set_input(0x6010, el5101_status::TXPDO_TOGGLE, toggle);
        }
        if !self.faults.frozen[ADC] {
            let v = (nm - self.params.sensor_offset_nm) / self.params.sensor_nm_per_v;
            let counts = (v / FULL_SCALE_V * FULL_SCALE_COUNTS).round();
            let (under, over) = (counts < -FULL_SCALE_COUNTS, counts > FULL_SCALE_COUNTS);
            let value = counts.clamp(-FULL_SCALE_COUNTS, FULL_SCALE_COUNTS) as i16;
            let adc = &mut self.segment.escs[ADC];
            // 0x8000:02 presentation: 0 signed, 2 magnitude + sign bit.
            let word = match adc.dictionary().number(0x8000, 0x02) {
                Some(2) if value < 0 => 0x8000 | value.unsigned_abs(),
                _ => value as u16,
            };
            adc.set_input(0x6000, ai::VALUE, u64::from(word));
            adc.set_input(0x6000, ai::UNDERRANGE, u64::from(under));
            adc.set_input(0x6000, ai::OVERRANGE, u64::from(over));
            adc.set_input(0x6000, ai::ERROR, u64::from(under || over));
            adc.set_input(0x1800, ai::TXPDO_STATE, u64::from(under || over));
            for param in [0x1800, 0x1802] {
                adc.set_input(param, ai::TXPDO_TOGGLE, toggle);
            }
        }
    }

    /// Leg volts the amplifier drives now.
    pub fn applied_v(&self) -> [f64; DAC_CHANNELS] {
        self.applied_v
    }

    /// Process-data frames the terminals acted on.
    pub fn process_frames(&self) -> u64 {
        self.frames
    }

    /// The terminal at `position`, for a test's look at its dictionary.
    pub fn terminal(&self, position: usize) -> &Esc {
        &self.segment.escs[position]
    }

    /// The simulated stage, for comparisons.
    pub fn sim(&self) -> &WalkingPiezoSim {
        &self.sim
    }
}

/// The EL4134's output word of channel `ch` (0x70n0:01) in its RAM, 0 if
/// the master did not map it.
fn dac_word(dac: &Esc, ch: usize) -> i16 {
    dac.output(0x7000 + 0x10 * ch as u16, 1).unwrap_or(0) as u16 as i16
}
