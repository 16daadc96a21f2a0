//! The four emulated terminals, written as our own data from these
//! sources (nothing here comes from the backend's code):
//!
//! - **[IgH]** `ethercat cstruct` listings — what IgH's master read over
//!   CoE from real terminals — published with users' applications: EL4134
//!   revision 0x03f90000 (0x1600–0x1603 → 0x70n0:01, 16 bit), EL5101
//!   revision 0x03ff0000 (0x1603/0x1A04 and the names of 0x6010:01–:10),
//!   EL5101 revision 0x03fd0000 (0x1600/0x1A00 with 0x7000/0x6000 entries),
//!   EL3104 revision 0x00100000 (the EL31xx "AI Standard" map).
//! - **[EtherLab]** the EtherLab Simulink blockset's digests of Beckhoff's
//!   ESI files: `el51xx.m` (from `Beckhoff EL5xxx.xml`): EL5101's 16-bit
//!   twins 0x1602/0x1A03, its 0x8010 settings, AssignActivate 0x0320;
//!   `el4xxx.m` (`Beckhoff EL4xxx.xml`): EL4134 revision 0x03f90000's
//!   "DC-Synchron" op mode, AssignActivate 0x0700 with SYNC1 10 µs after
//!   SYNC0; `el31xx_1.m` (`Beckhoff EL31xx.xml`): EL3102's "DC-Synchron",
//!   AssignActivate 0x0700 with SYNC1 5 µs after SYNC0 (for revision
//!   0x00130000; taken for ours).
//! - **[InfoSys]** Beckhoff's terminal documentation: EL5101's predefined
//!   assignment "Standard 16 Bit (MDP 511)" = 0x1602 + 0x1A03; EL41xx
//!   settings 0x80n0 (:05 watchdog reaction 0 = default output, 2 = last
//!   value; :13 default output); EL31xx settings 0x80n0 (:01 user scale,
//!   :02 presentation 0 = signed, 2 = magnitude + sign bit; :06 filter).
//! - **[ESI]** the SyncManager layout Beckhoff's ESI files give these
//!   terminals: mailbox out at 0x1000 (control 0x26), in at 0x1080
//!   (0x22), 128 bytes each; outputs at 0x1100 (0x64), inputs at 0x1180
//!   (0x20).
//!
//! Where the sources are silent the value is ours and says so: the EL3102
//! revision number of the AI Standard maps (the listing we have of an
//! EL3102, revision 0x00140000, shows an older 0x3101/0x3102 layout, not
//! emulated), 0x1C32/0x1C33's minimum cycle times, the firmware version
//! strings, and factory defaults of 0 for the settings.

use crate::coe::{Access, Dictionary, Mapped, RX_ASSIGN, TX_ASSIGN};
use crate::sii::{PdoSpec, SiiSpec, SmSpec};

pub const BECKHOFF: u32 = 0x0000_0002;
pub const EK1100: u32 = 0x044c_2c52;
pub const EL4134: u32 = 0x1026_3052;
pub const EL5101: u32 = 0x13ed_3052;
pub const EL3102: u32 = 0x0c1e_3052;

/// The revisions emulated.
pub const EL4134_REVISION: u32 = 0x03f9_0000;
pub const EL5101_REVISION: u32 = 0x03ff_0000;
/// An EL5101 with only the legacy maps (8-bit status, no TxPDO toggle).
pub const EL5101_LEGACY_REVISION: u32 = 0x03fd_0000;
/// Ours (see the module note).
pub const EL3102_REVISION: u32 = 0x0016_0000;

/// The EK1100's E-bus port: the terminals hang on its port 3 (port 1 is
/// the X2 socket to a further coupler).
pub const EK1100_EBUS_PORT: u8 = 3;

/// [ESI] SyncManager addresses.
pub const MAILBOX_OUT_AT: u16 = 0x1000;
pub const MAILBOX_IN_AT: u16 = 0x1080;
pub const MAILBOX_BYTES: u16 = 128;
pub const OUTPUTS_AT: u16 = 0x1100;
pub const INPUTS_AT: u16 = 0x1180;

/// A terminal: what its SII says, what its CoE dictionary holds, and the
/// DC mode its firmware runs in DC operation — AssignActivate's high byte,
/// what 0x0981 must then hold (0: no DC op mode).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Description {
    pub sii: SiiSpec,
    pub dictionary: Dictionary,
    pub dc_mode: u8,
}

/// [EtherLab] the DC modes: cyclic + SYNC0 (EL5101), cyclic + SYNC0 +
/// SYNC1 (EL4134, EL3102).
const DC_SYNC0: u8 = 0x03;
const DC_SYNC01: u8 = 0x07;

