//! `ecat-emu`: the emulated rig as a process of its own on a network
//! interface (one end of a veth pair), answering EtherCAT frames over an
//! AF_PACKET raw socket — so piezod's normal raw-socket transport can be
//! tested end to end. Reads the profile's `[loop]`, `[sim]`, `[ethercat]`
//! scaling and `[emulator]` sections (`emulator.esi`: ESI files whose
//! descriptions replace the emulator's own, as in process). Needs CAP_NET_RAW. Not a timing
//! reference: it answers as fast as this host schedules it.
//!
//! `ecat-emu --interface ecatB --config deploy/walking-piezo-ethercat.toml`

use std::time::Duration;

use ecat_emu::{ETHERTYPE, Rig, RigParams};
use sim_hal::{WalkingPiezoSim, WalkingPiezoSimParams};

fn main() {
    if let Err(e) = run() {
        eprintln!("ecat-emu: {e}");
        std::process::exit(1);
    }
}

fn arg(name: &str) -> Result<String, String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .ok_or_else(|| format!("usage: ecat-emu --interface IF --config PROFILE (missing {name})"))
}

fn run() -> Result<(), String> {
    let interface = arg("--interface")?;
    let path = arg("--config")?;
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?;
    let rig = rig_of(&text.parse::<toml::Table>().map_err(|e| format!("{path}: {e}"))?)?;
    let socket = socket::Raw::open(&interface)?;
    eprintln!("ecat-emu: EK1100 + EL4134 + EL5101 + EL3102 on {interface}");
    serve(rig, &socket)
}

/// A number at `a.b.c` of the profile, or `default`.
fn number(t: &toml::Table, path: &str, default: f64) -> Result<f64, String> {
    let mut v: Option<&toml::Value> = None;
    let mut table = Some(t);
    for key in path.split('.') {
        v = table.and_then(|t| t.get(key));
        table = v.and_then(toml::Value::as_table);
    }
    match v {
        None => Ok(default),
        Some(toml::Value::Float(f)) => Ok(*f),
        Some(toml::Value::Integer(i)) => Ok(*i as f64),
        Some(other) => Err(format!("{path} = {other} is not a number")),
    }
}

fn rig_of(t: &toml::Table) -> Result<Rig, String> {
    let rate = number(t, "loop.sample_rate_hz", 4000.0)?;
    let sim_params: WalkingPiezoSimParams = match t.get("sim") {
        Some(v) => v.clone().try_into().map_err(|e| format!("[sim]: {e}"))?,
        None => WalkingPiezoSimParams::default(),
    };
    let sim = WalkingPiezoSim::new(&sim_params, rate).map_err(|e| e.to_string())?;
    let d = RigParams::default();
    let preset = number(t, "emulator.encoder_preset_counts", 0.0)?;
    let limit = number(t, "emulator.sync_error_limit", f64::from(d.sync_error_limit))?;
    let params = RigParams {
        amplifier_gain_v_per_v: number(t, "ethercat.dac.amplifier_gain_v_per_v", d.amplifier_gain_v_per_v)?,
        amplifier_offset_v: number(t, "ethercat.dac.amplifier_offset_v", d.amplifier_offset_v)?,
        sensor_nm_per_v: number(t, "ethercat.sensor.nm_per_v", d.sensor_nm_per_v)?,
        sensor_offset_nm: number(t, "ethercat.sensor.offset_nm", d.sensor_offset_nm)?,
        encoder_preset_counts: if (0.0..=65535.0).contains(&preset) { preset as u16 } else { 0 },
        sync_error_limit: if (0.0..=65535.0).contains(&limit) { limit as u16 } else { d.sync_error_limit },
    };
    let mut rig = Rig::new(sim, params);
    let esi = t.get("emulator").and_then(|e| e.get("esi")).and_then(toml::Value::as_array);
    let files = esi
        .into_iter()
        .flatten()
        .map(|v| v.as_str().map(std::path::PathBuf::from).ok_or_else(|| format!("emulator.esi: {v} is not a path")))
        .collect::<Result<Vec<_>, _>>()?;
    if !files.is_empty() {
        for note in rig.load_esi(&files).map_err(|e| format!("emulator.esi: {e}"))? {
            eprintln!("ecat-emu: {note}");
        }
    }
    Ok(rig)
}

