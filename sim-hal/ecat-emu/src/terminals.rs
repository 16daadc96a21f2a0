//! The four emulated terminals: identities (Beckhoff's vendor ID 2 and the
//! public product codes, whose high word is the terminal number in hex) and
//! PDO layouts after Beckhoff's public documentation of the standard PDOs.
//! They are "-like" devices: without a mailbox, so the master reads their
//! PDOs from the SII instead of over CoE, and their process data sit in
//! SyncManagers 0/1.

use crate::sii::{PdoSpec, SiiSpec, SmSpec};

pub const BECKHOFF: u32 = 0x0000_0002;
pub const EK1100: u32 = 0x044c_2c52;
pub const EL4134: u32 = 0x1026_3052;
pub const EL5101: u32 = 0x13ed_3052;
pub const EL3102: u32 = 0x0c1e_3052;

/// The EK1100's E-bus port: the terminals hang on its port 3 (port 1 is
/// the X2 socket to a further coupler).
pub const EK1100_EBUS_PORT: u8 = 3;

/// Where each terminal's process data live in its RAM.
pub const DAC_OUTPUTS_AT: u16 = 0x1100;
pub const ENCODER_OUTPUTS_AT: u16 = 0x1000;
pub const ENCODER_INPUTS_AT: u16 = 0x1100;
pub const ADC_INPUTS_AT: u16 = 0x1100;

/// Status-byte bits of the emulated input terminals.
pub mod status {
    pub const UNDERRANGE: u8 = 0x01;
    pub const OVERRANGE: u8 = 0x02;
    pub const ERROR: u8 = 0x40;
    /// Flips with every new value (the TxPDO toggle).
    pub const TOGGLE: u8 = 0x80;
}

fn spec(product_id: u32, name: &'static str, sms: Vec<SmSpec>, tx: Vec<PdoSpec>, rx: Vec<PdoSpec>) -> SiiSpec {
    SiiSpec {
        vendor_id: BECKHOFF,
        product_id,
        revision: 0x0010_0000,
        serial: 0,
        name,
        sync_managers: sms,
        tx_pdos: tx,
        rx_pdos: rx,
    }
}

/// The bus coupler: no process data.
pub fn ek1100() -> SiiSpec {
    spec(EK1100, "EK1100", vec![], vec![], vec![])
}

/// Four 16-bit ±10 V outputs, channel n at byte 2(n−1).
pub fn el4134() -> SiiSpec {
    let rx =
        (0..4u16).map(|ch| PdoSpec { index: 0x1600 + ch, sync_manager: 0, entries: vec![(0x7000 + 0x10 * ch, 1, 16)] });
    spec(EL4134, "EL4134", vec![SmSpec::outputs(DAC_OUTPUTS_AT, 8)], vec![], rx.collect())
}

/// Incremental encoder: outputs control (u8) + set-counter value (u16);
/// inputs status (u8), counter (u16 at byte 1), latch (u16).
pub fn el5101() -> SiiSpec {
    spec(
        EL5101,
        "EL5101",
        vec![SmSpec::outputs(ENCODER_OUTPUTS_AT, 3), SmSpec::inputs(ENCODER_INPUTS_AT, 5)],
        vec![PdoSpec {
            index: 0x1a00,
            sync_manager: 1,
            entries: vec![(0x6000, 1, 8), (0x6000, 0x11, 16), (0x6000, 0x12, 16)],
        }],
        vec![PdoSpec { index: 0x1600, sync_manager: 0, entries: vec![(0x7000, 1, 8), (0x7000, 0x11, 16)] }],
    )
}

/// Two 16-bit ±10 V inputs: per channel status (u8) + value (i16), channel
/// 1 at bytes 0–2, channel 2 at 3–5.
pub fn el3102() -> SiiSpec {
    let tx = (0..2u16).map(|ch| PdoSpec {
        index: 0x1a00 + ch,
        sync_manager: 0,
        entries: vec![(0x6000 + 0x10 * ch, 1, 8), (0x6000 + 0x10 * ch, 0x11, 16)],
    });
    spec(EL3102, "EL3102", vec![SmSpec::inputs(ADC_INPUTS_AT, 6)], tx.collect(), vec![])
}

/// ±10 V full scale of the 16-bit analogue terminals.
pub const FULL_SCALE_V: f64 = 10.0;
pub const FULL_SCALE_COUNTS: f64 = 32767.0;
