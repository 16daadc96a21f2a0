//! The PDOs a subdevice's SII EEPROM lists (categories 50 TxPDO and 51
//! RxPDO, ETG.2010), for `piezod probe`. A CoE terminal's PDO assignment
//! may differ from these defaults; the process-data sizes probe prints are
//! what the bring-up actually mapped.

/// First word of the SII categories.
const FIRST_CATEGORY_WORD: usize = 0x40;
const TX_PDO: u16 = 50;
const RX_PDO: u16 = 51;
const END: u16 = 0xffff;

/// One PDO: `TxPDO 0x1a00 (SM1): 0x6000:01 8 bit, …`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SiiPdo {
    /// Sent by the subdevice (the master's inputs).
    pub tx: bool,
    pub index: u16,
    pub sync_manager: u8,
    /// (index, sub-index, bits)
    pub entries: Vec<(u16, u8, u8)>,
}

impl std::fmt::Display for SiiPdo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {:#06x} (SM{}):", if self.tx { "TxPDO" } else { "RxPDO" }, self.index, self.sync_manager)?;
        for (i, (index, sub, bits)) in self.entries.iter().enumerate() {
            write!(f, "{} {index:#06x}:{sub:02x} {bits} bit", if i == 0 { "" } else { "," })?;
        }
        Ok(())
    }
}

fn word(sii: &[u8], w: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*sii.get(2 * w)?, *sii.get(2 * w + 1)?]))
}

/// The PDOs of an SII image; a truncated or odd image yields what it holds.
pub fn pdos(sii: &[u8]) -> Vec<SiiPdo> {
    let mut out = vec![];
    let mut at = FIRST_CATEGORY_WORD;
    while let (Some(kind), Some(words)) = (word(sii, at), word(sii, at + 1)) {
        if kind == END {
            break;
        }
        let data = sii.get(2 * (at + 2)..2 * (at + 2 + usize::from(words))).unwrap_or(&[]);
        if kind == TX_PDO || kind == RX_PDO {
            let mut p = 0;
            while let Some(h) = data.get(p..p + 8) {
                let entries = usize::from(h[2]);
                let list = (0..entries)
                    .filter_map(|e| data.get(p + 8 + 8 * e..p + 16 + 8 * e))
                    .map(|e| (u16::from_le_bytes([e[0], e[1]]), e[2], e[5]))
                    .collect::<Vec<_>>();
                out.push(SiiPdo {
                    tx: kind == TX_PDO,
                    index: u16::from_le_bytes([h[0], h[1]]),
                    sync_manager: h[3],
                    entries: list,
                });
                p += 8 + 8 * entries;
            }
        }
        at += 2 + usize::from(words);
    }
    out
}
