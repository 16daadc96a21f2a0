//! `/dev/shm`, where iceoryx2 maps its segments: a page of a tmpfs
//! mapping that cannot be backed ends the process with SIGBUS when first
//! touched, which no error handling can catch. Once made, a daemon's
//! segments are backed whole (iceoryx2 0.10 writes them as it makes them,
//! and the daemon locks its memory): one whose `/dev/shm` is filled after
//! start-up runs on (`tests/tests/shared_memory.rs`). So the danger is in
//! the making, and a node is made only with room for its segments
//! ([`room`]). What fills `/dev/shm` between the check and the making still
//! ends that start with SIGBUS (deploy/SECURITY.md).

use crate::iox::TransportError;

/// Free space `/dev/shm` must have beyond what a node says it will map: a
/// generous floor for a tool's segments and the small ones of a daemon.
const MIN_SHM_FREE_BYTES: u64 = 64 << 20;

/// Refuses, naming the shortage, unless `/dev/shm` has `needed` bytes free
/// beyond [`MIN_SHM_FREE_BYTES`] — before any segment is created, as
/// iceoryx2 writes to a segment while it creates it.
pub fn room(needed: u64) -> Result<(), TransportError> {
    // SAFETY: statvfs(3) writes a plain-data struct; the path is a literal.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    if unsafe { libc::statvfs(c"/dev/shm".as_ptr(), &raw mut st) } != 0 {
        return Ok(()); // no /dev/shm to measure: iceoryx2 will say what it finds
    }
    let free = st.f_bavail.saturating_mul(st.f_frsize);
    let wanted = needed.saturating_add(MIN_SHM_FREE_BYTES);
    if free < wanted {
        return Err(TransportError {
            what: "shared memory is exhausted".into(),
            detail: format!(
                "/dev/shm has {} MiB free, piezod needs at least {} MiB before it maps its segments (a full \
                 tmpfs would end the process with SIGBUS); free it (who filled it: `du -a /dev/shm`)",
                free >> 20,
                wanted.div_ceil(1 << 20)
            ),
        });
    }
    Ok(())
}