/// Answers every EtherCAT frame the master sends; between frames (1 ms
/// receive timeout) runs the terminals' clocks, so the outputs drop when
/// the master goes.
fn serve(mut rig: Rig, socket: &socket::Raw) -> Result<(), String> {
    let mut buf = [0u8; 1536];
    loop {
        let received = socket.recv(&mut buf)?;
        // The time the frame arrived (after the wait), for the DC registers.
        let now = now_ns();
        match received {
            None => rig.idle(now),
            Some(len) => {
                let frame = &mut buf[..len];
                // Only the master's frames: EtherCAT, and not our own replies
                // (their source MAC has the U/L bit the first terminal sets).
                if len < 14 || u16::from_be_bytes([frame[12], frame[13]]) != ETHERTYPE || frame[6] & 0x02 != 0 {
                    continue;
                }
                if rig.pass(frame, now).unwrap_or(false) {
                    socket.send(frame)?;
                }
            }
        }
    }
}

/// CLOCK_MONOTONIC in ns since the EtherCAT epoch, as the master counts.
fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64).saturating_sub(946_684_800)
}

mod socket {
    //! An AF_PACKET raw socket bound to one interface and EtherType.

    use super::{Duration, ETHERTYPE};

    #[derive(Debug)]
    pub struct Raw(i32);

    impl Raw {
        pub fn open(interface: &str) -> Result<Self, String> {
            let name = std::ffi::CString::new(interface).map_err(|e| e.to_string())?;
            // SAFETY: plain libc calls with initialised arguments; the fd is
            // owned by the returned value and closed on drop.
            unsafe {
                let index = libc::if_nametoindex(name.as_ptr());
                if index == 0 {
                    return Err(format!("no interface {interface}"));
                }
                let fd = libc::socket(libc::AF_PACKET, libc::SOCK_RAW, i32::from(ETHERTYPE.to_be()));
                if fd < 0 {
                    return Err(format!("raw socket: {} (needs CAP_NET_RAW)", std::io::Error::last_os_error()));
                }
                let raw = Raw(fd);
                let mut addr: libc::sockaddr_ll = std::mem::zeroed();
                addr.sll_family = libc::AF_PACKET as u16;
                addr.sll_protocol = ETHERTYPE.to_be();
                addr.sll_ifindex = index as i32;
                let len = size_of::<libc::sockaddr_ll>() as u32;
                if libc::bind(fd, (&raw const addr).cast(), len) != 0 {
                    return Err(format!("bind {interface}: {}", std::io::Error::last_os_error()));
                }
                let timeout = Duration::from_millis(1);
                let tv = libc::timeval { tv_sec: 0, tv_usec: timeout.as_micros() as libc::suseconds_t };
                let tv_len = size_of::<libc::timeval>() as u32;
                libc::setsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVTIMEO, (&raw const tv).cast(), tv_len);
                Ok(raw)
            }
        }

        /// One frame, or `None` after the 1 ms timeout.
        pub fn recv(&self, buf: &mut [u8]) -> Result<Option<usize>, String> {
            // SAFETY: recv writes at most buf.len() bytes into buf.
            let n = unsafe { libc::recv(self.0, buf.as_mut_ptr().cast(), buf.len(), 0) };
            if n >= 0 {
                return Ok(Some(n as usize));
            }
            match std::io::Error::last_os_error() {
                e if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted) => Ok(None),
                e => Err(format!("recv: {e}")),
            }
        }

        pub fn send(&self, frame: &[u8]) -> Result<(), String> {
            // SAFETY: send reads frame.len() bytes from frame.
            let n = unsafe { libc::send(self.0, frame.as_ptr().cast(), frame.len(), 0) };
            if n < 0 { Err(format!("send: {}", std::io::Error::last_os_error())) } else { Ok(()) }
        }
    }

    impl Drop for Raw {
        fn drop(&mut self) {
            // SAFETY: the fd is ours and closed once.
            unsafe { libc::close(self.0) };
        }
    }
}
