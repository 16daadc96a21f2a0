//! piezoctl, the user's tool for piezod: the client side of a running
//! daemon's iceoryx2 services ([`client`]), virtual-time simulations that
//! drive piezod's own stations ([`sim`]), and the reports and plots of both
//! ([`report`]).

pub mod client;
pub mod error;
pub mod report;
pub mod sim;
