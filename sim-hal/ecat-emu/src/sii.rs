//! SII EEPROM images (ETG.2010 layout), written by hand for the emulated
//! terminals: the fixed header (identity at word 0x08, mailbox at 0x18, size
//! at 0x3E) followed by categories from word 0x40 — strings, general, FMMU
//! usage, SyncManagers, TxPDOs and RxPDOs, then the end marker.

/// One SyncManager as the SII describes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SmSpec {
    pub start: u16,
    pub length: u16,
    /// SM control byte (0x26: mailbox, master writes, PDI interrupt;
    /// 0x22: mailbox, master reads; 0x64: buffered, master writes,
    /// watchdog trigger; 0x20: buffered, master reads).
    pub control: u8,
    /// ETG.2010's SM type: 1 = mailbox out (master → terminal), 2 =
    /// mailbox in, 3 = process data the master writes, 4 = process data
    /// it reads.
    pub kind: u8,
}

impl SmSpec {
    /// The mailbox the master writes requests into.
    pub const fn mailbox_out(start: u16, length: u16) -> Self {
        SmSpec { start, length, control: 0x26, kind: 1 }
    }

    /// The mailbox the terminal writes replies into.
    pub const fn mailbox_in(start: u16, length: u16) -> Self {
        SmSpec { start, length, control: 0x22, kind: 2 }
    }

    /// Process data the master writes (outputs), watchdog-triggering.
    pub const fn outputs(start: u16, length: u16) -> Self {
        SmSpec { start, length, control: 0x64, kind: 3 }
    }

    /// Process data the master reads (inputs).
    pub const fn inputs(start: u16, length: u16) -> Self {
        SmSpec { start, length, control: 0x20, kind: 4 }
    }

    pub fn is_outputs(&self) -> bool {
        self.kind == 3
    }

    pub fn is_inputs(&self) -> bool {
        self.kind == 4
    }
}

/// One PDO: its index, the SyncManager it goes through, and its entries
/// `(index, sub-index, bits)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PdoSpec {
    pub index: u16,
    pub sync_manager: u8,
    pub entries: Vec<(u16, u8, u8)>,
}

impl PdoSpec {
    pub fn bits(&self) -> u32 {
        self.entries.iter().map(|e| u32::from(e.2)).sum()
    }
}

/// What a terminal's SII says about it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SiiSpec {
    pub vendor_id: u32,
    pub product_id: u32,
    pub revision: u32,
    pub serial: u32,
    pub name: &'static str,
    pub sync_managers: Vec<SmSpec>,
    /// PDOs the terminal sends (the master's inputs).
    pub tx_pdos: Vec<PdoSpec>,
    /// PDOs the terminal receives (the master's outputs).
    pub rx_pdos: Vec<PdoSpec>,
}

const CAT_STRINGS: u16 = 10;
const CAT_GENERAL: u16 = 30;
const CAT_FMMU: u16 = 40;
const CAT_SYNC_MANAGER: u16 = 41;
const CAT_TX_PDO: u16 = 50;
const CAT_RX_PDO: u16 = 51;
const CAT_END: u16 = 0xffff;

/// FMMU usage bytes of the FMMU category.
const FMMU_OUTPUTS: u8 = 1;
const FMMU_INPUTS: u8 = 2;
const FMMU_MAILBOX_STATE: u8 = 3;

impl SiiSpec {
    /// The EEPROM image, as bytes (little-endian words).
    pub fn image(&self) -> Vec<u8> {
        let mut words = vec![0u16; 0x40];
        // ESC configuration area: PDI control etc. stay 0; word 7 is the
        // CRC-8 of words 0..7 (ETG.2010).
        words[7] = u16::from(crc8(&to_bytes(&words[..7])));
        for (i, v) in [self.vendor_id, self.product_id, self.revision, self.serial].into_iter().enumerate() {
            words[0x08 + 2 * i] = v as u16;
            words[0x09 + 2 * i] = (v >> 16) as u16;
        }
        // The standard mailbox (words 0x18–0x1B: receive offset and size,
        // send offset and size; 0x1C: protocols, 0x0004 = CoE); none (all
        // 0) without mailbox SyncManagers: PDOs then come from the SII.
        let find = |kind| self.sync_managers.iter().find(|sm| sm.kind == kind);
        if let (Some(out), Some(inb)) = (find(1), find(2)) {
            words[0x18..0x1d].copy_from_slice(&[out.start, out.length, inb.start, inb.length, 0x0004]);
        }
        words[0x3e] = 15; // 16 kbit (2 KiB, as EL terminals have) − 1
        words[0x3f] = 1; // SII version
        let mut out = to_bytes(&words);
        category(&mut out, CAT_STRINGS, &strings(&[self.name]));
        category(&mut out, CAT_GENERAL, &general(find(1).is_some()));
        // FMMU 0 for the outputs, 1 for the inputs, 2 for the mailbox
        // status (what Beckhoff's SIIs list).
        let fmmus: Vec<u8> =
            if self.sync_managers.is_empty() { vec![] } else { vec![FMMU_OUTPUTS, FMMU_INPUTS, FMMU_MAILBOX_STATE] };
        if !fmmus.is_empty() {
            category(&mut out, CAT_FMMU, &fmmus);
        }
        if !self.sync_managers.is_empty() {
            let sms: Vec<u8> = self.sync_managers.iter().flat_map(sm_bytes).collect();
            category(&mut out, CAT_SYNC_MANAGER, &sms);
        }
        if !self.tx_pdos.is_empty() {
            category(&mut out, CAT_TX_PDO, &self.tx_pdos.iter().flat_map(pdo_bytes).collect::<Vec<_>>());
        }
        if !self.rx_pdos.is_empty() {
            category(&mut out, CAT_RX_PDO, &self.rx_pdos.iter().flat_map(pdo_bytes).collect::<Vec<_>>());
        }
        out.extend_from_slice(&CAT_END.to_le_bytes());
        out.extend_from_slice(&[0, 0]);
        // Read past the end returns erased EEPROM (0xff), as a real one does.
        out.resize(2048, 0xff);
        out
    }
}

