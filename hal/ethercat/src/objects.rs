//! Process data by object, not by byte: a terminal's PDO assignment
//! (0x1C12 RxPDOs, 0x1C13 TxPDOs) and each assigned PDO's mapping read
//! over CoE in PRE-OP, the entries laid out bit by bit as the SyncManager
//! carries them (ETG.1000.6 §5.6.7.4), and a named entry found in it — as
//! IgH's `ecrt_slave_config_reg_pdo_entry` finds one. And the start-up
//! list (TwinCAT's name for it): settings written in PRE-OP and read back,
//! a terminal refused, naming the object and both values, when the read
//! differs.

use std::fmt::Write as _;
use std::ops::Deref;
use std::time::Duration;

use ethercrab::{SubDevice, SubDeviceRef};

use crate::link::Link;

pub const RX_ASSIGN: u16 = 0x1c12;
pub const TX_ASSIGN: u16 = 0x1c13;

/// An object entry, `index:sub`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Object(pub u16, pub u8);

impl std::fmt::Display for Object {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#06x}:{:02x}", self.0, self.1)
    }
}

/// A mapped entry where the process image carries it: bit `bit` of the
/// terminal's inputs or outputs, `bits` wide.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placed {
    pub object: Object,
    pub bit: usize,
    pub bits: u8,
}

/// One assigned PDO and its entries (gaps are index 0).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pdo {
    pub index: u16,
    pub entries: Vec<(Object, u8)>,
}

impl std::fmt::Display for Pdo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#06x}:", self.index)?;
        for (i, (o, bits)) in self.entries.iter().enumerate() {
            let sep = if i == 0 { " " } else { ", " };
            if o.0 == 0 { write!(f, "{sep}gap {bits} bit")? } else { write!(f, "{sep}{o} {bits} bit")? }
        }
        Ok(())
    }
}

/// A visible string read over CoE (0x1008 name, 0x100A firmware version),
/// up to 32 bytes: what ethercrab's `sdo_read` can carry without a heap.
#[derive(Debug, Clone, Copy)]
struct Text {
    bytes: [u8; 32],
    len: usize,
}

impl ethercrab::EtherCrabWireRead for Text {
    fn unpack_from_slice(buf: &[u8]) -> Result<Self, ethercrab_wire::WireError> {
        let mut bytes = [0u8; 32];
        let len = buf.len().min(32);
        bytes[..len].copy_from_slice(&buf[..len]);
        Ok(Text { bytes, len })
    }
}

impl ethercrab::EtherCrabWireSized for Text {
    const PACKED_LEN: usize = 32;
    type Buffer = [u8; 32];
    fn buffer() -> [u8; 32] {
        [0; 32]
    }
}

/// One CoE step of a start-up list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    /// The PDOs an assignment object lists: sub-index 0 cleared, the
    /// entries, then the count (CiA 301's order).
    Assign(u16, Vec<u16>),
    /// A setting of 1, 2 or 4 bytes and what it is for.
    Set(Object, u32, u8, &'static str),
}

/// What a CoE exchange needs: the link and a timeout per transfer.
pub(crate) struct Coe<'l> {
    pub(crate) link: &'l mut Link,
    pub(crate) timeout: Duration,
}

