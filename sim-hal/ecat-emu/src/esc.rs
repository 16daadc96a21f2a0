//! One EtherCAT slave controller (ESC) as the MainDevice sees it: a 8 KiB
//! address space of registers (0x0000–0x0FFF) and process RAM
//! (0x1000–0x1FFF), with the side effects ethercrab relies on — station
//! address, the AL state machine, the SII EEPROM interface, FMMUs and
//! SyncManagers (their settings writable only while disabled), the
//! distributed-clock registers with SYNC0 generated from them, the SM
//! watchdog, and the mailbox SyncManagers that carry CoE to the terminal's
//! object dictionary (`coe.rs`, `mailbox.rs`), whose PDO assignment lays
//! out the process image. Register numbers and bit layouts follow ETG.1000.4/.6 as
//! public, and Beckhoff's ESC datasheet (section II, register description)
//! where those leave a detail open. What the terminal's firmware adds on
//! top — the watchdog and sync checks, OP only once in sync — is
//! [`crate::firmware`].

use crate::coe::{self, Dictionary, Placed, RX_ASSIGN, TX_ASSIGN};
use crate::firmware::{self, AtSafeOp, Firmware, Verdict};
use crate::sii::SiiSpec;
use crate::terminals::Description;

/// Bytes of the address space.
pub const MEMORY_BYTES: usize = 0x2000;

/// AL states (register 0x0130, low nibble).
pub mod state {
    pub const INIT: u8 = 0x01;
    pub const PRE_OP: u8 = 0x02;
    pub const BOOTSTRAP: u8 = 0x03;
    pub const SAFE_OP: u8 = 0x04;
    pub const OP: u8 = 0x08;
}

/// AL status codes (register 0x0134) the emulator reports.
pub mod code {
    pub const INVALID_STATE_CHANGE: u16 = 0x0011;
    pub const UNKNOWN_STATE: u16 = 0x0012;
    pub const BOOTSTRAP_NOT_SUPPORTED: u16 = 0x0013;
    pub const INVALID_OUTPUT_CONFIG: u16 = 0x001d;
    pub const INVALID_INPUT_CONFIG: u16 = 0x001e;
    pub use crate::firmware::code::*;
}

const REG_STATION_ADDRESS: usize = 0x0010;
const REG_DL_STATUS: usize = 0x0110;
const REG_AL_CONTROL: usize = 0x0120;
const REG_AL_STATUS: usize = 0x0130;
const REG_AL_STATUS_CODE: usize = 0x0134;
const REG_WATCHDOG_DIVIDER: usize = 0x0400;
const REG_SM_WATCHDOG_TIME: usize = 0x0420;
const REG_SM_WATCHDOG_STATUS: usize = 0x0440;
const REG_SII_CONTROL: usize = 0x0502;
const REG_SII_ADDRESS: usize = 0x0504;
const REG_SII_DATA: usize = 0x0508;
const REG_FMMU: usize = 0x0600;
const REG_SM: usize = 0x0800;
const REG_DC_PORT_TIMES: usize = 0x0900;
const REG_DC_SYSTEM_TIME: usize = 0x0910;
const REG_DC_RECEIVE_TIME: usize = 0x0918;
const REG_DC_SYSTEM_OFFSET: usize = 0x0920;
const REG_DC_TRANSMISSION_DELAY: usize = 0x0928;
const REG_DC_SYSTEM_DIFFERENCE: usize = 0x092c;
const REG_DC_ACTIVATION: usize = 0x0981;
const REG_DC_START_TIME: usize = 0x0990;
const REG_DC_SYNC0_CYCLE: usize = 0x09a0;
/// 0x0981: cyclic operation and SYNC0 generation on.
const DC_CYCLIC_SYNC0: u8 = 0x03;
/// SM status (0x0805 + 8n), bit 3: the mailbox holds a message.
const SM_MAILBOX_FULL: u8 = 0x08;
/// SM control byte (0x0804 + 8n), bit 6: writes to its buffer retrigger the
/// process-data watchdog.
pub const SM_WATCHDOG_TRIGGER: u8 = 0x40;
pub const FMMU_COUNT: usize = 8;
const SM_COUNT: usize = 8;
/// Bytes 0x0000–0x000F (type, revision, build, counts, RAM size, features)
/// and the status registers are read-only to the master.
const READ_ONLY: [(usize, usize); 3] = [(0x0000, 0x0010), (0x0110, 0x0112), (0x0130, 0x0136)];

