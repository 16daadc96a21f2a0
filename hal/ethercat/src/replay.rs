//! A recorded segment as a [`Wire`]: the frames of a capture (Wireshark's
//! pcapng or tcpdump's pcap, `ether proto 0x88a4`, of a real rig or of the
//! emulator behind a veth pair) answer the backend's frames, so that a
//! capture from a first power-up can be replayed against any later build.
//!
//! Each frame the backend sends must be the one the capture holds: the
//! captured requests are queued by their first datagram's command and index
//! (frames in flight together may be answered in any order, as ethercrab's
//! own replay tests key them) and compared byte by byte. Only the data of
//! writes to 0x0920 (DC system time offset, ETG.1000.4 Table 60) may
//! differ: the master derives it from its own clock at start-up. The first
//! difference ends the replay — that frame and every later one go
//! unanswered — and is kept, with where it lies, in its [`ReplayLog`].
//! A [`Replay`] is a handle: its clones answer from the same capture, one
//! after the other (`piezod probe` lists the segment, then opens it again
//! for its exchanges, each with a transport of its own).

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use pcap_file::DataLink;
use pcap_file::pcap::PcapReader;
use pcap_file::pcapng::{Block, PcapNgReader};

use crate::frames::datagrams;
use crate::link::Wire;

/// Register whose written value comes from the master's clock.
const SYSTEM_TIME_OFFSET: u16 = 0x0920;
/// How much earlier than its run's deadline tcpdump may have stamped a
/// reply that run still found too late (its poll of the socket, and the
/// kernel between: tens of µs on a loaded host).
pub const MARGIN: Duration = Duration::from_micros(60);
/// Write commands addressed by position, station address or to all
/// (APWR, FPWR, BWR): their ADO is the register.
const WRITES: [u8; 3] = [2, 5, 8];

/// One captured request and its reply (`None`: the capture has none, the
/// frame was lost) with how long after the request it came.
#[derive(Debug)]
struct Exchange {
    /// Packet number in the capture, from 1 as Wireshark counts.
    packet: usize,
    at: Duration,
    request: Vec<u8>,
    reply: Option<(Vec<u8>, Duration)>,
}

/// What a replay did.
#[derive(Debug, Default, Clone)]
pub struct ReplayLog {
    /// Captured requests.
    pub captured: usize,
    /// Frames this run sent (the same number, when it sent what the
    /// capture holds).
    pub sent: usize,
    /// Frames answered from the capture.
    pub answered: usize,
    /// The first frame that was not the captured one.
    pub divergence: Option<String>,
    /// The first frame of this run (from 1) whose captured reply came
    /// close to its exchange's timeout, within [`MARGIN`] below it: its run
    /// read it a poll later than tcpdump stamped it, and may have given up
    /// on it where this replay does not. From there on, that run's timing
    /// decided what it sent next.
    pub first_marginal: Option<usize>,
}

/// The capture's segment.
#[derive(Debug, Clone)]
pub struct Replay(Arc<Mutex<State>>);

#[derive(Debug)]
struct State {
    queued: HashMap<(u8, u8), VecDeque<Exchange>>,
    log: ReplayLog,
    /// How long the last reply took on the captured wire.
    last_delay: Duration,
}

impl Replay {
    /// Reads `path` (pcapng, or tcpdump's classic pcap): every EtherCAT
    /// frame, requests (source MAC without the U/L bit the first subdevice
    /// sets) paired with the first later reply of the same command and index.
    pub fn open(path: &std::path::Path) -> Result<Self, String> {
        let what = |e: &dyn std::fmt::Display| format!("capture {}: {e}", path.display());
        let mut queued: HashMap<(u8, u8), VecDeque<Exchange>> = HashMap::new();
        for (number, (at, data)) in frames(path).map_err(|e| what(&e))?.into_iter().enumerate() {
            let packet = number + 1;
            let Some(key) = key(&data) else { continue };
            let returning = data[6] & 0x02 != 0;
            let line = queued.entry(key).or_default();
            if !returning {
                line.push_back(Exchange { packet, at, request: data, reply: None });
            } else if let Some(open) = line.iter_mut().find(|x| x.reply.is_none()) {
                open.reply = Some((data, at.saturating_sub(open.at)));
            } else {
                return Err(what(&format!("packet {packet} answers no request before it")));
            }
        }
        let captured = queued.values().map(VecDeque::len).sum();
        if captured == 0 {
            return Err(what(&"no EtherCAT frame in it"));
        }
        let log = ReplayLog { captured, ..ReplayLog::default() };
        Ok(Replay(Arc::new(Mutex::new(State { queued, log, last_delay: Duration::ZERO }))))
    }