/// [IgH] EL5101 revision 0x03ff0000's status bits 0x6010:01–:10 (latch C
/// valid … TxPDO state :0F, TxPDO toggle :10), 1 bit each.
pub mod el5101_status {
    pub const SYNC_ERROR: u8 = 0x0e;
    pub const TXPDO_STATE: u8 = 0x0f;
    pub const TXPDO_TOGGLE: u8 = 0x10;
}

/// [IgH] the EL31xx AI Standard entries of channel n (0x60n0).
pub mod ai {
    pub const UNDERRANGE: u8 = 0x01;
    pub const OVERRANGE: u8 = 0x02;
    pub const ERROR: u8 = 0x07;
    pub const VALUE: u8 = 0x11;
    /// In the TxPDO parameter object 0x18nn of the channel's PDO.
    pub const TXPDO_STATE: u8 = 0x07;
    pub const TXPDO_TOGGLE: u8 = 0x09;
}

fn u16le(v: u16) -> Vec<u8> {
    v.to_le_bytes().to_vec()
}

/// The objects every CoE terminal here has: name, versions, identity,
/// SyncManager types, the SM parameter objects.
fn common(d: &mut Dictionary, name: &str, product_id: u32, revision: u32) {
    d.set(0x1008, 0, name.as_bytes(), Access::ReadOnly);
    d.set(0x1009, 0, b"00", Access::ReadOnly);
    // Ours, and later than the EL41xx's 01 (which cannot run DC below
    // 400 µs).
    d.set(0x100a, 0, b"03", Access::ReadOnly);
    let identity: Vec<Vec<u8>> = [BECKHOFF, product_id, revision, 0].iter().map(|v| v.to_le_bytes().to_vec()).collect();
    d.set_list(0x1018, &identity, Access::ReadOnly);
    d.set_list(0x1c00, &[vec![1], vec![2], vec![3], vec![4]], Access::ReadOnly);
    for sm in [0x1c32u16, 0x1c33] {
        // :01 sync mode (the firmware sets it at SAFE-OP), :02 cycle time,
        // :05 minimum cycle time (ours: 100 µs), :0B SM events missed,
        // :20 sync error.
        d.set(sm, 0x01, &u16le(0), Access::ReadOnly);
        d.set(sm, 0x02, &0u32.to_le_bytes(), Access::ReadOnly);
        d.set(sm, 0x05, &100_000u32.to_le_bytes(), Access::ReadOnly);
        d.set(sm, 0x0b, &u16le(0), Access::ReadOnly);
        d.set(sm, 0x20, &[0], Access::ReadOnly);
    }
}

fn sii(product_id: u32, revision: u32, name: &'static str, d: &Dictionary) -> SiiSpec {
    let identity = SiiSpec {
        vendor_id: BECKHOFF,
        product_id,
        revision,
        serial: 0,
        name,
        sync_managers: vec![],
        tx_pdos: vec![],
        rx_pdos: vec![],
    };
    let sms = vec![
        SmSpec::mailbox_out(MAILBOX_OUT_AT, MAILBOX_BYTES),
        SmSpec::mailbox_in(MAILBOX_IN_AT, MAILBOX_BYTES),
        SmSpec::outputs(OUTPUTS_AT, 0),
        SmSpec::inputs(INPUTS_AT, 0),
    ];
    sii_from(&identity, d, sms)
}

/// The SII of `identity`'s terminal with dictionary `d`: its PDOs as
/// assigned, `sync_managers` with the process-data ones as long as their
/// images.
pub(crate) fn sii_from(identity: &SiiSpec, d: &Dictionary, mut sync_managers: Vec<SmSpec>) -> SiiSpec {
    let (_, out_len) = d.image(RX_ASSIGN);
    let (_, in_len) = d.image(TX_ASSIGN);
    for sm in &mut sync_managers {
        if sm.is_outputs() {
            sm.length = out_len as u16;
        } else if sm.is_inputs() {
            sm.length = in_len as u16;
        }
    }
    let pdos = |assign: u16, sm: u8| {
        d.assigned(assign)
            .into_iter()
            .map(|index| PdoSpec { index, sync_manager: sm, entries: d.mapping(index) })
            .collect::<Vec<_>>()
    };
    SiiSpec { sync_managers, tx_pdos: pdos(TX_ASSIGN, 3), rx_pdos: pdos(RX_ASSIGN, 2), ..identity.clone() }
}