/// One mapping of logical addresses to this ESC's memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fmmu {
    pub logical_start: u32,
    pub length: u16,
    pub physical_start: u16,
    pub read: bool,
    pub write: bool,
}

/// The process image as the PDO assignment laid it out at PRE-OP →
/// SAFE-OP: where each mapped entry lies in the output and input
/// SyncManagers' buffers.
#[derive(Debug, Clone, Default)]
struct Images {
    outputs: Vec<Placed>,
    inputs: Vec<Placed>,
}

/// One ESC.
#[derive(Debug, Clone)]
pub struct Esc {
    mem: Vec<u8>,
    sii: Vec<u8>,
    spec: SiiSpec,
    dictionary: Dictionary,
    /// Its firmware's DC mode (0x0981 in DC operation; `Description`).
    dc_mode: u8,
    images: Option<Images>,
    /// Offset of this ESC's local clock from the emulator's time (each
    /// terminal powered up at its own moment).
    clock_offset_ns: u64,
    /// How much faster this terminal's quartz runs than the emulator's time
    /// (ppm): its clock drifts off the reference between two system-time
    /// writes, which only correct its offset.
    pub drift_ppm: i64,
    /// The last write to a SyncManager with the watchdog-trigger bit.
    last_output_write_ns: Option<u64>,
    /// The next SYNC0 pulse (system time), once generation is on and its
    /// start time was still ahead when it was switched on; whether one has
    /// come yet.
    next_sync0_ns: Option<u64>,
    sync0_seen: bool,
    /// The terminal's application: latched settings, sync checks.
    pub firmware: Firmware,
    /// A terminal that stopped answering (unplugged, dead). On E-bus the
    /// frame then turns back at the one before it, so every terminal after
    /// it is cut off too (the one before's DL status is left as it was).
    pub silent: bool,
    /// The port the rest of the line hangs on: 1 on an E-bus terminal, 3
    /// on an EK1100 (its E-bus; X2 is port 1). Source: Beckhoff's EK1100
    /// documentation, "EtherCAT connection" and the ESC datasheet's port
    /// order 0 → 3 → 1 → 2.
    pub downstream_port: u8,
    /// The FMMUs a lost mapping cleared, for its restoration (an array:
    /// injected on the master's RT thread, which must not allocate).
    lost_fmmus: Option<[u8; 16 * FMMU_COUNT]>,
}

fn rd16(m: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([m[at], m[at + 1]])
}

fn rd64(m: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&m[at..at + 8]);
    u64::from_le_bytes(b)
}

impl Esc {
    /// An ESC in INIT with the SII image and the dictionary of
    /// `terminal`, DC-capable (64-bit).
    pub fn new(terminal: Description, clock_offset_ns: u64) -> Self {
        let Description { sii: spec, dictionary, dc_mode } = terminal;
        let mut mem = vec![0u8; MEMORY_BYTES];
        mem[0x0000] = 0x11; // type: ET1100-like
        mem[0x0004] = FMMU_COUNT as u8;
        mem[0x0005] = SM_COUNT as u8;
        mem[0x0006] = 8; // KiB of process RAM
        mem[0x0007] = 0x0f; // ports 0, 1: E-bus
        // Features (0x0008): DC supported, 64-bit DC, enhanced DC sync,
        // as the EL2828 of ethercrab's tests reports.
        mem[0x0008] = 0xfc;
        mem[0x0009] = 0x01;
        mem[REG_SII_CONTROL] = 0x40; // SII reads 8 bytes at a time
        mem[REG_WATCHDOG_DIVIDER..REG_WATCHDOG_DIVIDER + 2].copy_from_slice(&2498u16.to_le_bytes());
        mem[REG_SM_WATCHDOG_TIME..REG_SM_WATCHDOG_TIME + 2].copy_from_slice(&1000u16.to_le_bytes());
        mem[REG_SM_WATCHDOG_STATUS] = 1;
        mem[REG_AL_STATUS] = state::INIT;
        let sii = spec.image();
        Esc {
            mem,
            sii,
            spec,
            dictionary,
            dc_mode,
            images: None,
            clock_offset_ns,
            drift_ppm: 0,
            last_output_write_ns: None,
            next_sync0_ns: None,
            sync0_seen: false,
            firmware: Firmware::default(),
            silent: false,
            downstream_port: 1,
            lost_fmmus: None,
        }
    }

