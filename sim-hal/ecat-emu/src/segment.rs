//! A line of ESCs on one Ethernet segment, and what a frame does as it
//! passes them: each EtherCAT datagram is addressed by position (auto-
//! increment), by station address, to all (broadcast) or logically through
//! the FMMUs, and each terminal that acts on it counts up the working
//! counter (read 1, write 1, read-write 3; logical read-write: 1 + 2).

use crate::esc::{Esc, FMMU_COUNT};

/// EtherType of EtherCAT.
pub const ETHERTYPE: u16 = 0x88a4;
/// Ethernet header length (no VLAN tag).
const ETHERNET_HEADER: usize = 14;
/// Datagram header: command, index, address (4), length, IRQ.
const DATAGRAM_HEADER: usize = 10;
/// Nanoseconds a frame spends passing one terminal (processing + cable).
const HOP_NS: u64 = 150;
/// Longest datagram data an 11-bit length field allows.
const MAX_DATAGRAM: usize = 0x07ff;

mod cmd {
    pub const APRD: u8 = 1;
    pub const APWR: u8 = 2;
    pub const APRW: u8 = 3;
    pub const FPRD: u8 = 4;
    pub const FPWR: u8 = 5;
    pub const FPRW: u8 = 6;
    pub const BRD: u8 = 7;
    pub const BWR: u8 = 8;
    pub const BRW: u8 = 9;
    pub const LRD: u8 = 10;
    pub const LWR: u8 = 11;
    pub const LRW: u8 = 12;
    pub const ARMW: u8 = 13;
    pub const FRMW: u8 = 14;
}

/// What a frame contained, for the terminals' process side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Passed {
    /// A logical (process-data) datagram was processed.
    pub process_data: bool,
}

/// Why a frame was not processed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotEtherCat {
    TooShort,
    OtherEthertype(u16),
    BadHeader,
}

/// The terminals of a segment in wiring order.
#[derive(Debug, Clone)]
pub struct Segment {
    pub escs: Vec<Esc>,
}

impl Segment {
    pub fn new(mut escs: Vec<Esc>) -> Self {
        let n = escs.len();
        for (i, esc) in escs.iter_mut().enumerate() {
            esc.set_links(i + 1 < n);
        }
        Segment { escs }
    }

    /// Passes an Ethernet frame along the line at emulator time `now_ns`,
    /// in place, and marks it as returning: the first terminal sets the
    /// U/L bit of the source MAC (what ethercrab's receive side expects).
    pub fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> Result<Passed, NotEtherCat> {
        if frame.len() < ETHERNET_HEADER + 2 {
            return Err(NotEtherCat::TooShort);
        }
        let ethertype = u16::from_be_bytes([frame[12], frame[13]]);
        if ethertype != ETHERTYPE {
            return Err(NotEtherCat::OtherEthertype(ethertype));
        }
        let header = u16::from_le_bytes([frame[14], frame[15]]);
        let payload_len = usize::from(header & 0x07ff);
        if header >> 12 != 1 || ETHERNET_HEADER + 2 + payload_len > frame.len() {
            return Err(NotEtherCat::BadHeader);
        }
        let mut passed = Passed::default();
        let payload = &mut frame[ETHERNET_HEADER + 2..ETHERNET_HEADER + 2 + payload_len];
        let mut at = 0;
        while at + DATAGRAM_HEADER + 2 <= payload.len() {
            let len_field = u16::from_le_bytes([payload[at + 6], payload[at + 7]]);
            let len = usize::from(len_field & 0x07ff);
            let end = at + DATAGRAM_HEADER + len + 2;
            if end > payload.len() {
                return Err(NotEtherCat::BadHeader);
            }
            passed.process_data |= self.datagram(&mut payload[at..end], now_ns);
            if len_field & 0x8000 == 0 {
                break;
            }
            at = end;
        }
        if !self.escs.is_empty() && !self.escs[0].silent {
            frame[6] |= 0x02;
        }
        Ok(passed)
    }

