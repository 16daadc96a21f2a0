//! The application side of a terminal: what the microcontroller behind an
//! ESC checks on top of the registers. Beckhoff's EL4134/EL5101/EL3102
//! firmware is not public; ETG's EtherCAT Slave Stack Code (SSC 5.13, the
//! stack third-party terminals run) is the reference, and every rule here
//! names the SSC function it comes from:
//!
//! - **Watchdog, at PRE-OP → SAFE-OP** (`ecatslv.c`, `StartInputHandler`):
//!   0x0420 and the divider 0x0400 are read once; a terminal with outputs
//!   whose time is non-zero keeps the watchdog active (`EcatWdValue`), and
//!   an active watchdog without the watchdog-trigger bit (bit 6 of the
//!   output SyncManager's control byte) — or a trigger bit with time 0 — is
//!   refused with 0x001F, "invalid watchdog configuration". A time written
//!   later is not seen by this check.
//! - **DC mode, at PRE-OP → SAFE-OP** (`StartInputHandler`): with SYNC0
//!   or SYNC1 switched on in 0x0981, the register must be exactly the
//!   firmware's own DC mode (cyclic + SYNC0, or cyclic + SYNC0 + SYNC1 —
//!   what its ESI's `<Dc><OpMode>` AssignActivate says), else 0x0030,
//!   "invalid DC SYNC configuration"; with neither it runs SM-synchronous.
//! - **SYNC0 against SM events** (`ecatappl.c`, `Sync0_Isr` / `PDI_Isr`):
//!   with DC synchronisation active (0x0981 cyclic + SYNC0 at the
//!   transition), each SYNC0 counts up a counter an SM event resets; a
//!   SYNC0 that finds it above 1 adds 3 to the missed counter (0x1C32:11),
//!   each output event subtracts 1; an input-only terminal resets both when
//!   its inputs were read since the last SYNC0.
//! - **Sequence valid** (`DC_CheckWatchdog`): SYNC0 running and the missed
//!   counter below the sync error counter limit (0x10F1:02; the SSC's
//!   `MAX_SM_EVENT_MISSED` is 4; a limit of 0 disables the check).
//! - **SAFE-OP → OP with DC** (`StartOutputHandler`, `AL_ControlRes`): the
//!   transition stays pending until the sequence has been valid for 200 ms
//!   (`i16WaitForPllRunningTimeout`), reset whenever it is not.
//! - **In OP** (`CheckIfEcatError`): an active watchdog that expired →
//!   SAFE-OP + error 0x001B; no SYNC0 → 0x002C; sequence not valid →
//!   0x001A.
//!
//! The SSC evaluates validity on a 1 ms timer; here it is evaluated at each
//! SYNC0, which for cycles up to 1 ms is at least as often.

/// AL status codes the firmware sets (ETG.1000.6, table "AL Status Codes").
pub mod code {
    pub const SYNC_ERROR: u16 = 0x001a;
    pub const SM_WATCHDOG: u16 = 0x001b;
    pub const INVALID_WATCHDOG_CONFIG: u16 = 0x001f;
    pub const FATAL_SYNC_ERROR: u16 = 0x002c;
    pub const INVALID_DC_SYNC_CONFIG: u16 = 0x0030;
}

/// 0x0981's bits: cyclic operation, SYNC0, SYNC1.
pub const DC_CYCLIC: u8 = 0x01;
pub const DC_SYNC0: u8 = 0x02;
pub const DC_SYNC1: u8 = 0x04;

/// The SSC's default sync error counter limit (`MAX_SM_EVENT_MISSED`).
pub const DEFAULT_SYNC_ERROR_LIMIT: u16 = 4;
/// How long the SM/SYNC0 sequence must hold before OP is granted.
const PLL_VALID_NS: u64 = 200_000_000;
/// SYNC0 pulses worked through per call: after this many without an SM
/// event the counters stand where more would leave them.
const MAX_PULSES_PER_STEP: u64 = 1024;

/// What the firmware latched at PRE-OP → SAFE-OP.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Latched {
    pub watchdog_active: bool,
    pub dc_sync: bool,
}

/// What the ESC's registers tell the firmware at a transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AtSafeOp {
    pub has_outputs: bool,
    pub has_inputs: bool,
    /// 0x0420 and 0x0400.
    pub watchdog_time: u16,
    pub watchdog_divider: u16,
    /// Bit 6 of the output SyncManager's control byte.
    pub watchdog_trigger: bool,
    /// 0x0981 as the master left it, and the firmware's own DC mode (its
    /// value in DC operation; 0: the terminal has none).
    pub dc_activation: u8,
    pub dc_mode: u8,
}