    pub fn spec(&self) -> &SiiSpec {
        &self.spec
    }

    /// The terminal as it was made: its SII and its dictionary now.
    pub fn description(&self) -> Description {
        Description { sii: self.spec.clone(), dictionary: self.dictionary.clone(), dc_mode: self.dc_mode }
    }

    pub fn dictionary(&self) -> &Dictionary {
        &self.dictionary
    }

    /// The dictionary, for settings a previous master left (Beckhoff
    /// terminals keep CoE changes across power cycles).
    pub fn dictionary_mut(&mut self) -> &mut Dictionary {
        &mut self.dictionary
    }

    pub fn station_address(&self) -> u16 {
        rd16(&self.mem, REG_STATION_ADDRESS)
    }

    /// The AL state (without the error flag).
    pub fn al_state(&self) -> u8 {
        self.mem[REG_AL_STATUS] & 0x0f
    }

    pub fn al_status_code(&self) -> u16 {
        rd16(&self.mem, REG_AL_STATUS_CODE)
    }

    /// Sets the link bits of DL status (0x0110: bit 4 + n physical link
    /// on port n, bit 9 + 2n communication on port n; bit 1 PDI
    /// operational): port 0 always, the downstream port when a terminal
    /// follows.
    pub fn set_links(&mut self, downstream: bool) {
        let mut status: u16 = 0x0002 | 0x0010 | 0x0200;
        if downstream {
            let n = self.downstream_port;
            status |= (0x0010 << n) | (0x0200 << (2 * n));
        }
        self.mem[REG_DL_STATUS..REG_DL_STATUS + 2].copy_from_slice(&status.to_le_bytes());
    }

    fn local_time_ns(&self, now_ns: u64) -> u64 {
        let drift = (i128::from(now_ns) * i128::from(self.drift_ppm) / 1_000_000) as u64;
        now_ns.wrapping_add(self.clock_offset_ns).wrapping_add(drift)
    }

    fn system_time_ns(&self, now_ns: u64) -> u64 {
        self.local_time_ns(now_ns).wrapping_add(rd64(&self.mem, REG_DC_SYSTEM_OFFSET))
    }

    /// Moves this terminal's clock (a DC fault to inject).
    pub fn jump_clock(&mut self, ns: u64) {
        self.clock_offset_ns = self.clock_offset_ns.wrapping_add(ns);
    }

    /// Reads `buf.len()` bytes at `addr` (with the system time fresh).
    /// `false` if the range is outside the address space.
    pub fn read(&mut self, addr: usize, buf: &mut [u8], now_ns: u64, or: bool) -> bool {
        let Some(end) = addr.checked_add(buf.len()).filter(|&e| e <= MEMORY_BYTES) else { return false };
        if addr < REG_DC_SYSTEM_TIME + 8 && end > REG_DC_SYSTEM_TIME {
            let t = self.system_time_ns(now_ns).to_le_bytes();
            self.mem[REG_DC_SYSTEM_TIME..REG_DC_SYSTEM_TIME + 8].copy_from_slice(&t);
        }
        for (b, m) in buf.iter_mut().zip(&self.mem[addr..end]) {
            *b = if or { *b | *m } else { *m };
        }
        // Reading the reply's last byte empties the mailbox (datasheet:
        // the buffer is released once its last byte was read).
        if let Some((i, _, _)) = self.mailbox_sm(2).filter(|&(_, s, l)| (addr..end).contains(&(s + l - 1))) {
            self.mem[REG_SM + 8 * i + 5] &= !SM_MAILBOX_FULL;
        }
        true
    }

    /// The enabled SyncManager of SII type `kind` (1 mailbox out, 2
    /// mailbox in): its number, start and length as configured.
    fn mailbox_sm(&self, kind: u8) -> Option<(usize, usize, usize)> {
        let i = self.spec.sync_managers.iter().position(|sm| sm.kind == kind)?;
        let reg = REG_SM + 8 * i;
        let (start, len) = (usize::from(rd16(&self.mem, reg)), usize::from(rd16(&self.mem, reg + 2)));
        (self.mem[reg + 6] & 1 == 1 && len > 0 && start + len <= MEMORY_BYTES).then_some((i, start, len))
    }

