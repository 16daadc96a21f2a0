//! piezod and piezoctl: configuration, reports and plots shared by both
//! binaries. The real-time loop and the IPC services land in later modules.

pub mod alloc_counter;
pub mod config;
pub mod design_report;
pub mod iic_simulate;
pub mod ipc;
pub mod plot;
pub mod runtime;
pub mod sim_report;
pub mod simulate;
