//! The backend's error: a HAL kind and the site — which subdevice, what
//! was seen — fixed-size, so the RT thread can return it.

use hal::{ErrorKind, ErrorSite};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EcError {
    pub kind: ErrorKind,
    pub site: ErrorSite,
}

impl EcError {
    pub fn new(kind: ErrorKind, device: &'static str, what: &'static str, observed: Option<(i64, i64)>) -> Self {
        EcError { kind, site: ErrorSite { device, what, observed } }
    }
}

impl hal::Error for EcError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }

    fn site(&self) -> Option<ErrorSite> {
        Some(self.site)
    }
}

impl core::fmt::Display for EcError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.kind, self.site)
    }
}

/// Names of the rig's roles, as fault messages give them: `'static`
/// strings made once at bring-up (position and product are the profile's).
#[derive(Debug, Clone, Copy)]
pub struct Names {
    pub group: &'static str,
    pub dac: &'static str,
    pub encoder: &'static str,
    pub sensor: &'static str,
    pub dc_reference: &'static str,
}

/// A name made once at start-up and kept for the process's life (a fault
/// record holds `&'static str`).
pub fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}