    /// One datagram through every terminal; returns whether it was logical.
    fn datagram(&mut self, d: &mut [u8], now_ns: u64) -> bool {
        let command = d[0];
        let len = d.len() - DATAGRAM_HEADER - 2;
        let mut adp = u16::from_le_bytes([d[2], d[3]]);
        let ado = usize::from(u16::from_le_bytes([d[4], d[5]]));
        let logical = u32::from_le_bytes([d[2], d[3], d[4], d[5]]);
        let mut wkc = u16::from_le_bytes([d[DATAGRAM_HEADER + len], d[DATAGRAM_HEADER + len + 1]]);
        let n = self.escs.len();
        let data = &mut d[DATAGRAM_HEADER..DATAGRAM_HEADER + len];
        for (i, esc) in self.escs.iter_mut().enumerate() {
            // A frame reaches terminal i on port 0 after i hops.
            let here_ns = now_ns + i as u64 * HOP_NS;
            // A silent terminal cuts off the line from here on.
            if esc.silent {
                break;
            }
            let me = esc.station_address();
            let (addressed, by_position) = match command {
                cmd::APRD | cmd::APWR | cmd::APRW | cmd::ARMW => (adp == 0, true),
                cmd::FPRD | cmd::FPWR | cmd::FPRW | cmd::FRMW => (adp == me, false),
                cmd::BRD | cmd::BWR | cmd::BRW => (true, true),
                _ => (false, false),
            };
            wkc = wkc.wrapping_add(match command {
                cmd::APRD | cmd::FPRD if addressed => u16::from(esc.read(ado, data, here_ns, false)),
                cmd::BRD => u16::from(esc.read(ado, data, here_ns, true)),
                cmd::APWR | cmd::FPWR | cmd::BWR if addressed => {
                    let ok = esc.write(ado, data, here_ns);
                    if ok && ado <= 0x0900 && ado + len > 0x0900 {
                        // A write to 0x0900 latches the port receive times:
                        // out on port 0, back on the downstream port after
                        // the rest of the line.
                        let back = (i + 1 < n).then(|| here_ns + 2 * (n - 1 - i) as u64 * HOP_NS);
                        esc.latch_receive_times(here_ns, back);
                    }
                    u16::from(ok)
                }
                cmd::APRW | cmd::FPRW | cmd::BRW if addressed => {
                    // Read the old contents into the frame, write what the
                    // frame carried (a stack copy: no allocation per frame).
                    let mut carried = [0u8; MAX_DATAGRAM];
                    carried[..len].copy_from_slice(data);
                    let r = esc.read(ado, data, here_ns, command == cmd::BRW);
                    let w = esc.write(ado, &carried[..len], here_ns);
                    u16::from(r) + 2 * u16::from(w)
                }
                cmd::ARMW | cmd::FRMW if addressed => u16::from(esc.read(ado, data, here_ns, false)),
                cmd::ARMW | cmd::FRMW => u16::from(esc.write(ado, data, here_ns)),
                cmd::LRD | cmd::LWR | cmd::LRW => logical_access(esc, command, logical, data, here_ns),
                _ => 0,
            });
            if by_position {
                adp = adp.wrapping_add(1);
            }
        }
        if matches!(command, cmd::APRD | cmd::APWR | cmd::APRW | cmd::ARMW | cmd::BRD | cmd::BWR | cmd::BRW) {
            d[2..4].copy_from_slice(&adp.to_le_bytes());
        }
        d[DATAGRAM_HEADER + len..].copy_from_slice(&wkc.to_le_bytes());
        matches!(command, cmd::LRD | cmd::LWR | cmd::LRW)
    }

    /// Runs every terminal's watchdog, SYNC0 and firmware up to `now_ns`.
    pub fn run_firmware(&mut self, now_ns: u64) {
        self.escs.iter_mut().for_each(|e| e.run_firmware(now_ns));
    }
}

/// A logical datagram through one terminal's FMMUs.
fn logical_access(esc: &mut Esc, command: u8, address: u32, data: &mut [u8], now_ns: u64) -> u16 {
    let (mut read, mut wrote) = (false, false);
    for i in 0..FMMU_COUNT {
        let Some(f) = esc.fmmu(i) else { continue };
        let lo = u64::from(f.logical_start).max(u64::from(address));
        let hi = (u64::from(f.logical_start) + u64::from(f.length)).min(u64::from(address) + data.len() as u64);
        if lo >= hi {
            continue;
        }
        let frame_at = (lo - u64::from(address)) as usize;
        let phys = usize::from(f.physical_start) + (lo - u64::from(f.logical_start)) as usize;
        let n = (hi - lo) as usize;
        let window = &mut data[frame_at..frame_at + n];
        if f.read && command != cmd::LWR && esc.read(phys, window, now_ns, false) {
            esc.process_data_read(phys, n);
            read = true;
        }
        if f.write && command != cmd::LRD && esc.write(phys, window, now_ns) {
            esc.process_data_written(phys, n, now_ns);
            wrote = true;
        }
    }
    match command {
        cmd::LRW => u16::from(read) + 2 * u16::from(wrote),
        _ => u16::from(read || wrote),
    }
}
