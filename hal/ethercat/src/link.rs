//! How frames reach the segment. In process, through a [`Wire`] on the
//! calling thread: the RT thread pumps the frame ethercrab queued through
//! it and hands the reply back — deterministic, no privileges, the whole
//! MainDevice stack above the socket. Over a raw socket ([`crate::socket`]):
//! the same thread sends the frame and polls the socket for its reply until
//! the deadline, as an RT core waiting for one frame does.

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};
use std::time::Instant;

use ethercrab::{PduRx, PduTx};

use crate::socket::RawSocket;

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
    Socket { tx: PduTx<'static>, rx: PduRx<'static>, socket: RawSocket, buf: Box<[u8; FRAME_BYTES]> },
}

impl core::fmt::Debug for Link {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Link::InProcess { .. } => "Link::InProcess",
            Link::Socket { .. } => "Link::Socket",
        })
    }
}

/// The clock the segment's time comes from: ethercrab's (CLOCK_MONOTONIC
/// in ns since the EtherCAT epoch), the one the loop paces itself on.
pub fn now_ns() -> u64 {
    ethercrab::std::ethercat_now()
}

impl Link {
    /// Opens the transport.
    pub(crate) fn open(
        transport: Transport,
        tx: PduTx<'static>,
        rx: PduRx<'static>,
        interface: &str,
    ) -> Result<Link, String> {
        match transport {
            Transport::InProcess(wire) => Ok(Link::InProcess { tx, rx, wire, buf: Box::new([0; FRAME_BYTES]) }),
            Transport::RawSocket => {
                Ok(Link::Socket { tx, rx, socket: RawSocket::open(interface)?, buf: Box::new([0; FRAME_BYTES]) })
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
            if let Link::Socket { tx, rx, socket, buf } = self {
                while let Some(frame) = tx.next_sendable_frame() {
                    // A failed send leaves the frame to ethercrab's timeout
                    // or this call's deadline.
                    let _ = frame.send_blocking(|bytes| socket.send(bytes));
                }
                // Replies, our own frames and stale ones alike: ethercrab
                // sorts them.
                while let Some(n) = socket.recv(&mut buf[..]) {
                    let _ = rx.receive_frame(&buf[..n]);
                }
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
            if matches!(self, Link::Socket { .. }) && deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(Missed::Late);
            }
            std::hint::spin_loop();
        }
    }
}