    /// What the replay has done so far.
    pub fn log(&self) -> ReplayLog {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).log.clone()
    }
}

impl Wire for Replay {
    fn late(&mut self, timeout: Duration) -> bool {
        let mut state = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        let delay = state.last_delay;
        if delay + MARGIN > timeout && delay <= timeout && state.log.first_marginal.is_none() {
            state.log.first_marginal = Some(state.log.sent);
        }
        delay > timeout
    }

    fn pass(&mut self, frame: &mut [u8], _now_ns: u64) -> bool {
        let mut state = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        state.log.sent += 1;
        let answer = state.answer(frame);
        match answer {
            Ok(Some((reply, delay))) => {
                frame.copy_from_slice(&reply);
                state.log.answered += 1;
                state.last_delay = delay;
                true
            }
            Ok(None) => false,
            Err(why) => {
                state.log.divergence.get_or_insert(why);
                false
            }
        }
    }
}

impl State {
    /// The captured reply to `frame` and its delay (`None`: the capture
    /// lost it), or why `frame` is not the captured one.
    fn answer(&mut self, frame: &[u8]) -> Result<Option<(Vec<u8>, Duration)>, String> {
        let sent = self.log.sent;
        if self.log.divergence.is_some() {
            return Ok(None);
        }
        let k = key(frame).ok_or_else(|| format!("frame {sent} of this run is no EtherCAT frame"))?;
        let x = self.queued.get_mut(&k).and_then(VecDeque::pop_front).ok_or_else(|| {
            format!(
                "frame {sent} of this run (command {}, index {}) is not in the capture (or not that often)",
                k.0, k.1
            )
        })?;
        if let Some(at) = first_difference(&x.request, frame) {
            let (want, got) = (x.request.get(at).copied(), frame.get(at).copied());
            return Err(format!(
                "frame {sent} of this run differs from packet {} of the capture at byte {at}: {got:02x?}, captured {want:02x?}",
                x.packet
            ));
        }
        Ok(x.reply)
    }
}

/// Every packet of a capture file with its timestamp, in order: pcapng
/// (its first block, the section header, has type 0x0A0D0D0A; timestamps
/// in the default µs units) or classic pcap.
fn frames(path: &std::path::Path) -> Result<Vec<(Duration, Vec<u8>)>, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    if bytes.starts_with(&[0x0a, 0x0d, 0x0d, 0x0a]) {
        let mut reader = PcapNgReader::new(bytes.as_slice()).map_err(|e| e.to_string())?;
        while let Some(block) = reader.next_block() {
            match block.map_err(|e| e.to_string())? {
                Block::EnhancedPacket(p) => out.push((p.timestamp, p.data.into_owned())),
                Block::SimplePacket(p) => out.push((Duration::ZERO, p.data.into_owned())),
                _ => {}
            }
        }
    } else {
        // pcap's magic, in either byte order, with µs or ns timestamps.
        let magic = bytes.get(..4).map(|m| u32::from_le_bytes([m[0], m[1], m[2], m[3]]));
        if !matches!(magic, Some(0xa1b2_c3d4 | 0xd4c3_b2a1 | 0xa1b2_3c4d | 0x4d3c_b2a1)) {
            return Err("neither pcapng nor pcap (no capture file's magic number at its start)".into());
        }
        let mut reader = PcapReader::new(bytes.as_slice()).map_err(|e| e.to_string())?;
        if reader.header().datalink != DataLink::ETHERNET {
            return Err(format!("link type {:?}, not Ethernet", reader.header().datalink));
        }
        while let Some(packet) = reader.next_packet() {
            let packet = packet.map_err(|e| e.to_string())?;
            out.push((packet.timestamp, packet.data.into_owned()));
        }
    }
    Ok(out)
}

