//! piezod and piezoctl: configuration, the runtime (RT loop, IIC learner,
//! supervisor), the iceoryx2 services, and the reports and plots of the tools.

pub mod alloc_counter;
pub mod config;
pub mod design_report;
pub mod iic_learner;
pub mod iic_simulate;
pub mod ipc;
pub mod plot;
pub mod runtime;
pub mod sim_report;
pub mod simulate;
