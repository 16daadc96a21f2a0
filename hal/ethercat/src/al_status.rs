//! Why a terminal is out of OP, in words: its AL status code (ESC register
//! 0x0134, ETG.1000.6 table 11) with ethercrab's text for it. The texts are
//! made once per process, before the first exchange, as `'static` strings,
//! so the RT thread puts one in a fault without allocating.

use std::sync::OnceLock;

use ethercrab::{AlStatusCode, EtherCrabWireRead};

use crate::error::leak;

/// ETG.1000.6's codes all lie below this; above are the vendors'.
const STANDARD_CODES: u16 = 0x0100;

/// Out of OP, the code unread (no reply to its read).
pub(crate) const UNREAD: &str = "left OP (its AL status code could not be read); AL state";
/// Out of OP with a vendor's code (ESC register 0x0134 holds it).
const VENDOR: &str = "left OP with a vendor-specific AL status code (ESC register 0x0134); AL state";

/// "left OP" with each standard code's text, indexed by code.
fn texts() -> &'static [&'static str] {
    static TEXTS: OnceLock<Vec<&'static str>> = OnceLock::new();
    TEXTS.get_or_init(|| {
        (0..STANDARD_CODES)
            .map(|c| match AlStatusCode::unpack_from_slice(&c.to_le_bytes()) {
                Ok(code) => leak(format!("left OP with AL status code {code}; AL state")),
                Err(_) => VENDOR,
            })
            .collect()
    })
}

/// Makes the texts (bring-up, off the RT thread).
pub(crate) fn prepare() {
    texts();
}

/// `code` and its text, for messages off the RT thread.
pub(crate) fn describe(code: u16) -> String {
    match AlStatusCode::unpack_from_slice(&code.to_le_bytes()) {
        Ok(c) if code < STANDARD_CODES => format!("AL status code {c}"),
        _ => format!("vendor-specific AL status code {code:#06x}"),
    }
}

/// "left OP" with the text of `code`.
pub(crate) fn left_op(code: u16) -> &'static str {
    texts().get(usize::from(code)).copied().unwrap_or(VENDOR)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_standard_code_is_named_and_a_vendors_is_said_to_be_one() {
        assert_eq!(left_op(0x001B), "left OP with AL status code 0x001b: Sync manager watchdog; AL state");
        assert!(left_op(0x001F).contains("0x001f: Invalid Watchdog Configuration"), "{}", left_op(0x001F));
        assert!(left_op(0x002C).contains("0x002c: Fatal Sync Error"), "{}", left_op(0x002C));
        assert_eq!(left_op(0x8001), VENDOR);
    }
}
