use super::FilterError;
use hal::DAC_CHANNELS;

/// The four leg voltages as a function of the leg angle α, tabulated over
/// one period and linearly interpolated.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct WaveformTable {
    /// `points + 1` rows; the last repeats the first so interpolation never wraps.
    rows: Vec<[f64; DAC_CHANNELS]>,
    limits_v: (f64, f64),
}

impl WaveformTable {
    /// The bytes a table of `points` allocates (one row repeated at the end).
    pub const fn bytes(points: usize) -> u64 {
        (points as u64 + 1) * (DAC_CHANNELS * size_of::<f64>()) as u64
    }

    /// The default quadrature set `V0 ± A sin α`, `V0 ± A cos α` (legs
    /// pairs {A, D} and {B, C} in antiphase).
    pub fn sinusoidal(
        offset_v: f64,
        amplitude_v: f64,
        points: usize,
        limits_v: (f64, f64),
    ) -> Result<Self, FilterError> {
        let rows = (0..points)
            .map(|i| {
                let a = 2.0 * std::f64::consts::PI * i as f64 / points as f64;
                let (s, c) = a.sin_cos();
                [
                    offset_v + amplitude_v * s,
                    offset_v - amplitude_v * s,
                    offset_v + amplitude_v * c,
                    offset_v - amplitude_v * c,
                ]
            })
            .collect();
        Self::from_rows(rows, limits_v)
    }

    /// A user-defined table: `rows[i]` holds the volts at `α = 2π i / rows.len()`.
    pub fn from_rows(mut rows: Vec<[f64; DAC_CHANNELS]>, limits_v: (f64, f64)) -> Result<Self, FilterError> {
        let invalid = |reason: String| FilterError::Invalid { what: "waveform table", reason };
        let (lo, hi) = limits_v;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(invalid(format!("voltage limits [{lo}, {hi}] V are not an interval")));
        }
        if rows.len() < 4 {
            return Err(invalid(format!("{} points are too few for one period", rows.len())));
        }
        if rows.iter().flatten().any(|v| !v.is_finite()) {
            return Err(invalid("table holds non-finite voltages".into()));
        }
        rows.push(rows[0]);
        Ok(Self { rows, limits_v })
    }

    pub fn limits_v(&self) -> (f64, f64) {
        self.limits_v
    }

    /// Volts at angle `alpha_rad`, hard-clamped to the limits.
    #[inline]
    pub fn volts(&self, alpha_rad: f64) -> [f64; DAC_CHANNELS] {
        let points = self.rows.len() - 1;
        // A non-finite angle gives the rest row rather than NaN volts.
        let alpha_rad = if alpha_rad.is_finite() { alpha_rad } else { 0.0 };
        let phase = alpha_rad.rem_euclid(2.0 * std::f64::consts::PI) / (2.0 * std::f64::consts::PI);
        let x = phase * points as f64;
        // `min` guards the rounding case phase·points == points.
        let i = (x as usize).min(points - 1);
        let t = x - i as f64;
        let (lo, hi) = self.limits_v;
        let (a, b) = (&self.rows[i], &self.rows[i + 1]);
        let mut out = [0.0; DAC_CHANNELS];
        for c in 0..DAC_CHANNELS {
            out[c] = (a[c] + t * (b[c] - a[c])).clamp(lo, hi);
        }
        out
    }

    /// The volts with every leg at rest (the table's first row, α = 0).
    pub fn rest_volts(&self) -> [f64; DAC_CHANNELS] {
        self.volts(0.0)
    }
}

/// The walking piezo actuator as the controller drives it: the control
/// signal is the leg frequency `u = f_α` (Hz), which integrates to the leg
/// angle, `α += 2π u Ts`; the waveform table turns α into four volts.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LegActuator {
    alpha_rad: f64,
    ts_s: f64,
    table: WaveformTable,
}

impl LegActuator {
    pub fn new(table: WaveformTable, ts_s: f64) -> Result<Self, FilterError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(FilterError::Invalid {
                what: "leg actuator",
                reason: format!("sample time {ts_s} s must be > 0"),
            });
        }
        Ok(Self { alpha_rad: 0.0, ts_s, table })
    }

    pub fn alpha_rad(&self) -> f64 {
        self.alpha_rad
    }

    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    pub fn table(&self) -> &WaveformTable {
        &self.table
    }

    /// Advances α by one sample at leg frequency `u_hz` and returns the volts.
    /// A non-finite `u_hz` holds α where it is.
    #[inline]
    pub fn step(&mut self, u_hz: f64) -> [f64; DAC_CHANNELS] {
        let next = self.alpha_rad + 2.0 * std::f64::consts::PI * u_hz * self.ts_s;
        if next.is_finite() {
            self.alpha_rad = next;
        }
        self.table.volts(self.alpha_rad)
    }

    pub fn reset(&mut self) {
        self.alpha_rad = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> WaveformTable {
        WaveformTable::sinusoidal(50.0, 40.0, 1024, (0.0, 100.0)).unwrap()
    }

    #[test]
    fn interpolated_table_follows_the_sinusoids() {
        let t = table();
        for i in 0..1000 {
            let a = i as f64 * 0.0377 - 7.0;
            let v = t.volts(a);
            assert!((v[0] - (50.0 + 40.0 * a.sin())).abs() < 1e-3, "{a}");
            assert!((v[3] - (50.0 - 40.0 * a.cos())).abs() < 1e-3, "{a}");
        }
    }

    #[test]
    fn volts_are_clamped_and_nan_is_safe() {
        let t = WaveformTable::sinusoidal(50.0, 80.0, 64, (0.0, 100.0)).unwrap();
        for i in 0..200 {
            for v in t.volts(i as f64 * 0.1) {
                assert!((0.0..=100.0).contains(&v));
            }
        }
        assert_eq!(t.volts(f64::NAN), t.volts(0.0));
    }

    #[test]
    fn leg_frequency_integrates_to_alpha() {
        let mut act = LegActuator::new(table(), 1.0 / 4000.0).unwrap();
        for _ in 0..4000 {
            act.step(2.0);
        }
        assert!((act.alpha_rad() - 4.0 * std::f64::consts::PI).abs() < 1e-9);
        act.step(f64::NAN);
        assert!(act.alpha_rad().is_finite());
    }

    #[test]
    fn rejects_bad_tables() {
        assert!(WaveformTable::sinusoidal(0.0, 1.0, 2, (0.0, 1.0)).is_err());
        assert!(WaveformTable::sinusoidal(0.0, 1.0, 64, (1.0, 0.0)).is_err());
        assert!(WaveformTable::sinusoidal(f64::NAN, 1.0, 64, (0.0, 1.0)).is_err());
    }
}
