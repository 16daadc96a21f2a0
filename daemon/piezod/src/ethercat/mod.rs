//! The EtherCAT backends of the walking piezo: the rig on a NIC (ethercrab
//! over a raw socket), and the same stack through the in-process emulator
//! with the profile's simulated stage behind its terminals — the EtherCAT
//! path for anyone without hardware, and for the tests. One backend,
//! [`Ethercat`], generic over the [`Carrier`] of its frames (not
//! `hal_ethercat::Wire`, the in-process link the emulator plugs into); and
//! [`probe`], the `piezod probe` command. The nanopositioner stays on its
//! simulator: a 50 µs cycle takes oversampling terminals and more than
//! ethercrab 0.7 gives (hal/ethercat/README.md, "20 kHz on fast terminals").

mod emulated;
pub mod probe;

use std::marker::PhantomData;

use hal_ethercat::{EthercatStage, Transport};

pub use self::emulated::EmulatedWire;
use crate::assemble::{Backend, OpensWalking};
use crate::config::WalkingProfile;
use crate::error::Error;

/// Where the EtherCAT rig's output range comes from, for messages.
const LIMITS_SOURCE: &str = "ethercat.dac (±full_scale_v × amplifier gain + offset, within the amplifier rails)";

/// What carries an EtherCAT backend's frames: the one thing in which the
/// rig and its emulation differ.
pub trait Carrier {
    /// Names the backend in reports and logs.
    const NAME: &'static str;
    /// As [`Backend::OVERRUNS_HARMLESS`].
    const OVERRUNS_HARMLESS: bool;
    /// The transport for the profile `p`.
    fn transport(p: &WalkingProfile) -> Result<Transport, Error>;
}

/// The rig on `ethercat.interface` (needs CAP_NET_RAW).
#[derive(Debug, Clone, Copy)]
pub struct Rig;

impl Carrier for Rig {
    const NAME: &'static str = "ethercat";
    const OVERRUNS_HARMLESS: bool = false;

    fn transport(_: &WalkingProfile) -> Result<Transport, Error> {
        Ok(Transport::RawSocket)
    }
}

/// The in-process emulator, the `[sim]` stage behind it. Overruns harm
/// nothing: no hardware, and CI is no RT host.
#[derive(Debug, Clone, Copy)]
pub struct Emulator;

impl Carrier for Emulator {
    const NAME: &'static str = "ethercat-emulated";
    const OVERRUNS_HARMLESS: bool = true;

    fn transport(p: &WalkingProfile) -> Result<Transport, Error> {
        Ok(Transport::InProcess(Box::new(EmulatedWire::new(p)?)))
    }
}

/// The walking piezo on EtherCAT, its frames carried by `C`.
#[derive(Debug, Clone, Copy)]
pub struct Ethercat<C>(PhantomData<C>);

impl<C> Ethercat<C> {
    pub const fn new() -> Self {
        Self(PhantomData)
    }
}

impl<C> Default for Ethercat<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<C: Carrier> Backend for Ethercat<C> {
    const NAME: &'static str = C::NAME;
    const OVERRUNS_HARMLESS: bool = C::OVERRUNS_HARMLESS;
}

/// The walking piezo's rig: the only stage on EtherCAT (the profile rule
/// `rules::backend_drives_the_nanopositioner` refuses the nanopositioner there).
impl<C: Carrier> OpensWalking for Ethercat<C> {
    type Walking = EthercatStage;

    fn walking(&self, p: &WalkingProfile) -> Result<EthercatStage, Error> {
        let transport = C::transport(p)?;
        EthercatStage::open(&p.ethercat, p.common.rate.period_s(), transport).map_err(Error::Setup)
    }

    fn walking_limits(&self) -> &'static str {
        LIMITS_SOURCE
    }
}
