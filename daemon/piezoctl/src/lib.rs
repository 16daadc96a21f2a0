//! piezoctl, the user's tool for piezod: the client side of a running
//! daemon's iceoryx2 services ([`client`]), virtual-time simulations that
//! drive piezod's own stations ([`sim`]), and the reports and plots of both
//! ([`report`]), and the replay of piezod's flight-recorder dumps ([`replay`]),
//! also from their MCAP export ([`blackbox_mcap`]).

pub mod blackbox_mcap;
pub mod client;
pub mod error;
pub mod replay;
pub mod report;
pub mod sim;
pub mod wave_file;

/// `println!` that drops a failed write instead of panicking: `piezoctl
/// record … | head`, a full disk or a closed terminal must not end a tool
/// in a panic (piezod's `console` does the same).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        piezod::console::line(&format!($($arg)*))
    };
}