    /// A request's last byte arrived in the mailbox: the firmware serves
    /// it (PRE-OP and above) and puts the reply into the other one.
    fn mailbox_request(&mut self, start: usize, len: usize) {
        let Some((i, reply_at, reply_len)) = self.mailbox_sm(2) else { return };
        if self.al_state() == state::INIT || self.mem[REG_SM + 8 * i + 5] & SM_MAILBOX_FULL != 0 {
            return;
        }
        let request = self.mem[start..start + len].to_vec();
        let pre_op = self.al_state() == state::PRE_OP;
        let reply = crate::mailbox::serve(&mut self.dictionary, &request, pre_op, reply_len);
        let area = &mut self.mem[reply_at..reply_at + reply_len];
        area.fill(0);
        area[..reply.len().min(reply_len)].copy_from_slice(&reply[..reply.len().min(reply_len)]);
        self.mem[REG_SM + 8 * i + 5] |= SM_MAILBOX_FULL;
    }

    /// Writes `data` at `addr` and runs the side effects of the registers
    /// it touches. `false` if the range is outside the address space.
    pub fn write(&mut self, addr: usize, data: &[u8], now_ns: u64) -> bool {
        let Some(end) = addr.checked_add(data.len()).filter(|&e| e <= MEMORY_BYTES) else { return false };
        let touches = |reg: usize, len: usize| addr < reg + len && end > reg;
        let al_request = touches(REG_AL_CONTROL, 1);
        let sii_command = touches(REG_SII_CONTROL + 1, 1);
        let time_written = touches(REG_DC_SYSTEM_TIME, 8);
        let activation = touches(REG_DC_ACTIVATION, 1);
        let request = self.mailbox_sm(1).filter(|&(_, s, l)| touches(s + l - 1, 1));
        // (Re)configuring the watchdog starts its count afresh.
        if touches(REG_SM_WATCHDOG_TIME, 2) {
            self.last_output_write_ns = Some(now_ns);
        }
        let old_time = self.system_time_ns(now_ns);
        // A SyncManager's settings (start, length, control) take writes
        // only while it is disabled (datasheet: 0x0800–0x0805 "write
        // access only if the SyncManager is deactivated").
        // Their enable bits as before this write, read only when it
        // touches them (not for every process-data write).
        let enabled: Option<[bool; SM_COUNT]> =
            touches(REG_SM, 8 * SM_COUNT).then(|| std::array::from_fn(|i| self.mem[REG_SM + 8 * i + 6] & 1 != 0));
        for (i, &b) in data.iter().enumerate() {
            let at = addr + i;
            let in_sm = (REG_SM..REG_SM + 8 * SM_COUNT).contains(&at);
            // Bytes 0–4 locked while enabled; the status byte 5 is the
            // ESC's own.
            let sm_locked = in_sm
                && ((at - REG_SM) % 8 == 5 || enabled.is_some_and(|on| (at - REG_SM) % 8 < 5 && on[(at - REG_SM) / 8]));
            if !sm_locked && !READ_ONLY.iter().any(|&(lo, hi)| (lo..hi).contains(&at)) {
                self.mem[at] = b;
            }
        }
        if al_request {
            self.al_request(rd16(&self.mem, REG_AL_CONTROL));
        }
        if sii_command {
            self.sii_command();
        }
        if time_written {
            self.adjust_clock(old_time, now_ns);
        }
        if activation {
            self.sync0_switched(now_ns);
        }
        if let Some((_, start, len)) = request {
            self.mailbox_request(start, len);
        }
        true
    }

    /// 0x0981 written: SYNC0 generation starts at the start time 0x0990 —
    /// if that lies ahead. One already passed is reached again only when
    /// the 64-bit system time wraps: no pulse at all (what a start delay
    /// too short for the writes before it does to a real ESC).
    fn sync0_switched(&mut self, now_ns: u64) {
        let on = self.mem[REG_DC_ACTIVATION] & DC_CYCLIC_SYNC0 == DC_CYCLIC_SYNC0;
        let start = rd64(&self.mem, REG_DC_START_TIME);
        self.next_sync0_ns = (on && start >= self.system_time_ns(now_ns)).then_some(start);
        self.sync0_seen = false;
    }

