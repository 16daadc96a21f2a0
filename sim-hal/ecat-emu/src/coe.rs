//! A terminal's CoE object dictionary (ETG.1000.6 §5.6, CiA 301's object
//! model): objects by index and sub-index with their access rights, the
//! PDO assignment (0x1C12 RxPDOs, 0x1C13 TxPDOs) and mapping objects
//! (0x16xx, 0x1Axx) the process image is built from, and the rules a
//! download must follow — what SDO aborts a real terminal answers with.
//! The terminals' contents are `terminals.rs`'s; the wire protocol that
//! carries uploads and downloads is `mailbox.rs`'s.

/// SDO abort codes (ETG.1000.6 table 41, CiA 301 §7.2.4.3.17).
pub mod abort {
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    pub const READ_ONLY: u32 = 0x0601_0002;
    /// "Subindex cannot be written, SI0 must be 0 for write access."
    pub const SI0_NOT_ZERO: u32 = 0x0601_0003;
    pub const NO_OBJECT: u32 = 0x0602_0000;
    pub const LENGTH_MISMATCH: u32 = 0x0607_0010;
    pub const NO_SUBINDEX: u32 = 0x0609_0011;
    pub const VALUE_RANGE: u32 = 0x0609_0030;
    pub const COMMAND_UNKNOWN: u32 = 0x0504_0001;
    /// "Data cannot be transferred … because of the present device state."
    pub const DEVICE_STATE: u32 = 0x0800_0022;
}

/// Who may write a sub-index (the ESI's `<Access>`: `ro`, `rw`, and `rw`
/// restricted to PRE-OP by `<WriteRestrictions>PreOp</WriteRestrictions>`,
/// which Beckhoff's ESI files give the PDO assignment and mapping).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    ReadOnly,
    ReadWrite,
    PreOpOnly,
}

/// One sub-index: its value as little-endian bytes (its length is its
/// data type's) and its access.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub index: u16,
    pub sub: u8,
    pub value: Vec<u8>,
    pub access: Access,
}

/// A mapped entry of a PDO: object, sub-index, bits (the 32-bit mapping
/// value `index << 16 | sub << 8 | bits`; index 0 is a gap).
pub type Mapped = (u16, u8, u8);

/// An entry placed in a SyncManager's process image: where its bits lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placed {
    pub index: u16,
    pub sub: u8,
    pub bit: usize,
    pub bits: u8,
}

/// The dictionary.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Dictionary {
    entries: Vec<Entry>,
}

pub const RX_ASSIGN: u16 = 0x1c12;
pub const TX_ASSIGN: u16 = 0x1c13;

impl Dictionary {
    /// Adds (or replaces) a sub-index.
    pub fn set(&mut self, index: u16, sub: u8, value: &[u8], access: Access) {
        let entry = Entry { index, sub, value: value.to_vec(), access };
        match self.entries.iter_mut().find(|e| e.index == index && e.sub == sub) {
            Some(e) => *e = entry,
            None => self.entries.push(entry),
        }
    }

    /// An array or record: sub-index 0 holds the count, 1… the values.
    pub fn set_list(&mut self, index: u16, values: &[Vec<u8>], access: Access) {
        self.set(index, 0, &[values.len() as u8], access);
        for (i, v) in values.iter().enumerate() {
            self.set(index, i as u8 + 1, v, access);
        }
    }

    /// A PDO mapping object.
    pub fn set_pdo(&mut self, pdo: u16, entries: &[Mapped], access: Access) {
        let values: Vec<Vec<u8>> = entries
            .iter()
            .map(|&(i, s, b)| (u32::from(i) << 16 | u32::from(s) << 8 | u32::from(b)).to_le_bytes().to_vec())
            .collect();
        self.set_list(pdo, &values, access);
    }

    /// The PDO mapping objects it holds (0x1600–0x17FF, 0x1A00–0x1BFF).
    pub fn pdo_objects(&self) -> Vec<u16> {
        let mut pdos: Vec<u16> = self
            .entries
            .iter()
            .map(|e| e.index)
            .filter(|i| (0x1600..0x1800).contains(i) || (0x1a00..0x1c00).contains(i))
            .collect();
        pdos.dedup();
        pdos
    }