pub(crate) fn assign(d: &mut Dictionary, index: u16, pdos: &[u16]) {
    let values: Vec<Vec<u8>> = pdos.iter().map(|&p| u16le(p)).collect();
    d.set_list(index, &values, Access::PreOpOnly);
    // Room for more than the default: the master may assign up to 4.
    for s in pdos.len() as u8 + 1..=4 {
        d.set(index, s, &u16le(0), Access::PreOpOnly);
    }
}

/// Settings of one byte each, factory default 0.
fn settings(d: &mut Dictionary, index: u16, subs: &[u8]) {
    for &s in subs {
        d.set(index, s, &[0], Access::ReadWrite);
    }
}

/// The bus coupler: no mailbox, no process data.
pub fn ek1100() -> Description {
    let sii = SiiSpec {
        vendor_id: BECKHOFF,
        product_id: EK1100,
        revision: 0x0001_0000,
        serial: 0,
        name: "EK1100",
        sync_managers: vec![],
        tx_pdos: vec![],
        rx_pdos: vec![],
    };
    Description { sii, dictionary: Dictionary::default(), dc_mode: 0 }
}

/// Four 16-bit ±10 V outputs.
pub fn el4134() -> Description {
    let mut d = Dictionary::default();
    common(&mut d, "EL4134", EL4134, EL4134_REVISION);
    for ch in 0..4u16 {
        d.set_pdo(0x1600 + ch, &[(0x7000 + 0x10 * ch, 1, 16)], Access::ReadOnly);
        d.set(0x7000 + 0x10 * ch, 1, &u16le(0), Access::ReadOnly);
        let s = 0x8000 + 0x10 * ch;
        settings(&mut d, s, &[0x01, 0x02, 0x05, 0x07]);
        d.set(s, 0x08, &[1], Access::ReadWrite); // vendor calibration on
        d.set(s, 0x13, &u16le(0), Access::ReadWrite); // default output
    }
    assign(&mut d, RX_ASSIGN, &[0x1600, 0x1601, 0x1602, 0x1603]);
    assign(&mut d, TX_ASSIGN, &[]);
    Description { sii: sii(EL4134, EL4134_REVISION, "EL4134", &d), dictionary: d, dc_mode: DC_SYNC01 }
}

/// [IgH]/[EtherLab] the MDP 511 status of EL5101 revision 0x03ff0000,
/// with a counter and latch of `bits`.
fn el5101_status(bits: u8) -> Vec<Mapped> {
    let mut e: Vec<Mapped> = (1..=0x10).map(|s| (0x6010, s, 1)).collect();
    e.push((0x6010, 0x11, bits));
    e.push((0x6010, 0x12, bits));
    e
}

fn el5101_control(bits: u8) -> Vec<Mapped> {
    vec![(0x7010, 1, 1), (0x7010, 2, 1), (0x7010, 3, 1), (0x7010, 4, 1), (0, 0, 4), (0, 0, 8), (0x7010, 0x11, bits)]
}

/// Incremental encoder, MDP 511 maps, 16-bit default.
pub fn el5101() -> Description {
    let mut d = Dictionary::default();
    common(&mut d, "EL5101", EL5101, EL5101_REVISION);
    d.set_pdo(0x1602, &el5101_control(16), Access::ReadOnly);
    d.set_pdo(0x1603, &el5101_control(32), Access::ReadOnly);
    d.set_pdo(0x1a03, &el5101_status(16), Access::ReadOnly);
    d.set_pdo(0x1a04, &el5101_status(32), Access::ReadOnly);
    for s in 1..=0x10 {
        d.set(0x6010, s, &[0], Access::ReadOnly);
    }
    d.set(0x6010, 0x11, &0u32.to_le_bytes(), Access::ReadOnly);
    d.set(0x6010, 0x12, &0u32.to_le_bytes(), Access::ReadOnly);
    for s in 1..=4 {
        d.set(0x7010, s, &[0], Access::ReadOnly);
    }
    d.set(0x7010, 0x11, &0u32.to_le_bytes(), Access::ReadOnly);
    // [EtherLab] :01 C reset, :02 extern reset, :03 up/down counter, :04
    // gate polarity, :08 filter off, :0A micro increments, :0E reversion.
    settings(&mut d, 0x8010, &[0x01, 0x02, 0x03, 0x04, 0x08, 0x0a, 0x0e]);
    assign(&mut d, RX_ASSIGN, &[0x1602]);
    assign(&mut d, TX_ASSIGN, &[0x1a03]);
    Description { sii: sii(EL5101, EL5101_REVISION, "EL5101", &d), dictionary: d, dc_mode: DC_SYNC0 }
}