    /// The SYNC0 pulses up to `now_ns` since the last call, and whether
    /// SYNC0 runs (switched on, a pulse seen).
    fn sync0_pulses(&mut self, now_ns: u64) -> (u64, bool) {
        let cycle = self.sync0_cycle_ns();
        let Some(next) = self.next_sync0_ns.filter(|_| cycle > 0) else { return (0, false) };
        let now = self.system_time_ns(now_ns);
        if now < next {
            return (0, self.sync0_seen);
        }
        let n = (now - next) / cycle + 1;
        self.next_sync0_ns = Some(next + n * cycle);
        self.sync0_seen = true;
        (n, true)
    }

    fn sync0_cycle_ns(&self) -> u64 {
        u64::from(u32::from_le_bytes(self.mem[REG_DC_SYNC0_CYCLE..REG_DC_SYNC0_CYCLE + 4].try_into().unwrap_or([0; 4])))
    }

    /// A write of the system time (FRMW/ARMW from the reference clock, or
    /// the master's initial set): the difference is recorded in 0x092C
    /// (sign in bit 31) and the local offset corrected by it.
    fn adjust_clock(&mut self, before_ns: u64, now_ns: u64) {
        let delay = u64::from(u32::from_le_bytes(
            self.mem[REG_DC_TRANSMISSION_DELAY..REG_DC_TRANSMISSION_DELAY + 4].try_into().unwrap_or([0; 4]),
        ));
        let written = rd64(&self.mem, REG_DC_SYSTEM_TIME).wrapping_add(delay);
        let diff = written.wrapping_sub(before_ns) as i64;
        let magnitude = diff.unsigned_abs().min(0x7fff_ffff) as u32;
        let reg = if diff < 0 { magnitude | 0x8000_0000 } else { magnitude };
        self.mem[REG_DC_SYSTEM_DIFFERENCE..REG_DC_SYSTEM_DIFFERENCE + 4].copy_from_slice(&reg.to_le_bytes());
        let offset = rd64(&self.mem, REG_DC_SYSTEM_OFFSET).wrapping_add(diff as u64);
        self.mem[REG_DC_SYSTEM_OFFSET..REG_DC_SYSTEM_OFFSET + 8].copy_from_slice(&offset.to_le_bytes());
        // Keep the register showing the time as it now stands.
        let t = self.system_time_ns(now_ns).to_le_bytes();
        self.mem[REG_DC_SYSTEM_TIME..REG_DC_SYSTEM_TIME + 8].copy_from_slice(&t);
    }

    /// Latches the port receive times of a write to 0x0900: the frame met
    /// port 0 at `port0_ns` and came back through the downstream port at
    /// `back_ns` (emulator time); the other ports' times are 0.
    pub fn latch_receive_times(&mut self, port0_ns: u64, back_ns: Option<u64>) {
        let p0 = self.local_time_ns(port0_ns);
        let back = back_ns.map_or(0, |t| self.local_time_ns(t) as u32);
        for n in 0..4 {
            let t = match n {
                0 => p0 as u32,
                n if n == usize::from(self.downstream_port) => back,
                _ => 0,
            };
            self.mem[REG_DC_PORT_TIMES + 4 * n..REG_DC_PORT_TIMES + 4 * n + 4].copy_from_slice(&t.to_le_bytes());
        }
        self.mem[REG_DC_RECEIVE_TIME..REG_DC_RECEIVE_TIME + 8].copy_from_slice(&p0.to_le_bytes());
    }

    fn sii_command(&mut self) {
        let ctl = self.mem[REG_SII_CONTROL + 1];
        if ctl & 0x01 != 0 {
            let word = usize::from(rd16(&self.mem, REG_SII_ADDRESS));
            for i in 0..8 {
                self.mem[REG_SII_DATA + i] = self.sii.get(2 * word + i).copied().unwrap_or(0xff);
            }
        }
        // Reads complete at once; writes (station alias) are not emulated:
        // the command bits clear and the error bits stay 0.
        self.mem[REG_SII_CONTROL + 1] = 0;
    }