    /// Removes an object, every sub-index.
    pub fn remove(&mut self, index: u16) {
        self.entries.retain(|e| e.index != index);
    }

    pub fn get(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.entries.iter().find(|e| e.index == index && e.sub == sub)
    }

    /// A value read as an unsigned number (up to 8 bytes).
    pub fn number(&self, index: u16, sub: u8) -> Option<u64> {
        let e = self.get(index, sub)?;
        let mut b = [0u8; 8];
        b[..e.value.len().min(8)].copy_from_slice(&e.value[..e.value.len().min(8)]);
        Some(u64::from_le_bytes(b))
    }

    /// SDO upload.
    pub fn upload(&self, index: u16, sub: u8) -> Result<&[u8], u32> {
        match self.get(index, sub) {
            Some(e) => Ok(&e.value),
            None if self.entries.iter().any(|e| e.index == index) => Err(abort::NO_SUBINDEX),
            None => Err(abort::NO_OBJECT),
        }
    }

    /// SDO download in AL state `pre_op` (true: PRE-OP) or later, with
    /// CiA 301's rules for assignment and mapping objects: sub-index 0
    /// must be 0 while entries change, an assigned PDO must exist, a
    /// mapped object must exist with that many bits.
    pub fn download(&mut self, index: u16, sub: u8, data: &[u8], pre_op: bool) -> Result<(), u32> {
        let e = self.get(index, sub).ok_or(if self.entries.iter().any(|e| e.index == index) {
            abort::NO_SUBINDEX
        } else {
            abort::NO_OBJECT
        })?;
        match e.access {
            Access::ReadOnly => return Err(abort::READ_ONLY),
            Access::PreOpOnly if !pre_op => return Err(abort::DEVICE_STATE),
            _ => {}
        }
        if data.len() != e.value.len() {
            return Err(abort::LENGTH_MISMATCH);
        }
        let list = is_assignment(index) || is_mapping(index);
        if list && sub > 0 && self.number(index, 0) != Some(0) {
            return Err(abort::SI0_NOT_ZERO);
        }
        if list && sub == 0 {
            let n = data[0];
            let present = (1..=n).all(|s| self.get(index, s).is_some());
            if !present {
                return Err(abort::VALUE_RANGE);
            }
        }
        if is_assignment(index) && sub > 0 {
            let pdo = u16::from_le_bytes([data[0], data[1]]);
            if !is_mapping(pdo) || self.get(pdo, 0).is_none() {
                return Err(abort::VALUE_RANGE);
            }
        }
        if let Some(e) = self.entries.iter_mut().find(|e| e.index == index && e.sub == sub) {
            e.value.copy_from_slice(data);
        }
        Ok(())
    }

    /// The PDOs an assignment object lists now.
    pub fn assigned(&self, assign: u16) -> Vec<u16> {
        let n = self.number(assign, 0).unwrap_or(0) as u8;
        (1..=n).filter_map(|s| self.number(assign, s)).map(|v| v as u16).collect()
    }

    /// What a PDO maps.
    pub fn mapping(&self, pdo: u16) -> Vec<Mapped> {
        let n = self.number(pdo, 0).unwrap_or(0) as u8;
        (1..=n).filter_map(|s| self.number(pdo, s)).map(|v| ((v >> 16) as u16, (v >> 8) as u8, v as u8)).collect()
    }

    /// The process image of an assignment: its PDOs' entries one after
    /// another, bit by bit (gaps included, as the SyncManager carries
    /// them), and its length in bytes.
    pub fn image(&self, assign: u16) -> (Vec<Placed>, usize) {
        let mut bit = 0;
        let mut placed = vec![];
        for pdo in self.assigned(assign) {
            for (index, sub, bits) in self.mapping(pdo) {
                if index != 0 {
                    placed.push(Placed { index, sub, bit, bits });
                }
                bit += usize::from(bits);
            }
        }
        (placed, bit.div_ceil(8))
    }
}