/// The firmware's verdict after time passed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Nothing changes.
    Stay,
    /// The pending SAFE-OP → OP transition completes.
    GrantOp,
    /// Back to SAFE-OP with this error code.
    Fail(u16),
}

/// One terminal's firmware state.
#[derive(Debug, Clone)]
pub struct Firmware {
    /// 0x10F1:02.
    pub sync_error_limit: u16,
    latched: Latched,
    has_outputs: bool,
    sync0_since_sm: u16,
    missed: u16,
    inputs_read: bool,
    sequence_valid: bool,
    /// A SAFE-OP → OP request waiting for the sequence, and how long the
    /// sequence has been valid since.
    op_pending: bool,
    valid_ns: u64,
}

impl Default for Firmware {
    fn default() -> Self {
        Firmware {
            sync_error_limit: DEFAULT_SYNC_ERROR_LIMIT,
            latched: Latched::default(),
            has_outputs: false,
            sync0_since_sm: 0,
            missed: 0,
            inputs_read: false,
            sequence_valid: false,
            op_pending: false,
            valid_ns: 0,
        }
    }
}

impl Firmware {
    /// PRE-OP → SAFE-OP: latches the watchdog and the sync mode; `Err` is
    /// the AL status code of a refusal.
    pub fn start_inputs(&mut self, at: AtSafeOp) -> Result<(), u16> {
        let active = at.has_outputs && at.watchdog_time != 0 && at.watchdog_divider != 0;
        let trigger = at.has_outputs && at.watchdog_trigger;
        if active != trigger {
            return Err(code::INVALID_WATCHDOG_CONFIG);
        }
        let has_process_data = at.has_outputs || at.has_inputs;
        let dc_on = at.dc_activation & (DC_SYNC0 | DC_SYNC1) != 0;
        if has_process_data && dc_on && at.dc_activation != at.dc_mode {
            return Err(code::INVALID_DC_SYNC_CONFIG);
        }
        self.latched = Latched { watchdog_active: active, dc_sync: dc_on && has_process_data };
        self.has_outputs = at.has_outputs;
        self.reset_sync();
        Ok(())
    }

    /// SAFE-OP → OP requested: granted at once without DC, else pending.
    pub fn request_op(&mut self) -> Verdict {
        if !self.latched.dc_sync {
            return Verdict::GrantOp;
        }
        self.missed = 0;
        self.op_pending = true;
        self.valid_ns = 0;
        Verdict::Stay
    }

    /// Back to PRE-OP or INIT: nothing latched any more.
    pub fn stop(&mut self) {
        self.latched = Latched::default();
        self.op_pending = false;
        self.reset_sync();
    }

    fn reset_sync(&mut self) {
        self.sync0_since_sm = 0;
        self.missed = 0;
        self.inputs_read = false;
        self.sequence_valid = false;
    }

    pub fn latched(&self) -> Latched {
        self.latched
    }

    /// 0x1C32:11 (outputs) or 0x1C33:11 (input-only terminals).
    pub fn missed_counter(&self) -> u16 {
        self.missed
    }

    /// The master wrote the outputs (an output SyncManager's buffer).
    pub fn output_event(&mut self) {
        self.sync0_since_sm = 0;
        self.missed = self.missed.saturating_sub(1);
    }

    /// The master read the inputs.
    pub fn input_event(&mut self) {
        self.inputs_read = true;
    }

    /// `pulses` SYNC0 pulses `cycle_ns` apart went by (SYNC0 running when
    /// `running`), then `in_op` and `watchdog_ok` say where the terminal
    /// stands: the firmware's verdict.
    pub fn advance(&mut self, pulses: u64, cycle_ns: u64, running: bool, in_op: bool, watchdog_ok: bool) -> Verdict {
        if self.latched.dc_sync {
            for _ in 0..pulses.min(MAX_PULSES_PER_STEP) {
                self.sync0(cycle_ns, running);
            }
            if !running {
                self.sequence_valid = false;
                self.valid_ns = 0;
            }
        }
        if in_op {
            if self.latched.watchdog_active && !watchdog_ok {
                return Verdict::Fail(code::SM_WATCHDOG);
            }
            if self.latched.dc_sync && !running {
                return Verdict::Fail(code::FATAL_SYNC_ERROR);
            }
            if self.latched.dc_sync && !self.sequence_valid {
                return Verdict::Fail(code::SYNC_ERROR);
            }
            return Verdict::Stay;
        }
        if self.op_pending && self.sequence_valid && self.valid_ns >= PLL_VALID_NS {
            self.op_pending = false;
            return Verdict::GrantOp;
        }
        Verdict::Stay
    }