    fn set_al_status(&mut self, state: u8, error: Option<u16>) {
        self.mem[REG_AL_STATUS] = state | if error.is_some() { 0x10 } else { 0 };
        let code = error.unwrap_or(0);
        self.mem[REG_AL_STATUS_CODE..REG_AL_STATUS_CODE + 2].copy_from_slice(&code.to_le_bytes());
    }

    fn al_request(&mut self, control: u16) {
        let requested = (control & 0x0f) as u8;
        let acknowledge = control & 0x10 != 0;
        let current = self.al_state();
        let in_error = self.mem[REG_AL_STATUS] & 0x10 != 0;
        if in_error && !acknowledge {
            return;
        }
        let refusal = match requested {
            state::INIT | state::PRE_OP => {
                self.firmware.stop();
                self.images = None;
                None
            }
            state::SAFE_OP if current == state::PRE_OP => {
                let refused =
                    self.process_data_config_error().or_else(|| self.firmware.start_inputs(self.at_safe_op()).err());
                if refused.is_none() {
                    self.latch_images();
                }
                refused
            }
            state::SAFE_OP => (current != state::OP && current != state::SAFE_OP).then_some(code::INVALID_STATE_CHANGE),
            state::OP if current == state::SAFE_OP => {
                if self.firmware.request_op() == Verdict::Stay {
                    // Pending: the terminal stays in SAFE-OP (an error
                    // acknowledged with the request is cleared) until the
                    // firmware grants OP.
                    self.set_al_status(current, None);
                    return;
                }
                None
            }
            state::OP => (current != state::OP).then_some(code::INVALID_STATE_CHANGE),
            state::BOOTSTRAP => Some(code::BOOTSTRAP_NOT_SUPPORTED),
            _ => Some(code::UNKNOWN_STATE),
        };
        match refusal {
            Some(code) => self.set_al_status(current, Some(code)),
            None => self.set_al_status(requested, None),
        }
    }

    /// The process image the assignment gives now, and the sync mode in
    /// 0x1C32/0x1C33:01 (2: DC SYNC0, 1: SM event; ETG.1020).
    fn latch_images(&mut self) {
        let (outputs, _) = self.dictionary.image(RX_ASSIGN);
        let (inputs, _) = self.dictionary.image(TX_ASSIGN);
        self.images = Some(Images { outputs, inputs });
        let sync1 = self.mem[REG_DC_ACTIVATION] & firmware::DC_SYNC1 != 0;
        let mode: u16 = match (self.firmware.latched().dc_sync, sync1) {
            (true, true) => 3,
            (true, false) => 2,
            (false, _) => 1,
        };
        for sm in [0x1c32, 0x1c33] {
            if self.dictionary.get(sm, 1).is_some() {
                self.dictionary.set(sm, 1, &mode.to_le_bytes(), coe::Access::ReadOnly);
            }
        }
    }

    /// Bytes of the output and input images the assignment gives now.
    fn image_lengths(&self) -> (usize, usize) {
        (self.dictionary.image(RX_ASSIGN).1, self.dictionary.image(TX_ASSIGN).1)
    }

    /// What the firmware reads at PRE-OP → SAFE-OP.
    fn at_safe_op(&self) -> AtSafeOp {
        let outputs = self.output_sm_controls();
        let (out_len, in_len) = self.image_lengths();
        AtSafeOp {
            has_outputs: out_len > 0 && outputs.clone().next().is_some(),
            has_inputs: in_len > 0,
            watchdog_time: rd16(&self.mem, REG_SM_WATCHDOG_TIME),
            watchdog_divider: rd16(&self.mem, REG_WATCHDOG_DIVIDER),
            watchdog_trigger: outputs.clone().any(|c| c & SM_WATCHDOG_TRIGGER != 0),
            dc_activation: self.mem[REG_DC_ACTIVATION],
            dc_mode: self.dc_mode,
        }
    }

