//! piezod, the real-time control daemon. From the bottom up:
//! - [`rt`]: the RT thread's loop and what it shares (imports nothing above it);
//! - [`stations`]: the walking piezo's and the nanopositioner's control
//!   cycles, generic over the HAL, with what validates their changes;
//! - [`config`]: the TOML profile; [`assemble`]: profile + backend → stations;
//!   [`check_report`]: what `check-config` prints;
//! - [`server`]: the iceoryx2 services; [`logging`]: `tracing` and the RT records;
//! - [`blackbox`]: the flight recorder's writer, its dumps, and replay;
//! - [`supervisor`]: the composition root that runs it all.

pub mod assemble;
pub mod backends;
pub mod blackbox;
pub mod check_report;
pub mod config;
pub mod console;
pub mod design_report;
pub mod error;
pub mod ethercat;
pub mod logging;
pub mod rt;
pub mod server;
pub mod stations;
pub mod supervisor;