fn to_bytes(words: &[u16]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

/// Appends a category header (type, length in words) and its data padded
/// to whole words.
fn category(out: &mut Vec<u8>, kind: u16, data: &[u8]) {
    let words = data.len().div_ceil(2);
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(&(words as u16).to_le_bytes());
    out.extend_from_slice(data);
    if data.len() % 2 == 1 {
        out.push(0);
    }
}

fn strings(list: &[&str]) -> Vec<u8> {
    let mut out = vec![list.len() as u8];
    for s in list {
        out.push(s.len() as u8);
        out.extend_from_slice(s.as_bytes());
    }
    out
}

/// The general category: order number and name = string 1; with a
/// mailbox, CoE details SDO + PDO assignment + PDO configuration (bits 0,
/// 2, 3; no SDO info, no complete access); ports 0 and 1 E-bus; 32 bytes.
fn general(coe: bool) -> Vec<u8> {
    let mut g = vec![0u8; 32];
    g[2] = 1; // order string index (what masters show as the device name)
    g[3] = 1; // name string index
    g[5] = if coe { 0x0d } else { 0 };
    g[14] = 0x22; // ports 0/1: E-bus
    g
}

fn sm_bytes(sm: &SmSpec) -> [u8; 8] {
    let [s0, s1] = sm.start.to_le_bytes();
    let [l0, l1] = sm.length.to_le_bytes();
    [s0, s1, l0, l1, sm.control, 0, 0x01, sm.kind]
}

fn pdo_bytes(p: &PdoSpec) -> Vec<u8> {
    let [i0, i1] = p.index.to_le_bytes();
    let mut out = vec![i0, i1, p.entries.len() as u8, p.sync_manager, 0, 0, 0, 0];
    for &(index, sub, bits) in &p.entries {
        let [e0, e1] = index.to_le_bytes();
        out.extend_from_slice(&[e0, e1, sub, 0, 0, bits, 0, 0]);
    }
    out
}

/// CRC-8 of the SII configuration area: polynomial 0x07, initial 0xff.
fn crc8(data: &[u8]) -> u8 {
    data.iter().fold(0xffu8, |mut crc, &b| {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x07 } else { crc << 1 };
        }
        crc
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_and_categories_are_where_etg2010_puts_them() {
        let spec = SiiSpec {
            vendor_id: 2,
            product_id: 0x1026_3052,
            revision: 0x0010_0000,
            serial: 7,
            name: "EL4134",
            sync_managers: vec![SmSpec::outputs(0x1100, 8)],
            tx_pdos: vec![],
            rx_pdos: vec![PdoSpec { index: 0x1600, sync_manager: 0, entries: vec![(0x7000, 1, 16)] }],
        };
        let img = spec.image();
        let word = |w: usize| u16::from_le_bytes([img[2 * w], img[2 * w + 1]]);
        assert_eq!((word(0x08), word(0x09)), (2, 0));
        assert_eq!((word(0x0a), word(0x0b)), (0x3052, 0x1026));
        assert_eq!(word(0x40), CAT_STRINGS);
        // Walk the categories to the end marker.
        let (mut at, mut kinds) = (0x40, vec![]);
        while word(at) != CAT_END {
            kinds.push(word(at));
            at += 2 + word(at + 1) as usize;
        }
        assert_eq!(kinds, [CAT_STRINGS, CAT_GENERAL, CAT_FMMU, CAT_SYNC_MANAGER, CAT_RX_PDO]);
    }

    #[test]
    fn the_crc_is_the_one_of_etg2010() {
        // ETG.2010's example: the CRC of 0x00 × 14 bytes… is checked by
        // ethercrab against real dumps; here, a known value of this polynomial.
        assert_eq!(crc8(b"123456789"), 0xfb);
    }
}
