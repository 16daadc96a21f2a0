//! How frames reach the segment. In process, through a [`Wire`] on the
//! calling thread: the RT thread pumps the frame ethercrab queued through
//! it and hands the reply back — deterministic, no privileges, the whole
//! MainDevice stack above the socket. Over a raw socket: ethercrab's
//! AF_PACKET TX/RX task on a thread of its own (CPU and priority from the
//! profile), and the RT thread spins on its frame until the deadline, as
//! an RT core waiting for one frame does.

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};
use std::time::Instant;

use ethercrab::{PduRx, PduTx};

/// Longest Ethernet frame handed through a wire.
const FRAME_BYTES: usize = 1536;

/// A segment reached in process (an emulator).
pub trait Wire: Send {
    /// Passes the Ethernet frame through the segment in place at time
    /// `now_ns`; `false`: no reply (the frame was lost).
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool;
}

/// The transport a backend opens.
pub enum Transport {
    InProcess(Box<dyn Wire>),
    RawSocket,
}

impl core::fmt::Debug for Transport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Transport::InProcess(_) => "in-process",
            Transport::RawSocket => "raw-socket",
        })
    }
}

/// Why a frame did not come back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missed {
    /// The wire returned no reply.
    Lost,
    /// No reply before the deadline.
    Late,
}

pub(crate) enum Link {
    InProcess { tx: PduTx<'static>, rx: PduRx<'static>, wire: Box<dyn Wire>, buf: Box<[u8; FRAME_BYTES]> },
    Socket,
}

impl core::fmt::Debug for Link {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Link::InProcess { .. } => "Link::InProcess",
            Link::Socket => "Link::Socket",
        })
    }
}

/// The clock the segment's time comes from: ethercrab's (CLOCK_MONOTONIC
/// in ns since the EtherCAT epoch), the one the loop paces itself on.
pub fn now_ns() -> u64 {
    ethercrab::std::ethercat_now()
}

impl Link {
    /// Opens the transport: for the raw socket, starts the TX/RX thread.
    pub(crate) fn open(
        transport: Transport,
        tx: PduTx<'static>,
        rx: PduRx<'static>,
        interface: &str,
        cpu: Option<usize>,
        priority: Option<i32>,
    ) -> Result<Link, String> {
        match transport {
            Transport::InProcess(wire) => Ok(Link::InProcess { tx, rx, wire, buf: Box::new([0; FRAME_BYTES]) }),
            Transport::RawSocket => {
                let task = ethercrab::std::tx_rx_task(interface, tx, rx).map_err(|e| {
                    format!("ethercat.interface {interface:?}: cannot open a raw socket: {e} (needs CAP_NET_RAW)")
                })?;
                std::thread::Builder::new()
                    .name("piezod-ecat".into())
                    .spawn(move || {
                        place_thread(cpu, priority);
                        // Ends only when the MainDevice goes away with the process.
                        let _ = async_io::block_on(task);
                    })
                    .map_err(|e| format!("cannot start the EtherCAT TX/RX thread: {e}"))?;
                Ok(Link::Socket)
            }
        }
    }

    /// Runs `fut` to its end or `deadline`. In process, each frame it
    /// queues goes through the wire between polls; a frame without reply
    /// ends it at once as lost. No allocation: a no-op waker, the frame
    /// buffer made at start-up.
    pub(crate) fn run<F: Future>(&mut self, fut: F, deadline: Option<Instant>) -> Result<F::Output, Missed> {
        let mut fut = pin!(fut);
        let mut cx = Context::from_waker(Waker::noop());
        loop {
            if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
                return Ok(v);
            }
            if let Link::InProcess { tx, rx, wire, buf } = self {
                while let Some(frame) = tx.next_sendable_frame() {
                    let mut len = 0;
                    let sent = frame.send_blocking(|bytes| {
                        len = bytes.len().min(FRAME_BYTES);
                        buf[..len].copy_from_slice(&bytes[..len]);
                        Ok(len)
                    });
                    if sent.is_err() {
                        continue;
                    }
                    if !wire.pass(&mut buf[..len], now_ns()) {
                        return Err(Missed::Lost);
                    }
                    let _ = rx.receive_frame(&buf[..len]);
                }
            }
            // In process a frame is answered or lost at once: there is no
            // wire time, and a host that preempts this thread (CI is no RT
            // host) makes no frame late. The deadline is the socket's.
            if matches!(self, Link::Socket) && deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(Missed::Late);
            }
            std::hint::spin_loop();
        }
    }
}

/// Pins the calling thread and gives it SCHED_FIFO, where the profile asks.
fn place_thread(cpu: Option<usize>, priority: Option<i32>) {
    // SAFETY: plain libc calls on the calling thread with initialised
    // arguments; failures leave the thread as it was (reported by the
    // daemon's RT checks, not fatal for the transport).
    unsafe {
        if let Some(cpu) = cpu {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set);
        }
        if let Some(p) = priority {
            let param = libc::sched_param { sched_priority: p };
            libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
        }
    }
}
