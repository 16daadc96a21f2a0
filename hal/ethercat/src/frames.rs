//! Which received frames reach ethercrab. A dedicated EtherCAT NIC still
//! carries frames that are not replies to ours: another master's, a switch's,
//! VLAN-tagged or truncated 0x88A4 frames, duplicates, replies to frames
//! already given up as late. ethercrab logs an ERROR line for several of those
//! (a header it cannot parse, a frame index in no waiting slot) — from the
//! thread that receives, which is the RT thread — so they are sorted out here,
//! silently and counted: a frame goes on only when it is a well-formed,
//! returning EtherCAT frame ([`datagrams`]; the first subdevice sets the U/L
//! bit of the source MAC, SOEM issue 585) whose first datagram index is one
//! of the frames this link has in flight.

/// EtherType of EtherCAT (ETG.1000.4).
const ETHERTYPE: u16 = 0x88a4;
/// Ethernet header without a VLAN tag.
const ETHERNET_HEADER: usize = 14;
/// EtherCAT frame header (length and type).
const FRAME_HEADER: usize = 2;
/// Datagram header (command, index, address, length, IRQ) and its working
/// counter.
const DATAGRAM_HEADER: usize = 10;
const WKC: usize = 2;
/// Most frames in flight at once (ethercrab's PDU storage slots in
/// `bringup.rs`).
const SLOTS: usize = 16;

/// One datagram of a frame: its command, index, address (ADP and ADO, as
/// sent) and where its data lies in the frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Datagram {
    pub(crate) command: u8,
    pub(crate) index: u8,
    pub(crate) address: [u8; 4],
    pub(crate) data: core::ops::Range<usize>,
}

/// The datagrams of a well-formed EtherCAT frame (ETG.1000.4 §5: EtherType
/// 0x88A4, a type-1 frame header whose length fits, datagrams that chain
/// within it), `None` for anything else. No allocation: the chain is walked
/// once to check it, then again as it is iterated.
pub(crate) fn datagrams(frame: &[u8]) -> Option<Datagrams<'_>> {
    let header = frame.get(ETHERNET_HEADER..ETHERNET_HEADER + FRAME_HEADER)?;
    if u16::from_be_bytes([*frame.get(12)?, *frame.get(13)?]) != ETHERTYPE {
        return None;
    }
    let header = u16::from_le_bytes([header[0], header[1]]);
    let start = ETHERNET_HEADER + FRAME_HEADER;
    let end = start + usize::from(header & 0x07ff);
    if header >> 12 != 1 || end > frame.len() {
        return None;
    }
    let all = Datagrams { frame: &frame[..end], at: Some(start), broken: false };
    let mut check = all.clone();
    while check.next().is_some() {}
    (!check.broken).then_some(all)
}

/// The datagrams [`datagrams`] found, in order.
#[derive(Debug, Clone)]
pub(crate) struct Datagrams<'a> {
    frame: &'a [u8],
    at: Option<usize>,
    /// A datagram overran the frame.
    broken: bool,
}

impl Iterator for Datagrams<'_> {
    type Item = Datagram;

    fn next(&mut self) -> Option<Datagram> {
        let at = self.at.take()?;
        let Some(d) = self.frame.get(at..at + DATAGRAM_HEADER) else {
            self.broken = true;
            return None;
        };
        let len_field = u16::from_le_bytes([d[6], d[7]]);
        let data = at + DATAGRAM_HEADER..at + DATAGRAM_HEADER + usize::from(len_field & 0x07ff);
        if data.end + WKC > self.frame.len() {
            self.broken = true;
            return None;
        }
        if len_field & 0x8000 != 0 {
            self.at = Some(data.end + WKC);
        }
        Some(Datagram { command: d[0], index: d[1], address: [d[2], d[3], d[4], d[5]], data })
    }
}

/// The first datagram's index of a well-formed returning EtherCAT frame
/// (the first subdevice sets the U/L bit of the source MAC, SOEM issue
/// 585), `None` for anything else.
pub(crate) fn returning_index(frame: &[u8]) -> Option<u8> {
    if frame.get(6)? & 0x02 == 0 {
        return None;
    }
    datagrams(frame)?.next().map(|d| d.index)
}

/// The first datagram index of a frame being sent.
pub(crate) fn sent_index(frame: &[u8]) -> Option<u8> {
    frame.get(ETHERNET_HEADER + FRAME_HEADER + 1).copied()
}

/// The frames this link sent and awaits, by first datagram index (fixed
/// size: no allocation per frame).
#[derive(Debug, Default)]
pub(crate) struct InFlight {
    slots: [Option<u8>; SLOTS],
    /// Frames received and not handed on.
    pub(crate) foreign: u64,
}

impl InFlight {
    pub(crate) fn sent(&mut self, frame: &[u8]) {
        let Some(index) = sent_index(frame) else { return };
        if let Some(slot) = self.slots.iter_mut().find(|s| s.is_none() || **s == Some(index)) {
            *slot = Some(index);
        }
    }

    /// Whether `frame` answers a frame in flight; if so it is no longer
    /// awaited. Anything else is counted as foreign.
    pub(crate) fn answers(&mut self, frame: &[u8]) -> bool {
        let slot = returning_index(frame).and_then(|i| self.slots.iter_mut().find(|s| **s == Some(i)));
        match slot {
            Some(s) => {
                *s = None;
                true
            }
            None => {
                self.foreign += 1;
                false
            }
        }
    }

    /// Nothing is awaited any more (the exchange ended, answered or not): a
    /// late reply is foreign.
    pub(crate) fn forget(&mut self) {
        self.slots = [None; SLOTS];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A returning frame with one datagram of `data` bytes and index `index`.
    fn frame(index: u8, data: usize) -> Vec<u8> {
        let mut f = vec![0u8; ETHERNET_HEADER + FRAME_HEADER + DATAGRAM_HEADER + data + WKC];
        f[6] = 0x12;
        f[12..14].copy_from_slice(&ETHERTYPE.to_be_bytes());
        let len = (DATAGRAM_HEADER + data + WKC) as u16 | 0x1000;
        f[14..16].copy_from_slice(&len.to_le_bytes());
        f[17] = index;
        f[22..24].copy_from_slice(&(data as u16).to_le_bytes());
        f
    }

    #[test]
    fn only_well_formed_returning_replies_to_frames_in_flight_pass() {
        let mut flight = InFlight::default();
        let ours = frame(7, 4);
        let mut outgoing = ours.clone();
        outgoing[6] = 0x10;
        flight.sent(&outgoing);
        // Our own frame seen again (no U/L bit), another index, a truncated
        // one, a VLAN tag, a datagram longer than the frame, a bad type.
        let mut vlan = ours.clone();
        vlan[12..14].copy_from_slice(&0x8100u16.to_be_bytes());
        let mut long = ours.clone();
        long[22] = 0x40;
        let mut typed = ours.clone();
        typed[15] = 0x20;
        for junk in [outgoing.clone(), frame(8, 4), ours[..20].to_vec(), vlan, long, typed, vec![]] {
            assert!(!flight.answers(&junk), "{junk:?}");
        }
        assert_eq!(flight.foreign, 7);
        assert!(flight.answers(&ours));
        assert!(!flight.answers(&ours), "a duplicate is foreign");
        flight.sent(&outgoing);
        flight.forget();
        assert!(!flight.answers(&ours), "a reply after the exchange ended is foreign");
    }
}
