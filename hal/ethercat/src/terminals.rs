//! What piezod asks of each terminal, by object: the start-up list written
//! in PRE-OP and read back, and the entries the cycle reads or writes, each
//! with the objects firmware editions use for it. From Beckhoff's terminal
//! documentation (InfoSys: EL41xx, EL31xx, EL5101 object descriptions and
//! predefined PDO assignments) and CoE listings of real terminals; the
//! first power-up guide in the crate's README says what to compare with
//! the ESI files of the terminals at hand.

use crate::config::{EL3102, EL4134, EL5101};
use crate::objects::{Object, RX_ASSIGN, Step, TX_ASSIGN};

/// A terminal's DC op mode ("DC-Synchron") as its ESI describes it:
/// AssignActivate (0x0980: the low byte says which latch units the
/// terminal's own controller drives, the high byte is 0x0981's activation
/// — cyclic operation, SYNC0, SYNC1) and, where it activates SYNC1, how
/// long after SYNC0 that fires (ns; 0x09A4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DcMode {
    pub assign_activate: u16,
    pub sync1_after_ns: Option<u32>,
}

impl core::fmt::Display for DcMode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.sync1_after_ns {
            Some(ns) => write!(f, "SYNC0 + SYNC1 {ns} ns after it (AssignActivate {:#06x})", self.assign_activate),
            None => write!(f, "SYNC0 (AssignActivate {:#06x})", self.assign_activate),
        }
    }
}

/// The DC op mode of each terminal of the rig, from the EtherLab
/// blockset's digests of Beckhoff's ESI files: `el4xxx.m` (EL4134
/// revision 0x03f90000: 0x0700, SYNC1 10 µs after SYNC0), `el51xx.m`
/// (EL5101: 0x0320, SYNC0 with latch unit 1 at the terminal),
/// `el31xx_1.m` (EL3102 revision 0x00130000: 0x0700, SYNC1 5 µs after).
/// A firmware running another mode than the master's refuses SAFE-OP
/// (0x0030, "invalid DC SYNC configuration"; ethercrab's DC example
/// found an EL4102 staying out of OP without its SYNC1). The coupler,
/// and anything not listed, gets no SYNC: the first power-up guide says
/// to compare these with the ESI files of the terminals at hand.
pub fn dc_mode(product_id: u32) -> Option<DcMode> {
    match product_id {
        EL4134 => Some(DcMode { assign_activate: 0x0700, sync1_after_ns: Some(10_000) }),
        EL5101 => Some(DcMode { assign_activate: 0x0320, sync1_after_ns: None }),
        EL3102 => Some(DcMode { assign_activate: 0x0700, sync1_after_ns: Some(5_000) }),
        _ => None,
    }
}

/// EL4134 channel `ch` (0…3): its output 0x70n0:01, INT16.
pub fn dac_output(ch: u16) -> Object {
    Object(0x7000 + 0x10 * ch, 0x01)
}

/// The EL4134's list: the four channel PDOs 0x1600–0x1603, and per
/// channel (0x80n0) the watchdog reaction "default output" (:05 = 0) with
/// the default output 0 V (:13), user scale off (:01), signed
/// presentation (:02): a terminal another master left at "hold the last
/// value" would keep the legs live after a fault.
pub fn dac_start_up() -> Vec<Step> {
    let mut steps = vec![Step::Assign(RX_ASSIGN, vec![0x1600, 0x1601, 0x1602, 0x1603])];
    for ch in 0..4u16 {
        let s = 0x8000 + 0x10 * ch;
        steps.push(Step::Set(Object(s, 0x05), 0, 1, "watchdog reaction: the default output"));
        steps.push(Step::Set(Object(s, 0x13), 0, 2, "the default output: 0 V"));
        steps.push(Step::Set(Object(s, 0x01), 0, 1, "user scale off"));
        steps.push(Step::Set(Object(s, 0x02), 0, 1, "signed presentation"));
    }
    steps
}