fn is_assignment(index: u16) -> bool {
    index == RX_ASSIGN || index == TX_ASSIGN
}

fn is_mapping(index: u16) -> bool {
    (0x1600..0x1800).contains(&index) || (0x1a00..0x1c00).contains(&index)
}

/// Writes `bits` bits of `value` at bit `at` of `image` (little-endian
/// bit order, as EtherCAT's process data).
pub fn put_bits(image: &mut [u8], at: usize, bits: u8, value: u64) {
    for i in 0..usize::from(bits) {
        let (byte, bit) = ((at + i) / 8, (at + i) % 8);
        if let Some(b) = image.get_mut(byte) {
            *b = (*b & !(1 << bit)) | ((((value >> i) & 1) as u8) << bit);
        }
    }
}

/// Reads `bits` bits at bit `at` of `image`.
pub fn get_bits(image: &[u8], at: usize, bits: u8) -> u64 {
    (0..usize::from(bits)).fold(0, |v, i| {
        let (byte, bit) = ((at + i) / 8, (at + i) % 8);
        v | (u64::from(image.get(byte).map_or(0, |b| (b >> bit) & 1)) << i)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dict() -> Dictionary {
        let mut d = Dictionary::default();
        d.set_pdo(0x1a00, &[(0x6000, 1, 8), (0x6000, 2, 16)], Access::ReadOnly);
        d.set_pdo(0x1a03, &[(0x6010, 1, 1), (0, 0, 15), (0x6010, 0x11, 16)], Access::ReadOnly);
        d.set_list(TX_ASSIGN, &[0x1a03u16.to_le_bytes().to_vec()], Access::PreOpOnly);
        d.set(0x6010, 0x11, &[0, 0], Access::ReadOnly);
        d
    }

    #[test]
    fn an_assignment_changes_only_in_pre_op_and_with_sub_index_0_cleared_first() {
        let mut d = dict();
        assert_eq!(d.download(TX_ASSIGN, 1, &0x1a00u16.to_le_bytes(), true), Err(abort::SI0_NOT_ZERO));
        assert_eq!(d.download(TX_ASSIGN, 0, &[0], false), Err(abort::DEVICE_STATE));
        assert_eq!(d.download(TX_ASSIGN, 0, &[0], true), Ok(()));
        assert_eq!(d.download(TX_ASSIGN, 1, &0x1a04u16.to_le_bytes(), true), Err(abort::VALUE_RANGE));
        assert_eq!(d.download(TX_ASSIGN, 1, &0x1a00u16.to_le_bytes(), true), Ok(()));
        assert_eq!(d.download(TX_ASSIGN, 0, &[2], true), Err(abort::VALUE_RANGE), "there is no sub-index 2");
        assert_eq!(d.download(TX_ASSIGN, 0, &[1], true), Ok(()));
        assert_eq!(d.assigned(TX_ASSIGN), [0x1a00]);
        assert_eq!(d.image(TX_ASSIGN).1, 3);
        assert_eq!(d.download(0x1a00, 0, &[0], true), Err(abort::READ_ONLY));
        assert_eq!(d.download(0x7777, 0, &[0], true), Err(abort::NO_OBJECT));
        assert_eq!(d.upload(0x1a00, 9), Err(abort::NO_SUBINDEX));
    }

    #[test]
    fn the_image_places_entries_after_the_gaps() {
        let (placed, bytes) = dict().image(TX_ASSIGN);
        assert_eq!(bytes, 4);
        assert_eq!(placed[1], Placed { index: 0x6010, sub: 0x11, bit: 16, bits: 16 });
        let mut img = [0u8; 4];
        put_bits(&mut img, 16, 16, 0xbeef);
        put_bits(&mut img, 15, 1, 1);
        assert_eq!(img, [0, 0x80, 0xef, 0xbe]);
        assert_eq!(get_bits(&img, 16, 16), 0xbeef);
    }
}
