//! An EtherCAT subdevice emulator for piezod's tests and for trying the
//! EtherCAT path without hardware: the parts of an EtherCAT slave
//! controller a MainDevice touches ([`esc`]), the checks a terminal's
//! firmware makes on top of them ([`firmware`]), its CoE object dictionary
//! ([`coe`]) and the mailbox protocol that reaches it ([`mailbox`]), the
//! frame's pass along a line of them ([`segment`]), the foreign frames a
//! shared link carries ([`foreign`]), SII images ([`sii`]), the EK1100,
//! EL4134, EL5101 and EL3102 as their published maps describe them
//! ([`terminals`], each fact with its source) or as ESI files given at
//! test time describe them ([`esi`]), and the rig with the walking-piezo
//! simulator behind them ([`rig`]).
//!
//! Written from the public EtherCAT specification's register map and the
//! slave side's own code (ETG's Slave Stack Code for the firmware rules),
//! not from any MainDevice's code, so a test through it checks the
//! MainDevice's reading of the registers against an independent one.

pub mod coe;
pub mod esc;
pub mod esi;
pub mod firmware;
pub mod foreign;
pub mod mailbox;
pub mod rig;
pub mod segment;
pub mod sii;
pub mod terminals;

pub use foreign::ForeignFrames;
pub use rig::{Faults, Rig, RigParams, WireEvent, WireWhat};
pub use segment::{ETHERTYPE, NotEtherCat, Segment};
