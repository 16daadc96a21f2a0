//! The EtherCAT backends of the walking piezo: the rig on a NIC (ethercrab
//! over a raw socket), and the same stack through the in-process emulator
//! with the profile's simulated stage behind its terminals — the EtherCAT
//! path for anyone without hardware, and for the tests. The nanopositioner
//! stays on its simulator: 20 kHz is below the 125 µs Beckhoff terminals
//! need.

mod emulated;

use hal_ethercat::{EthercatStage, Transport};
use sim_hal::NanopositionerSim;

pub use self::emulated::EmulatedWire;
use crate::assemble::Backend;
use crate::config::{Config, StageKind};
use crate::error::Error;

/// Where the EtherCAT rig's output range comes from, for messages.
const LIMITS_SOURCE: &str = "ethercat.dac (±full_scale_v × amplifier gain + offset, within the amplifier rails)";

fn no_nanopositioner() -> Error {
    Error::Invalid(
        "the nanopositioner runs at 20 kHz, below the 125 µs cycle EtherCAT terminals need: run it with --hal sim"
            .into(),
    )
}

/// A `Backend` for the walking piezo on EtherCAT: `$name`, with
/// `$transport` (an expression of `cfg`) carrying the frames.
macro_rules! ethercat_backend {
    ($(#[$doc:meta])* $ty:ident, $name:literal, harmless = $harmless:literal, |$cfg:ident| $transport:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy)]
        pub struct $ty;

        impl Backend for $ty {
            type Walking = EthercatStage;
            type Nanopositioner = NanopositionerSim;
            const NAME: &'static str = $name;
            const OVERRUNS_HARMLESS: bool = $harmless;

            fn walking(&self, $cfg: &Config) -> Result<EthercatStage, Error> {
                let transport = $transport;
                EthercatStage::open(&$cfg.ethercat, 1.0 / $cfg.rt_loop.sample_rate_hz, transport).map_err(Error::Setup)
            }

            fn nanopositioner(&self, _: &Config) -> Result<NanopositionerSim, Error> {
                Err(no_nanopositioner())
            }

            fn limits_source(&self, _: StageKind) -> &'static str {
                LIMITS_SOURCE
            }
        }
    };
}

ethercat_backend!(
    /// The rig on `ethercat.interface` (needs CAP_NET_RAW).
    Ethercat,
    "ethercat",
    harmless = false,
    |cfg| Transport::RawSocket
);

ethercat_backend!(
    /// ethercrab against the in-process emulator, the `[sim]` stage behind
    /// it. Overruns harm nothing: no hardware, and CI is no RT host.
    EthercatEmulated,
    "ethercat-emulated",
    harmless = true,
    |cfg| Transport::InProcess(Box::new(EmulatedWire::new(cfg)?))
);
