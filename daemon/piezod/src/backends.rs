//! The one place a profile's backend is chosen: its stage and `hal`
//! decide which device is opened, and a [`StageJob`] (run it, check it) is
//! done with it. The profile's check refused a pair that cannot run.

use crate::assemble::{OpensNanopositioner, OpensWalking, Simulator};
use crate::config::{HalBackend, NanopositionerProfile, Profile, WalkingProfile};
use crate::error::Error;
use crate::ethercat::{Emulator, Ethercat, Rig};

/// What is done with a profile's stage and its backend; written once,
/// generic over the backend.
pub trait StageJob {
    type Output;
    fn walking<B: OpensWalking>(self, p: &WalkingProfile, backend: &B) -> Result<Self::Output, Error>;
    fn nanopositioner<B: OpensNanopositioner>(
        self,
        p: &NanopositionerProfile,
        backend: &B,
    ) -> Result<Self::Output, Error>;
}

/// What an EtherCAT profile opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nic {
    /// The rig on `ethercat.interface`.
    Open,
    /// The emulated rig, with the same terminal map and ranges, without
    /// opening the NIC (`check-config`).
    Emulate,
}

/// Does `job` with `profile`'s stage on the backend its `hal` names.
pub fn with_backend<J: StageJob>(profile: &Profile, nic: Nic, job: J) -> Result<J::Output, Error> {
    match profile {
        Profile::WalkingPiezo(p) => match (p.hal, nic) {
            (HalBackend::Sim, _) => job.walking(p, &Simulator),
            (HalBackend::Ethercat, Nic::Open) => job.walking(p, &Ethercat::<Rig>::new()),
            (HalBackend::Ethercat, Nic::Emulate) | (HalBackend::EthercatEmulated, _) => {
                job.walking(p, &Ethercat::<Emulator>::new())
            }
        },
        Profile::Nanopositioner(p) => job.nanopositioner(p, &Simulator),
    }
}