    /// One SYNC0 pulse (`Sync0_Isr`, then `DC_CheckWatchdog`).
    fn sync0(&mut self, cycle_ns: u64, running: bool) {
        if self.sync0_since_sm > 1 && self.missed <= self.sync_error_limit {
            self.missed = self.missed.saturating_add(3);
        }
        if !self.has_outputs && self.inputs_read {
            self.sync0_since_sm = 0;
            self.missed = 0;
        } else {
            self.sync0_since_sm = self.sync0_since_sm.saturating_add(1);
        }
        self.inputs_read = false;
        let valid = running && (self.sync_error_limit == 0 || self.missed < self.sync_error_limit);
        self.sequence_valid = valid;
        self.valid_ns = if valid { self.valid_ns.saturating_add(cycle_ns) } else { 0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn safe_op(fw: &mut Firmware, time: u16, trigger: bool) -> Result<(), u16> {
        fw.start_inputs(AtSafeOp {
            has_outputs: true,
            has_inputs: false,
            watchdog_time: time,
            watchdog_divider: 2498,
            watchdog_trigger: trigger,
            dc_activation: DC_CYCLIC | DC_SYNC0,
            dc_mode: DC_CYCLIC | DC_SYNC0,
        })
    }

    #[test]
    fn dc_on_must_be_the_firmwares_own_mode_and_dc_off_runs_sm_synchronous() {
        let at = |activation, mode| AtSafeOp {
            has_outputs: false,
            has_inputs: true,
            watchdog_time: 0,
            watchdog_divider: 2498,
            watchdog_trigger: false,
            dc_activation: activation,
            dc_mode: mode,
        };
        let both = DC_CYCLIC | DC_SYNC0 | DC_SYNC1;
        let mut fw = Firmware::default();
        assert_eq!(fw.start_inputs(at(DC_CYCLIC | DC_SYNC0, both)), Err(code::INVALID_DC_SYNC_CONFIG));
        assert_eq!(fw.start_inputs(at(both, DC_CYCLIC | DC_SYNC0)), Err(code::INVALID_DC_SYNC_CONFIG));
        assert_eq!(fw.start_inputs(at(both, both)), Ok(()));
        assert!(fw.latched().dc_sync);
        assert_eq!(fw.start_inputs(at(0, both)), Ok(()));
        assert!(!fw.latched().dc_sync, "no SYNC at all: SM-synchronous");
    }

    #[test]
    fn a_watchdog_time_and_the_trigger_bit_must_agree() {
        let mut fw = Firmware::default();
        assert_eq!(safe_op(&mut fw, 0, true), Err(code::INVALID_WATCHDOG_CONFIG));
        assert_eq!(safe_op(&mut fw, 100, false), Err(code::INVALID_WATCHDOG_CONFIG));
        assert_eq!(safe_op(&mut fw, 0, false), Ok(()));
        assert!(!fw.latched().watchdog_active);
        assert_eq!(safe_op(&mut fw, 100, true), Ok(()));
        assert!(fw.latched().watchdog_active);
    }

    #[test]
    fn op_waits_for_200_ms_of_valid_sequence_and_one_missed_frame_is_tolerated() {
        let mut fw = Firmware::default();
        safe_op(&mut fw, 100, true).unwrap();
        assert_eq!(fw.request_op(), Verdict::Stay);
        let cycle = 250_000;
        // 799 cycles of SM event + SYNC0: 199.75 ms valid, still pending.
        for _ in 0..799 {
            fw.output_event();
            assert_eq!(fw.advance(1, cycle, true, false, true), Verdict::Stay);
        }
        fw.output_event();
        assert_eq!(fw.advance(1, cycle, true, false, true), Verdict::GrantOp);
        // In OP: two SYNC0s without a frame pass unpunished, three do not
        // (3 missed < 4), a fourth frame-less SYNC0 makes 6 ≥ 4.
        fw.output_event();
        assert_eq!(fw.advance(2, cycle, true, true, true), Verdict::Stay);
        assert_eq!(fw.missed_counter(), 0);
        assert_eq!(fw.advance(1, cycle, true, true, true), Verdict::Stay);
        assert_eq!(fw.missed_counter(), 3);
        assert_eq!(fw.advance(1, cycle, true, true, true), Verdict::Fail(code::SYNC_ERROR));
    }

    #[test]
    fn in_op_an_expired_watchdog_fails_first_and_a_stopped_sync0_is_fatal() {
        let mut fw = Firmware::default();
        safe_op(&mut fw, 100, true).unwrap();
        fw.request_op();
        fw.output_event();
        assert_eq!(fw.advance(1, 250_000, true, true, false), Verdict::Fail(code::SM_WATCHDOG));
        assert_eq!(fw.advance(0, 250_000, false, true, true), Verdict::Fail(code::FATAL_SYNC_ERROR));
    }
}
