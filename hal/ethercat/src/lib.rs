//! piezod's EtherCAT backend on ethercrab: the walking piezo's rig (EK1100
//! coupler, EL4134 four-channel ±10 V outputs into the piezo amplifier,
//! EL5101 incremental encoder, EL3102 ±10 V input for the capacitive
//! sensor) behind the HAL traits, synchronised by distributed clocks.
//!
//! - [`config`]: the profile's `[ethercat]` section (terminal map, scaling).
//! - [`objects`]: process data by object — PDO assignment and mappings
//!   read over CoE, start-up lists written and read back; `terminals`:
//!   what piezod asks of the EL4134, EL5101 and EL3102 by object;
//!   `layout`: where each cycle finds its values.
//! - [`stage`]: the per-cycle exchange with its checks; `bringup`: the
//!   segment to SAFE-OP with OP requested (`open`), OP on the RT thread
//!   (`start`), and `probe`; `watchdog`: the SM watchdog set before SAFE-OP;
//!   `dc`: each terminal's DC mode, and the clocks settled before SYNC0.
//! - [`link`]: in-process ([`Wire`], for the emulator) or raw-socket frames
//!   (`socket`: AF_PACKET; the RT thread sends and polls for the reply itself).
//! - [`replay`]: a pcapng capture of a segment as a [`Wire`], to replay a
//!   recorded bring-up against this build.
//! - [`error`]: errors that name the subdevice.
//! - `frames`: which received frames reach ethercrab (replies to ours only).

mod al_status;
mod bringup;
mod checks;
pub mod config;
mod dc;
pub mod error;
mod frames;
mod layout;
pub mod link;
pub mod objects;
pub mod replay;
pub mod sii;
mod socket;
pub mod stage;
mod terminals;
mod watchdog;

pub use bringup::{CoeView, Failure, Found, RoundTrips, probe};
pub use config::EthercatConfig;
pub use error::EcError;
pub use link::{Transport, Wire};
pub use stage::EthercatStage;
