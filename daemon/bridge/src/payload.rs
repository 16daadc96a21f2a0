//! How the bridge labels what it publishes: every payload is the iceoryx2
//! message's bytes (`protocol::remote::Wire`), and its Zenoh encoding names
//! the type and version, so a tool refuses bytes of another type or version.

use protocol::remote::Wire;
use zenoh::bytes::Encoding;

/// The encoding of a payload on Zenoh: bytes, its schema the type name.
pub fn encoding<T: Wire>() -> Encoding {
    Encoding::APPLICATION_OCTET_STREAM.with_schema(T::wire_name())
}
