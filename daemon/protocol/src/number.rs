//! Numbers as people read them in a 128-byte reason: `1e+12` not
//! `1000000000000`, `0.001` not `0.0010000000000000000208`, `NaN`, `inf`.

use std::fmt;

/// `value`, formatted in at most 12 characters with 6 significant digits:
/// plain notation between 10⁻³ and 10⁶, scientific beyond.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compact(pub f64);

impl fmt::Display for Compact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if !v.is_finite() || v == 0.0 {
            return write!(f, "{v}");
        }
        let magnitude = v.abs();
        if (1e-3..1e6).contains(&magnitude) {
            // Six significant digits, trailing zeros dropped.
            let decimals = (5 - magnitude.log10().floor() as i32).clamp(0, 8) as usize;
            let text = format!("{v:.decimals$}");
            let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
            write!(f, "{text}")
        } else {
            let text = format!("{v:.5e}");
            let (mantissa, exponent) = text.split_once('e').unwrap_or((&text, "0"));
            let mantissa =
                if mantissa.contains('.') { mantissa.trim_end_matches('0').trim_end_matches('.') } else { mantissa };
            write!(f, "{mantissa}e{exponent}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Compact;

    #[test]
    fn numbers_read_as_written() {
        let cases = [
            (1e12, "1e12"),
            (-1e15, "-1e15"),
            (1e308, "1e308"),
            (1.5e-9, "1.5e-9"),
            (0.001, "0.001"),
            (4001.0, "4001"),
            (2.8e-3, "0.0028"),
            (123456.7, "123457"),
            (-20.25, "-20.25"),
            (0.0, "0"),
            (f64::NAN, "NaN"),
            (f64::NEG_INFINITY, "-inf"),
            (i64::MAX as f64, "9.22337e18"),
        ];
        for (v, want) in cases {
            assert_eq!(Compact(v).to_string(), want, "{v}");
            assert!(Compact(v).to_string().len() <= 12);
        }
    }
}