/// [IgH] an EL5101 whose dictionary has only the legacy maps: 0x1600 =
/// control (8) + set value (16), 0x1A00 = status (8) + counter (16) +
/// latch (16); no TxPDO toggle.
pub fn el5101_legacy() -> Description {
    let mut d = Dictionary::default();
    common(&mut d, "EL5101", EL5101, EL5101_LEGACY_REVISION);
    d.set_pdo(0x1600, &[(0x7000, 1, 8), (0x7000, 2, 16)], Access::ReadOnly);
    d.set_pdo(0x1a00, &[(0x6000, 1, 8), (0x6000, 2, 16), (0x6000, 3, 16)], Access::ReadOnly);
    d.set(0x6000, 1, &[0], Access::ReadOnly);
    d.set(0x6000, 2, &u16le(0), Access::ReadOnly);
    d.set(0x6000, 3, &u16le(0), Access::ReadOnly);
    assign(&mut d, RX_ASSIGN, &[0x1600]);
    assign(&mut d, TX_ASSIGN, &[0x1a00]);
    Description { sii: sii(EL5101, EL5101_LEGACY_REVISION, "EL5101", &d), dictionary: d, dc_mode: DC_SYNC0 }
}

/// [IgH] the AI Standard map of channel `ch` (0, 1): its PDO 0x1A00 +
/// 2ch, whose parameter object 0x1800 + 2ch holds the TxPDO state and
/// toggle.
fn ai_standard(ch: u16) -> Vec<Mapped> {
    let (obj, param) = (0x6000 + 0x10 * ch, 0x1800 + 2 * ch);
    vec![
        (obj, ai::UNDERRANGE, 1),
        (obj, ai::OVERRANGE, 1),
        (obj, 0x03, 2),
        (obj, 0x05, 2),
        (obj, ai::ERROR, 1),
        (0, 0, 1),
        (0, 0, 5),
        (0x1c32, 0x20, 1),
        (param, ai::TXPDO_STATE, 1),
        (param, ai::TXPDO_TOGGLE, 1),
        (obj, ai::VALUE, 16),
    ]
}

/// Two 16-bit ±10 V inputs, AI Standard per channel (4 bytes each).
pub fn el3102() -> Description {
    let mut d = Dictionary::default();
    common(&mut d, "EL3102", EL3102, EL3102_REVISION);
    for ch in 0..2u16 {
        d.set_pdo(0x1a00 + 2 * ch, &ai_standard(ch), Access::ReadOnly);
        // AI Compact: the value alone.
        d.set_pdo(0x1a01 + 2 * ch, &[(0x6000 + 0x10 * ch, ai::VALUE, 16)], Access::ReadOnly);
        for (s, bytes) in [(1, 1), (2, 1), (3, 1), (5, 1), (7, 1), (0x11, 2)] {
            d.set(0x6000 + 0x10 * ch, s, &vec![0; bytes], Access::ReadOnly);
        }
        d.set(0x1800 + 2 * ch, ai::TXPDO_STATE, &[0], Access::ReadOnly);
        d.set(0x1800 + 2 * ch, ai::TXPDO_TOGGLE, &[0], Access::ReadOnly);
        settings(&mut d, 0x8000 + 0x10 * ch, &[0x01, 0x02, 0x05, 0x06, 0x07, 0x08, 0x0a]);
        d.set(0x8000 + 0x10 * ch, 0x0b, &[1], Access::ReadWrite); // vendor calibration on
    }
    assign(&mut d, RX_ASSIGN, &[]);
    assign(&mut d, TX_ASSIGN, &[0x1a00, 0x1a02]);
    Description { sii: sii(EL3102, EL3102_REVISION, "EL3102", &d), dictionary: d, dc_mode: DC_SYNC01 }
}

/// ±10 V full scale of the 16-bit analogue terminals.
pub const FULL_SCALE_V: f64 = 10.0;
pub const FULL_SCALE_COUNTS: f64 = 32767.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_images_have_beckhoffs_sizes() {
        let sizes = |d: Description| (d.dictionary.image(TX_ASSIGN).1, d.dictionary.image(RX_ASSIGN).1);
        assert_eq!(sizes(el4134()), (0, 8));
        assert_eq!(sizes(el5101()), (6, 4));
        assert_eq!(sizes(el5101_legacy()), (5, 3));
        assert_eq!(sizes(el3102()), (8, 0));
        // The AI Standard toggle is bit 15 of each channel's word.
        let (placed, _) = el3102().dictionary.image(TX_ASSIGN);
        let toggle2 = placed.iter().find(|p| (p.index, p.sub) == (0x1802, ai::TXPDO_TOGGLE)).map(|p| p.bit);
        assert_eq!(toggle2, Some(32 + 15));
    }
}