    /// The control bytes, as configured, of the output SyncManagers.
    fn output_sm_controls(&self) -> impl Iterator<Item = u8> + Clone + '_ {
        self.spec
            .sync_managers
            .iter()
            .enumerate()
            .filter(|(_, sm)| sm.is_outputs())
            .map(|(i, _)| self.mem[REG_SM + 8 * i + 4])
    }

    /// PRE-OP → SAFE-OP checks each process-data SyncManager: at the SII's
    /// address, enabled, and as long as the PDO assignment's image (SSC
    /// `CheckSmSettings`); one with an empty image may stay off.
    fn process_data_config_error(&self) -> Option<u16> {
        let (out_len, in_len) = self.image_lengths();
        for (i, sm) in self.spec.sync_managers.iter().enumerate() {
            let want = match sm.kind {
                3 => out_len,
                4 => in_len,
                _ => continue,
            };
            let reg = REG_SM + 8 * i;
            let (start, len, on) =
                (rd16(&self.mem, reg), usize::from(rd16(&self.mem, reg + 2)), self.mem[reg + 6] & 1 == 1);
            let ok = if want == 0 { !on || len == 0 } else { start == sm.start && len == want && on };
            if !ok {
                return Some(if sm.is_outputs() { code::INVALID_OUTPUT_CONFIG } else { code::INVALID_INPUT_CONFIG });
            }
        }
        None
    }

    /// FMMU `i`, if enabled.
    pub fn fmmu(&self, i: usize) -> Option<Fmmu> {
        let r = self.mem.get(REG_FMMU + 16 * i..REG_FMMU + 16 * (i + 1)).filter(|_| i < FMMU_COUNT)?;
        (r[12] & 1 == 1).then(|| Fmmu {
            logical_start: u32::from_le_bytes([r[0], r[1], r[2], r[3]]),
            length: u16::from_le_bytes([r[4], r[5]]),
            physical_start: u16::from_le_bytes([r[8], r[9]]),
            read: r[11] & 1 != 0,
            write: r[11] & 2 != 0,
        })
    }

    /// Whether SyncManager `i`, as configured and enabled, covers any of
    /// `physical..physical + len`.
    fn sm_covers(&self, i: usize, physical: usize, len: usize) -> bool {
        let reg = REG_SM + 8 * i;
        let (start, sm_len) = (usize::from(rd16(&self.mem, reg)), usize::from(rd16(&self.mem, reg + 2)));
        self.mem[reg + 6] & 1 == 1 && physical < start + sm_len && physical + len > start
    }

    /// Process RAM the master wrote through an FMMU: an SM event of each
    /// output SyncManager it covers, which retriggers the watchdog where
    /// that SyncManager's control byte says so.
    pub fn process_data_written(&mut self, physical: usize, len: usize, now_ns: u64) {
        for (i, sm) in self.spec.sync_managers.iter().enumerate() {
            if sm.is_outputs() && self.sm_covers(i, physical, len) {
                self.firmware.output_event();
                if self.mem[REG_SM + 8 * i + 4] & SM_WATCHDOG_TRIGGER != 0 {
                    self.last_output_write_ns = Some(now_ns);
                }
            }
        }
    }

    /// Process RAM the master read through an FMMU: an input SM event.
    pub fn process_data_read(&mut self, physical: usize, len: usize) {
        let inputs = self.spec.sync_managers.iter().position(|sm| sm.is_inputs());
        if inputs.is_some_and(|i| self.sm_covers(i, physical, len)) {
            self.firmware.input_event();
        }
    }

    /// The process-data watchdog (ESC): expired when no triggering write
    /// came for 0x0420 × (0x0400 + 2) × 40 ns — the time as it stands now;
    /// 0 disables it. 0x0440 bit 0 shows it (1: running or off).
    fn watchdog_ok(&mut self, now_ns: u64) -> bool {
        let time = u64::from(rd16(&self.mem, REG_SM_WATCHDOG_TIME));
        let limit_ns = time * (u64::from(rd16(&self.mem, REG_WATCHDOG_DIVIDER)) + 2) * 40;
        let since = now_ns.saturating_sub(self.last_output_write_ns.unwrap_or(now_ns));
        let ok = time == 0 || since <= limit_ns;
        self.mem[REG_SM_WATCHDOG_STATUS] = u8::from(ok);
        ok
    }

    /// Time passing at `now_ns`, frame or not: the watchdog, SYNC0 and the
    /// firmware's checks; a terminal that fails one leaves OP with its
    /// code, one whose OP request waited for the sync sequence enters it.
    /// A silent terminal's run too: cut off the bus, its own clock counts.
    pub fn run_firmware(&mut self, now_ns: u64) {
        let watchdog_ok = self.watchdog_ok(now_ns);
        let (pulses, running) = self.sync0_pulses(now_ns);
        let in_op = self.al_state() == state::OP;
        let in_error = self.mem[REG_AL_STATUS] & 0x10 != 0;
        match self.firmware.advance(pulses, self.sync0_cycle_ns(), running, in_op, watchdog_ok) {
            Verdict::Stay => {}
            Verdict::GrantOp if !in_error && self.al_state() == state::SAFE_OP => self.set_al_status(state::OP, None),
            Verdict::GrantOp => {}
            Verdict::Fail(code) => self.set_al_status(state::SAFE_OP, Some(code)),
        }
    }

    /// Whether the outputs drive the hardware: in OP. Out of it (a
    /// watchdog, a sync error, a request) the terminal holds them at 0 V.
    pub fn outputs_live(&self) -> bool {
        self.al_state() == state::OP
    }

    /// The terminal loses its process-data mapping (its FMMUs cleared): it
    /// still answers register reads, but no logical datagram touches it
    /// (a fault to inject: the working counter falls short).
    pub fn lose_mapping(&mut self) {
        let fmmus = &mut self.mem[REG_FMMU..REG_FMMU + 16 * FMMU_COUNT];
        if self.lost_fmmus.is_none() {
            let mut kept = [0u8; 16 * FMMU_COUNT];
            kept.copy_from_slice(fmmus);
            self.lost_fmmus = Some(kept);
        }
        fmmus.fill(0);
    }

    /// The mapping a [`lose_mapping`](Self::lose_mapping) cleared comes back
    /// (a loose contact that holds again).
    pub fn restore_mapping(&mut self) {
        if let Some(fmmus) = self.lost_fmmus.take() {
            self.mem[REG_FMMU..REG_FMMU + 16 * FMMU_COUNT].copy_from_slice(&fmmus);
        }
    }

    /// The terminal drops to SAFE-OP with an error code (a fault to inject).
    pub fn leave_op(&mut self, code: u16) {
        self.set_al_status(state::SAFE_OP, Some(code));
    }

    /// Process RAM, for the terminal's own side (the PDI).
    pub fn ram(&self, at: u16, len: usize) -> &[u8] {
        &self.mem[usize::from(at)..usize::from(at) + len]
    }

    pub fn ram_mut(&mut self, at: u16, len: usize) -> &mut [u8] {
        &mut self.mem[usize::from(at)..usize::from(at) + len]
    }
}

