//! Frames a segment carries besides the replies to its MainDevice: on a
//! shared or switched link another master's traffic, a switch's
//! VLAN-tagged copies and damaged frames all reach the same socket. The
//! emulator makes them from the last reply, in turn: the reply again (a
//! duplicate), VLAN-tagged, cut after the EtherCAT header's first byte,
//! and with a datagram index nobody sent. A MainDevice must count and drop
//! each without taking it for its own.
//!
//! Fixed-size: it runs on piezod's RT thread when the in-process emulator
//! does, so it never allocates after construction.

/// The largest Ethernet frame kept (1514 bytes and a VLAN tag fit).
pub const FRAME_BYTES: usize = 1536;

/// Byte of an EtherCAT frame that holds its first datagram's index:
/// 14 (Ethernet header) + 2 (EtherCAT header) + 1 (command).
const INDEX_BYTE: usize = 17;

/// The foreign frames after each reply.
#[derive(Debug, Clone)]
pub struct ForeignFrames {
    per_reply: u8,
    due: u8,
    kind: u8,
    last: Box<[u8; FRAME_BYTES]>,
    last_len: usize,
}

impl ForeignFrames {
    /// `per_reply` foreign frames after each reply (0: none).
    pub fn new(per_reply: u8) -> Self {
        Self { per_reply, due: 0, kind: 0, last: Box::new([0; FRAME_BYTES]), last_len: 0 }
    }

    /// The reply that just passed: the next foreign frames are made from it.
    pub fn after_reply(&mut self, reply: &[u8]) {
        if self.per_reply == 0 {
            return;
        }
        self.last_len = reply.len().min(FRAME_BYTES);
        self.last[..self.last_len].copy_from_slice(&reply[..self.last_len]);
        self.due = self.per_reply;
    }

    /// The next foreign frame written into `buf`, its length; `None` when
    /// none is due (or `buf` cannot take it).
    pub fn next(&mut self, buf: &mut [u8]) -> Option<usize> {
        if self.due == 0 || self.last_len <= INDEX_BYTE || buf.len() < self.last_len + 4 {
            return None;
        }
        self.due -= 1;
        let kind = self.kind;
        self.kind = (self.kind + 1) % 4;
        let n = self.last_len;
        buf[..n].copy_from_slice(&self.last[..n]);
        Some(match kind {
            0 => n,
            1 => {
                // An 802.1Q tag between the source MAC and the EtherType.
                buf.copy_within(12..n, 16);
                buf[12..16].copy_from_slice(&[0x81, 0x00, 0x00, 0x05]);
                n + 4
            }
            2 => INDEX_BYTE,
            _ => {
                buf[INDEX_BYTE] = buf[INDEX_BYTE].wrapping_add(0x80);
                n
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn makes_the_four_kinds_in_turn_then_waits_for_the_next_reply() {
        let reply: Vec<u8> = (0..60).collect();
        let mut f = ForeignFrames::new(4);
        let mut buf = [0u8; FRAME_BYTES];
        assert_eq!(f.next(&mut buf), None, "nothing before a reply");
        f.after_reply(&reply);
        assert_eq!(f.next(&mut buf), Some(60));
        assert_eq!(&buf[..60], &reply[..]);
        assert_eq!(f.next(&mut buf), Some(64));
        assert_eq!((&buf[12..16], &buf[16..18]), (&[0x81, 0x00, 0x00, 0x05][..], &reply[12..14]));
        assert_eq!(f.next(&mut buf), Some(17));
        assert_eq!(f.next(&mut buf), Some(60));
        assert_eq!(buf[17], reply[17].wrapping_add(0x80));
        assert_eq!(f.next(&mut buf), None, "four per reply");
    }
}