/// The EL5101's counter in the MDP 511 maps (0x6010:11, 16 or 32 bit).
pub const COUNTER: [Object; 1] = [Object(0x6010, 0x11)];
/// Its TxPDO toggle: 0x6010:10 in revision 0x03ff0000's listing, 0x1803:09
/// / 0x1804:09 in the ESI digest of 0x1A03 / 0x1A04.
pub const ENCODER_TOGGLE: [Object; 3] = [Object(0x6010, 0x10), Object(0x1803, 0x09), Object(0x1804, 0x09)];
/// The bit that makes its count invalid: TxPDO state. (The sync error
/// bit, 0x6010:0E / 0x1C32:20, is not one: Beckhoff sets it for the cycle
/// after a SYNC0 without new data — a frame ridden through — while the
/// count stays good; a terminal that stays out of step leaves OP with
/// 0x001A, which faults.)
pub const ENCODER_INVALID: [(&str, [Object; 3]); 1] =
    [("count invalid (TxPDO state bit)", [Object(0x6010, 0x0f), Object(0x1803, 0x07), Object(0x1804, 0x07)])];

/// The EL5101's list: "Standard 16 Bit (MDP 511)" (0x1602 + 0x1A03) or
/// its 32-bit twin (0x1603 + 0x1A04), and 0x8010 as a position encoder
/// needs it: no counter reset on the C track or the external input,
/// quadrature (not up/down) counting, whole counts.
pub fn encoder_start_up(counter_bits: u32) -> Vec<Step> {
    let (rx, tx) = if counter_bits == 32 { (0x1603, 0x1a04) } else { (0x1602, 0x1a03) };
    vec![
        Step::Assign(RX_ASSIGN, vec![rx]),
        Step::Assign(TX_ASSIGN, vec![tx]),
        Step::Set(Object(0x8010, 0x01), 0, 1, "no counter reset on the C track"),
        Step::Set(Object(0x8010, 0x02), 0, 1, "no counter reset on the external input"),
        Step::Set(Object(0x8010, 0x03), 0, 1, "quadrature counting, not up/down"),
        Step::Set(Object(0x8010, 0x0a), 0, 1, "whole counts (no micro increments)"),
    ]
}

/// EL3102 channel `ch` (1, 2): its "AI Standard" entries (0x60n0) and
/// its PDO's parameter object (0x1800, 0x1802).
pub struct AiChannel {
    pub value: Object,
    pub toggle: Object,
    /// The bits that make its value invalid (the sync error bit is not
    /// one, as for the encoder).
    pub invalid: [(&'static str, Object); 4],
}

pub fn ai_channel(ch: u16) -> AiChannel {
    let (obj, param) = (0x6000 + 0x10 * (ch - 1), 0x1800 + 2 * (ch - 1));
    AiChannel {
        value: Object(obj, 0x11),
        toggle: Object(param, 0x09),
        invalid: [
            ("input under range (status bit)", Object(obj, 0x01)),
            ("input over range (status bit)", Object(obj, 0x02)),
            ("input in error (status bit)", Object(obj, 0x07)),
            ("input invalid (TxPDO state bit)", Object(param, 0x07)),
        ],
    }
}

/// The EL3102's list: AI Standard for both channels (0x1A00, 0x1A02), and
/// per channel user scale off, signed presentation, filter off (the
/// filter decimates: no value per cycle).
pub fn sensor_start_up() -> Vec<Step> {
    let mut steps = vec![Step::Assign(TX_ASSIGN, vec![0x1a00, 0x1a02])];
    for ch in 0..2u16 {
        let s = 0x8000 + 0x10 * ch;
        steps.push(Step::Set(Object(s, 0x01), 0, 1, "user scale off"));
        steps.push(Step::Set(Object(s, 0x02), 0, 1, "signed presentation"));
        steps.push(Step::Set(Object(s, 0x06), 0, 1, "filter off"));
    }
    steps
}