impl Esc {
    /// The terminal's side of its inputs: `value` into the entry
    /// `index:sub` wherever the latched assignment put it (nothing if it
    /// is not mapped, or before SAFE-OP). Allocation-free: it runs on the
    /// master's RT thread in in-process tests.
    pub fn set_input(&mut self, index: u16, sub: u8, value: u64) {
        let Some(placed) = self.images.as_ref().and_then(|i| find(&i.inputs, index, sub)) else { return };
        let Some(sm) = self.spec.sync_managers.iter().find(|sm| sm.is_inputs()) else { return };
        let at = usize::from(sm.start);
        coe::put_bits(&mut self.mem[at..at + 64], placed.bit, placed.bits, value);
    }

    /// The value of the input entry `index:sub` as the master will read
    /// it, if mapped.
    pub fn input(&self, index: u16, sub: u8) -> Option<u64> {
        let placed = self.images.as_ref().and_then(|i| find(&i.inputs, index, sub))?;
        let sm = self.spec.sync_managers.iter().find(|sm| sm.is_inputs())?;
        let at = usize::from(sm.start);
        Some(coe::get_bits(&self.mem[at..at + 64], placed.bit, placed.bits))
    }

    /// The master's value of the output entry `index:sub`, if mapped.
    pub fn output(&self, index: u16, sub: u8) -> Option<u64> {
        let placed = self.images.as_ref().and_then(|i| find(&i.outputs, index, sub))?;
        let sm = self.spec.sync_managers.iter().find(|sm| sm.is_outputs())?;
        let at = usize::from(sm.start);
        Some(coe::get_bits(&self.mem[at..at + 64], placed.bit, placed.bits))
    }
}

fn find(placed: &[Placed], index: u16, sub: u8) -> Option<Placed> {
    placed.iter().copied().find(|p| (p.index, p.sub) == (index, sub))
}
