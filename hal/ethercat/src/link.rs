//! How frames reach the segment. In process, through a [`Wire`] on the
//! calling thread: the RT thread pumps the frame ethercrab queued through
//! it and hands the reply back — deterministic, no privileges, the whole
//! MainDevice stack above the socket. Over a raw socket ([`crate::socket`]):
//! the same thread sends the frame and polls the socket for its reply until
//! the deadline, as an RT core waiting for one frame does.

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};
use std::time::{Duration, Instant};

use ethercrab::{PduRx, PduTx};

use crate::frames::InFlight;
use crate::socket::RawSocket;

/// Longest Ethernet frame handed through a wire.
const FRAME_BYTES: usize = 1536;

/// A segment reached in process (an emulator).
pub trait Wire: Send {
    /// Passes the Ethernet frame through the segment in place at time
    /// `now_ns`; `false`: no reply (the frame was lost).
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool;
    /// Whether the last reply came later than `timeout` after its frame:
    /// never in process; in a replayed capture ([`crate::replay`]) by the
    /// capture's own timestamps, so that a reply its run gave up on is late
    /// again.
    fn late(&mut self, _timeout: Duration) -> bool {
        false
    }
    /// The next frame the wire carries besides the replies (another
    /// master's, a switch's, damaged ones), written into `buf`: its length,
    /// `None` when there is none. Asked for after each reply.
    fn foreign(&mut self, _buf: &mut [u8]) -> Option<usize> {
        None
    }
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

/// The frames' path: the wire in process, or the socket.
enum Path {
    InProcess(Box<dyn Wire>),
    Socket(RawSocket),
}

pub(crate) struct Link {
    tx: PduTx<'static>,
    rx: PduRx<'static>,
    path: Path,
    buf: Box<[u8; FRAME_BYTES]>,
    /// What was sent and is awaited: only replies to it reach ethercrab.
    flight: InFlight,
}

impl core::fmt::Debug for Link {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self.path {
            Path::InProcess(_) => "Link::InProcess",
            Path::Socket(_) => "Link::Socket",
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
        let path = match transport {
            Transport::InProcess(wire) => Path::InProcess(wire),
            Transport::RawSocket => Path::Socket(RawSocket::open(interface)?),
        };
        Ok(Link { tx, rx, path, buf: Box::new([0; FRAME_BYTES]), flight: InFlight::default() })
    }

    /// Frames received that answered nothing in flight (foreign, damaged,
    /// duplicated or late), dropped without a word.
    pub(crate) fn foreign_frames(&self) -> u64 {
        self.flight.foreign
    }

    /// Runs `fut` to its end, or `timeout` from now (late). In process,
    /// each frame it queues goes through the wire between polls; a frame
    /// without a reply that answers it ends the run at once as lost. No
    /// allocation: a no-op waker, the frame buffer made at start-up.
    pub(crate) fn run<F: Future>(&mut self, fut: F, timeout: Duration) -> Result<F::Output, Missed> {
        let result = self.pump(fut, timeout);
        // Whatever was not answered by now is answered never: a late reply
        // is foreign (ethercrab has released its slot).
        self.flight.forget();
        result
    }

    fn pump<F: Future>(&mut self, fut: F, timeout: Duration) -> Result<F::Output, Missed> {
        let deadline = Instant::now() + timeout;
        let mut fut = pin!(fut);
        let mut cx = Context::from_waker(Waker::noop());
        let Link { tx, rx, path, buf, flight } = self;
        loop {
            if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
                return Ok(v);
            }
            match path {
                Path::Socket(socket) => {
                    while let Some(frame) = tx.next_sendable_frame() {
                        // A failed send leaves the frame to ethercrab's
                        // timeout or this call's deadline.
                        let _ = frame.send_blocking(|bytes| {
                            flight.sent(bytes);
                            socket.send(bytes)
                        });
                    }
                    // Replies to our frames go on; anything else is counted.
                    while let Some(n) = socket.recv(&mut buf[..]) {
                        if flight.answers(&buf[..n]) {
                            let _ = rx.receive_frame(&buf[..n]);
                        }
                    }
                    if Instant::now() >= deadline {
                        return Err(Missed::Late);
                    }
                }
                // In process a frame is answered or lost at once: there is
                // no wire time (but a replayed one's), and a host that
                // preempts this thread (CI is no RT host) makes no frame late.
                Path::InProcess(wire) => {
                    while let Some(frame) = tx.next_sendable_frame() {
                        let mut len = 0;
                        let sent = frame.send_blocking(|bytes| {
                            len = bytes.len().min(FRAME_BYTES);
                            buf[..len].copy_from_slice(&bytes[..len]);
                            flight.sent(&buf[..len]);
                            Ok(len)
                        });
                        if sent.is_err() {
                            continue;
                        }
                        // No reply, or one that answers nothing (a silent
                        // first terminal returns the frame unmarked): lost.
                        if !wire.pass(&mut buf[..len], now_ns()) || !flight.answers(&buf[..len]) {
                            return Err(Missed::Lost);
                        }
                        // A replayed reply later than this exchange's
                        // timeout was given up by the captured run: so it
                        // is here (measured on the capture, not on this
                        // host).
                        if wire.late(timeout) {
                            return Err(Missed::Late);
                        }
                        let _ = rx.receive_frame(&buf[..len]);
                        while let Some(n) = wire.foreign(&mut buf[..]) {
                            if flight.answers(&buf[..n.min(FRAME_BYTES)]) {
                                let _ = rx.receive_frame(&buf[..n.min(FRAME_BYTES)]);
                            }
                        }
                    }
                }
            }
            std::hint::spin_loop();
        }
    }
}