impl Coe<'_> {
    fn read<S: Deref<Target = SubDevice>, T>(&mut self, sd: &SubDeviceRef<'_, S>, o: Object) -> Result<T, String>
    where
        T: ethercrab::EtherCrabWireReadSized,
    {
        match self.link.run(sd.sdo_read::<T>(o.0, o.1), self.timeout) {
            Ok(Ok(v)) => Ok(v),
            Ok(Err(e)) => Err(format!("reading {o} over CoE: {e}")),
            Err(_) => Err(format!("reading {o} over CoE: no reply")),
        }
    }

    fn write<S: Deref<Target = SubDevice>>(
        &mut self,
        sd: &SubDeviceRef<'_, S>,
        o: Object,
        v: u32,
        bytes: u8,
    ) -> Result<(), String> {
        let future_result = match bytes {
            1 => self.link.run(sd.sdo_write(o.0, o.1, v as u8), self.timeout),
            2 => self.link.run(sd.sdo_write(o.0, o.1, v as u16), self.timeout),
            _ => self.link.run(sd.sdo_write(o.0, o.1, v), self.timeout),
        };
        match future_result {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(format!("writing {o} = {v:#x} over CoE was refused: {e}")),
            Err(_) => Err(format!("writing {o} = {v:#x} over CoE: no reply")),
        }
    }

    /// A number of `bytes` bytes.
    pub(crate) fn number<S: Deref<Target = SubDevice>>(
        &mut self,
        sd: &SubDeviceRef<'_, S>,
        o: Object,
        bytes: u8,
    ) -> Result<u32, String> {
        Ok(match bytes {
            1 => u32::from(self.read::<S, u8>(sd, o)?),
            2 => u32::from(self.read::<S, u16>(sd, o)?),
            _ => self.read::<S, u32>(sd, o)?,
        })
    }

    /// A visible string (trailing NULs dropped).
    pub(crate) fn text<S: Deref<Target = SubDevice>>(
        &mut self,
        sd: &SubDeviceRef<'_, S>,
        o: Object,
    ) -> Result<String, String> {
        let t: Text = self.read(sd, o)?;
        Ok(String::from_utf8_lossy(&t.bytes[..t.len]).trim_end_matches('\0').to_string())
    }

    /// The PDOs assignment object `assign` lists and their mappings.
    pub(crate) fn assignment<S: Deref<Target = SubDevice>>(
        &mut self,
        sd: &SubDeviceRef<'_, S>,
        assign: u16,
    ) -> Result<Vec<Pdo>, String> {
        let n: u8 = self.read(sd, Object(assign, 0))?;
        let mut pdos = vec![];
        for s in 1..=n {
            let index: u16 = self.read(sd, Object(assign, s))?;
            let m: u8 = self.read(sd, Object(index, 0))?;
            let mut entries = vec![];
            for e in 1..=m {
                let v: u32 = self.read(sd, Object(index, e))?;
                entries.push((Object((v >> 16) as u16, (v >> 8) as u8), v as u8));
            }
            pdos.push(Pdo { index, entries });
        }
        Ok(pdos)
    }

    /// Runs a start-up list: each step written, then read back. `Err`
    /// names the object, what was written and what reads.
    pub(crate) fn start_up<S: Deref<Target = SubDevice>>(
        &mut self,
        sd: &SubDeviceRef<'_, S>,
        steps: &[Step],
    ) -> Result<(), String> {
        for step in steps {
            match step {
                Step::Assign(index, pdos) => {
                    self.write(sd, Object(*index, 0), 0, 1)?;
                    for (i, &p) in pdos.iter().enumerate() {
                        self.write(sd, Object(*index, i as u8 + 1), u32::from(p), 2)?;
                    }
                    self.write(sd, Object(*index, 0), pdos.len() as u32, 1)?;
                    let read: Vec<u16> = self.assignment(sd, *index)?.iter().map(|p| p.index).collect();
                    if read != *pdos {
                        return Err(format!(
                            "the PDO assignment {index:#06x} reads {read:#06x?} after {pdos:#06x?} was written"
                        ));
                    }
                }
                Step::Set(o, v, bytes, what) => {
                    if let Err(e) = self.write(sd, *o, *v, *bytes) {
                        let now = self.number(sd, *o, *bytes).map_or(String::new(), |r| format!("; it reads {r:#x}"));
                        return Err(format!("{e} ({what}){now}"));
                    }
                    let read = self.number(sd, *o, *bytes)?;
                    if read != *v {
                        return Err(format!("{o} ({what}) reads {read:#x} after {v:#x} was written"));
                    }
                }
            }
        }
        Ok(())
    }
}

/// The assigned PDOs' entries laid out one after another, bit by bit.
pub fn place(pdos: &[Pdo]) -> Vec<Placed> {
    let mut bit = 0;
    let mut out = vec![];
    for (object, bits) in pdos.iter().flat_map(|p| &p.entries) {
        if object.0 != 0 {
            out.push(Placed { object: *object, bit, bits: *bits });
        }
        bit += usize::from(*bits);
    }
    out
}

/// The first of `candidates` that `placed` maps (firmware editions name
/// some bits differently: the TxPDO toggle is 0x6010:10 in one EL5101 and
/// 0x1803:09 in another).
pub fn find(placed: &[Placed], candidates: &[Object]) -> Option<Placed> {
    candidates.iter().find_map(|c| placed.iter().copied().find(|p| p.object == *c))
}

/// `pdos` as one line each, for messages.
pub fn listing(pdos: &[Pdo]) -> String {
    let mut out = String::new();
    for p in pdos {
        let _ = write!(out, "{}{p}", if out.is_empty() { "" } else { "; " });
    }
    if out.is_empty() { "nothing assigned".into() } else { out }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_are_placed_after_gaps_and_candidates_are_tried_in_order() {
        let pdos = [
            Pdo { index: 0x1a00, entries: vec![(Object(0x6000, 1), 1), (Object(0, 0), 14), (Object(0x1800, 9), 1)] },
            Pdo { index: 0x1a02, entries: vec![(Object(0x6010, 0x11), 16)] },
        ];
        let placed = place(&pdos);
        assert_eq!(placed[1], Placed { object: Object(0x1800, 9), bit: 15, bits: 1 });
        assert_eq!(placed[2].bit, 16);
        assert_eq!(find(&placed, &[Object(0x6010, 0x10), Object(0x1800, 9)]).map(|p| p.bit), Some(15));
        assert_eq!(find(&placed, &[Object(0x6010, 0x10)]), None);
        assert_eq!(listing(&pdos[1..]), "0x1a02: 0x6010:11 16 bit");
    }
}
