//! Which received frames reach ethercrab. A dedicated EtherCAT NIC still
//! carries frames that are not replies to ours: another master's, a switch's,
//! VLAN-tagged or truncated 0x88A4 frames, duplicates, replies to frames
//! already given up as late. ethercrab logs an ERROR line for several of those
//! (a header it cannot parse, a frame index in no waiting slot) — from the
//! thread that receives, which is the RT thread — so they are sorted out here,
//! silently and counted: a frame goes on only when it is a well-formed,
//! returning EtherCAT frame (ETG.1000.4 §5: EtherType 0x88A4, a type-1 frame
//! header whose length fits, datagrams that chain within it; the first
//! subdevice sets the U/L bit of the source MAC, SOEM issue 585) whose first
//! datagram index is one of the frames this link has in flight.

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

/// The first datagram's index of a well-formed returning EtherCAT frame,
/// `None` for anything else.
pub(crate) fn returning_index(frame: &[u8]) -> Option<u8> {
    let header = frame.get(ETHERNET_HEADER..ETHERNET_HEADER + FRAME_HEADER)?;
    if u16::from_be_bytes([frame[12], frame[13]]) != ETHERTYPE || frame[6] & 0x02 == 0 {
        return None;
    }
    let header = u16::from_le_bytes([header[0], header[1]]);
    let payload_len = usize::from(header & 0x07ff);
    if header >> 12 != 1 {
        return None;
    }
    let payload = frame.get(ETHERNET_HEADER + FRAME_HEADER..ETHERNET_HEADER + FRAME_HEADER + payload_len)?;
    let mut at = 0;
    loop {
        let d = payload.get(at..at + DATAGRAM_HEADER)?;
        let len_field = u16::from_le_bytes([d[6], d[7]]);
        let end = at + DATAGRAM_HEADER + usize::from(len_field & 0x07ff) + WKC;
        if end > payload.len() {
            return None;
        }
        if len_field & 0x8000 == 0 {
            return Some(payload[1]);
        }
        at = end;
    }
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
