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

/// The variant of `all` whose `name` is `s`, or an error listing the names
/// (`unknown {what} 's': expected a, b or c`): the `FromStr` of the
/// profile's named enums.
pub fn parse_named<T: Copy>(s: &str, all: &[T], name: fn(T) -> &'static str, what: &str) -> Result<T, String> {
    all.iter().copied().find(|&v| name(v) == s).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|&v| name(v)).collect();
        let expected = match names.split_last() {
            Some((last, [])) => (*last).to_string(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        };
        format!("unknown {what} '{s}': expected {expected}")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_named_finds_a_name_and_lists_them_all_otherwise() {
        let name = |v: u8| ["a", "bb", "c"][v as usize];
        assert_eq!(parse_named("bb", &[0, 1, 2], name, "letter"), Ok(1));
        assert_eq!(parse_named("d", &[0, 1, 2], name, "letter"), Err("unknown letter 'd': expected a, bb or c".into()));
        assert_eq!(parse_named("d", &[0, 1], name, "letter"), Err("unknown letter 'd': expected a or bb".into()));
    }
}
