//! The mathematics of piezod, in three modules.
//!
//! * [`rt`] — run-time types (`Fir`, `Sos`, `StateSpace`, `DelayLine`, `Pi`,
//!   the repetitive controller, the walking-piezo controller). Each is sized
//!   at construction; its `step` neither allocates nor panics, so it may run
//!   on the real-time thread.
//! * [`design`] — design-time functions (continuous and discrete models,
//!   discretisation, frequency responses, ZPETC, FIR design, the DVRC
//!   stability criterion (8)). They may allocate, return `Result`, and
//!   produce the run-time types.
//! * [`iic`] — robust IIC: the per-sample trial (`IicTrial`, run-time rules)
//!   and the between-trial update, identification and tuner (design rules).

pub mod design;
pub mod iic;
pub mod rt;

pub use nalgebra::Complex;
/// Complex numbers used throughout frequency-domain work.
pub type C64 = Complex<f64>;

/// Root mean square (0 for no samples). Allocation-free.
pub fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt()
}