/// The first datagram's command and index.
fn key(frame: &[u8]) -> Option<(u8, u8)> {
    datagrams(frame)?.next().map(|d| (d.command, d.index))
}

/// Where `got` first differs from `want`, the master's clock-derived
/// writes aside; `None` when it is the same frame.
fn first_difference(want: &[u8], got: &[u8]) -> Option<usize> {
    if want.len() != got.len() {
        return Some(want.len().min(got.len()));
    }
    let clock_data: Vec<std::ops::Range<usize>> = datagrams(want)
        .into_iter()
        .flatten()
        .filter(|d| {
            WRITES.contains(&d.command) && u16::from_le_bytes([d.address[2], d.address[3]]) == SYSTEM_TIME_OFFSET
        })
        .map(|d| d.data)
        .collect();
    (0..want.len()).find(|&i| want[i] != got[i] && !clock_data.iter().any(|r| r.contains(&i)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of one datagram: `command` at `register` with `data`.
    fn frame(command: u8, index: u8, register: u16, data: &[u8], returning: bool) -> Vec<u8> {
        let mut f = vec![0u8; 14 + 2 + 10 + data.len() + 2];
        f[6] = if returning { 0x12 } else { 0x10 };
        f[12..14].copy_from_slice(&0x88a4u16.to_be_bytes());
        f[14..16].copy_from_slice(&((10 + data.len() + 2) as u16 | 0x1000).to_le_bytes());
        f[16] = command;
        f[17] = index;
        f[20..22].copy_from_slice(&register.to_le_bytes());
        f[22..24].copy_from_slice(&(data.len() as u16).to_le_bytes());
        f[26..26 + data.len()].copy_from_slice(data);
        f
    }

    /// A capture file of these frames: pcapng as Wireshark writes, or
    /// classic pcap as tcpdump does.
    fn capture(name: &str, frames: &[Vec<u8>], ng: bool) -> std::path::PathBuf {
        use pcap_file::pcap::{PcapPacket, PcapWriter};
        use pcap_file::pcapng::PcapNgWriter;
        use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
        use pcap_file::pcapng::blocks::interface_description::InterfaceDescriptionBlock;
        let path = std::env::temp_dir().join(format!("replay-{}-{name}-{ng}.cap", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let at = |i: usize| Duration::from_micros(i as u64 * 100);
        if ng {
            let mut w = PcapNgWriter::new(file).unwrap();
            let interface = InterfaceDescriptionBlock { linktype: DataLink::ETHERNET, snaplen: 0, options: vec![] };
            w.write_pcapng_block(interface).unwrap();
            for (i, f) in frames.iter().enumerate() {
                let data = std::borrow::Cow::Borrowed(f.as_slice());
                let block = EnhancedPacketBlock {
                    interface_id: 0,
                    timestamp: at(i),
                    original_len: f.len() as u32,
                    data,
                    options: vec![],
                };
                w.write_pcapng_block(block).unwrap();
            }
        } else {
            let mut w = PcapWriter::new(file).unwrap();
            for (i, f) in frames.iter().enumerate() {
                w.write_packet(&PcapPacket::new(at(i), f.len() as u32, f)).unwrap();
            }
        }
        path
    }

    #[test]
    fn captured_frames_are_answered_in_order_and_the_first_other_one_ends_the_replay() {
        // Two frames in flight at once (indexes 1 and 2, answered 2 first),
        // then one never answered, then a read.
        let (a, b, lost, c) = (
            frame(4, 1, 0x0130, &[0, 0], false),
            frame(7, 2, 0x0910, &[0; 8], false),
            frame(4, 3, 0x0130, &[0, 0], false),
            frame(4, 4, 0x0130, &[0, 0], false),
        );
        let answer = |f: &[u8], data: &[u8]| {
            let mut r = f.to_vec();
            r[6] = 0x12;
            r[26..26 + data.len()].copy_from_slice(data);
            r
        };
        let frames = [a.clone(), b.clone(), answer(&b, &[9; 8]), answer(&a, &[8, 0]), lost.clone(), c.clone()];
        let classic = Replay::open(&capture("ok", &frames, false)).unwrap();
        assert_eq!(classic.log().captured, 4, "tcpdump's pcap reads as pcapng does");
        let mut replay = Replay::open(&capture("ok", &frames, true)).unwrap();
        assert_eq!(replay.log().captured, 4);
        let mut sent = a.clone();
        // A clone answers from the same capture, after the first.
        let mut second = replay.clone();
        assert!(replay.pass(&mut sent, 0));
        assert_eq!(sent, answer(&a, &[8, 0]), "the capture's reply");
        // Packets 1 and 4, 300 µs apart: late for a timeout of 250 µs, close
        // to one of 320 µs, clearly in time for 400 µs.
        assert!(!replay.late(Duration::from_micros(400)));
        assert_eq!(replay.log().first_marginal, None);
        assert!(!replay.late(Duration::from_micros(320)));
        assert_eq!(replay.log().first_marginal, Some(1));
        assert!(replay.late(Duration::from_micros(250)));
        assert!(second.pass(&mut b.clone(), 0));
        assert!(!second.pass(&mut lost.clone(), 0), "the capture lost it: so is it now");
        let mut other = c.clone();
        other[20] = 0x31;
        assert!(!replay.pass(&mut other, 0));
        assert!(!replay.pass(&mut c.clone(), 0), "nothing is answered after a divergence");
        let log = replay.log();
        assert_eq!((log.sent, log.answered), (5, 2));
        let why = log.divergence.as_deref().unwrap();
        assert!(why.contains("frame 4 of this run differs from packet 6 of the capture at byte 20"), "{why}");
    }

    #[test]
    fn a_capture_without_ethercat_or_with_an_unasked_reply_is_refused() {
        let text = std::env::temp_dir().join(format!("replay-{}-text.cap", std::process::id()));
        std::fs::write(&text, "not a capture\n").unwrap();
        let err = Replay::open(&text).unwrap_err();
        assert!(err.contains("neither pcapng nor pcap"), "{err}");
        let mut ip = frame(4, 1, 0, &[0], false);
        ip[12..14].copy_from_slice(&0x0800u16.to_be_bytes());
        let err = Replay::open(&capture("none", &[ip], true)).unwrap_err();
        assert!(err.contains("no EtherCAT frame"), "{err}");
        let err = Replay::open(&capture("orphan", &[frame(4, 1, 0, &[0], true)], false)).unwrap_err();
        assert!(err.contains("packet 1 answers no request"), "{err}");
    }

    #[test]
    fn only_the_clock_derived_offset_may_differ() {
        let offset = frame(5, 1, SYSTEM_TIME_OFFSET, &[1, 2, 3, 4, 5, 6, 7, 8], false);
        let mut later = offset.clone();
        later[26..34].copy_from_slice(&[9; 8]);
        assert_eq!(first_difference(&offset, &later), None);
        let other = frame(5, 1, 0x0990, &[1, 2, 3, 4, 5, 6, 7, 8], false);
        let mut changed = other.clone();
        changed[30] = 0xff;
        assert_eq!(first_difference(&other, &changed), Some(30));
        // A read of the offset is compared like any other frame.
        let read = frame(4, 1, SYSTEM_TIME_OFFSET, &[0; 8], false);
        let mut read_later = read.clone();
        read_later[26] = 1;
        assert_eq!(first_difference(&read, &read_later), Some(26));
    }
}
