//! The raw-socket transport: an AF_PACKET socket on the segment's NIC,
//! bound to EtherType 0x88A4 and non-blocking. The thread that runs the
//! exchange sends each frame ethercrab queues and polls for the reply
//! itself (SOEM's way: no transport thread, no wake-up between threads, and
//! no race between a reply and ethercrab marking its frame sent). A reply
//! to a frame already given up as late is dropped by ethercrab and the link
//! carries on: a late frame is the cycle's fault, not the end of the link.

const ETHERTYPE: u16 = 0x88a4;

/// The socket: the thread that runs the exchange both sends and receives on it.
#[derive(Debug)]
pub(crate) struct RawSocket {
    fd: i32,
}

impl RawSocket {
    pub(crate) fn open(interface: &str) -> Result<Self, String> {
        let name = std::ffi::CString::new(interface).map_err(|e| format!("ethercat.interface: {e}"))?;
        // SAFETY: libc calls with initialised arguments; the fd belongs to
        // the returned value, which closes it.
        unsafe {
            let index = libc::if_nametoindex(name.as_ptr());
            if index == 0 {
                return Err(format!("ethercat.interface {interface:?}: no such network interface"));
            }
            let fd = libc::socket(libc::AF_PACKET, libc::SOCK_RAW | libc::SOCK_NONBLOCK, i32::from(ETHERTYPE.to_be()));
            if fd < 0 {
                let e = std::io::Error::last_os_error();
                return Err(format!("ethercat.interface {interface:?}: raw socket: {e} (piezod needs CAP_NET_RAW)"));
            }
            let socket = RawSocket { fd };
            let mut addr: libc::sockaddr_ll = std::mem::zeroed();
            addr.sll_family = libc::AF_PACKET as u16;
            addr.sll_protocol = ETHERTYPE.to_be();
            addr.sll_ifindex = index as i32;
            if libc::bind(fd, (&raw const addr).cast(), size_of::<libc::sockaddr_ll>() as u32) != 0 {
                return Err(format!("ethercat.interface {interface:?}: bind: {}", std::io::Error::last_os_error()));
            }
            Ok(socket)
        }
    }

    /// Sends one frame; the byte count sent, as ethercrab's send callback
    /// wants it.
    pub(crate) fn send(&self, frame: &[u8]) -> Result<usize, ethercrab::error::Error> {
        // SAFETY: send reads frame.len() bytes of frame.
        let n = unsafe { libc::send(self.fd, frame.as_ptr().cast(), frame.len(), 0) };
        usize::try_from(n).map_err(|_| ethercrab::error::Error::SendFrame)
    }

    /// One frame if one is waiting (non-blocking).
    pub(crate) fn recv(&self, buf: &mut [u8]) -> Option<usize> {
        // SAFETY: recv writes at most buf.len() bytes into buf.
        let n = unsafe { libc::recv(self.fd, buf.as_mut_ptr().cast(), buf.len(), 0) };
        usize::try_from(n).ok()
    }
}

impl Drop for RawSocket {
    fn drop(&mut self) {
        // SAFETY: the fd is ours, closed once.
        unsafe { libc::close(self.fd) };
    }
}
