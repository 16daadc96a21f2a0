use super::{Biquad, DelayLine, FilterError, Fir, Sos, asymmetric_tap};

/// Most memory loops a high-order repetitive controller may have.
pub const MAX_ORDER: usize = 4;
/// Most taps of a Q filter handed to a running controller.
pub const MAX_Q_TAPS: usize = 255;
/// Most sections of a learning filter handed to a running controller.
pub const MAX_LEARNING_SECTIONS: usize = 16;

/// Q taps in fixed storage, so that a change carrying them can cross to
/// the RT thread and be dropped there without touching the heap.
pub type QTaps = heapless::Vec<f64, MAX_Q_TAPS>;

/// A learning filter L as second-order sections in fixed storage (see [`QTaps`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearningFilter {
    pub gain: f64,
    pub sections: heapless::Vec<Biquad, MAX_LEARNING_SECTIONS>,
    /// Samples the filter runs in the shadow of the old one before it takes
    /// over: by then its start from rest has decayed (its slowest pole).
    pub settle_samples: usize,
}

impl LearningFilter {
    pub fn from_sos(sos: &Sos, settle_samples: usize) -> Result<Self, FilterError> {
        let sections = heapless::Vec::from_slice(sos.sections()).map_err(|_| FilterError::Invalid {
            what: "learning filter",
            reason: format!("{} sections, at most {MAX_LEARNING_SECTIONS}", sos.sections().len()),
        })?;
        Ok(Self { gain: sos.gain(), sections, settle_samples })
    }
}

/// Where the learning filter L sits in the memory loop; both realise the
/// same `M(z)` of eq. (1) for a fixed N and differ in what the memory holds
/// and which filter comes last before the output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearningPosition {
    /// As printed in Fig. 1: L filters the error in front of the memory,
    /// Q filters what enters it, the output is read from it. Q is the last
    /// filter: the RC output is low-passed, so L's high-frequency gain on
    /// the measurement noise never reaches u and α, and the raw N(α) stays
    /// as clean as the stage's own period: the realisation to use with the
    /// raw N of eqs. (6)–(7).
    BeforeMemory,
    /// L after the memory: the memory holds a signal of the size of the
    /// error, which reads at a varying (interpolated) position disturb
    /// least; L's output is the RC output, with L's high-frequency gain on
    /// the noise Q let through, which reaches u and α. With a tracked N it
    /// is the closest to the noise floor; with the raw N that gain closes
    /// a fast loop through α and N (docs/results.md: DVRC realisations).
    #[default]
    AfterMemory,
}

impl LearningPosition {
    pub fn name(self) -> &'static str {
        match self {
            LearningPosition::BeforeMemory => "before-memory",
            LearningPosition::AfterMemory => "after-memory",
        }
    }
}

impl core::str::FromStr for LearningPosition {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let all = [LearningPosition::BeforeMemory, LearningPosition::AfterMemory];
        crate::parse_named(s, &all, LearningPosition::name, "learning filter position")
    }
}

/// Why the supervisor took the repetitive controller out of the loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum RcTrip {
    /// The memory-loop output exceeded its bound (value in nm).
    MemoryBound { value_nm: f64, bound_nm: f64 },
    /// The memory loop produced NaN or infinity.
    NonFinite,
}

impl core::fmt::Display for RcTrip {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RcTrip::MemoryBound { value_nm, bound_nm } => write!(
                f,
                "memory-loop output {value_nm:.1} nm exceeded its bound {bound_nm:.1} nm: the learning diverges, RC faded out and reset"
            ),
            RcTrip::NonFinite => write!(f, "memory-loop signal became non-finite: RC switched off and reset"),
        }
    }
}

/// State of the repetitive controller as the supervisor sees it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum RcState {
    Active,
    /// Fading out after a trip; `remaining` samples until off.
    FadingOut {
        remaining: usize,
    },
    /// Off after a trip, state reset; [`RepetitiveController::rearm`] restarts it.
    Off,
}

/// The plug-in repetitive controller `M(z, α)` of Fig. 1, generalised to
/// high order:
///
/// `M = L W Q z^{−(N − q_d − l_d)} / (1 − Q W z^{−(N − q_d)})`,
/// `W = Σ wᵢ z^{−(i−1)N}` (`W = 1`: eq. (1); `W = 2 − z^{−N}`: M_HO).
///
/// Both realisations read the memory at `D_k = N_k − l_d − q_d` (and, for
/// W, whole periods further back), so the delays of L and Q are compensated
/// inside the memory loop and the loop delay is exactly `N_k`:
/// - [`LearningPosition::BeforeMemory`] (Fig. 1 as printed): the output is
///   `w_k = Σ wᵢ q_{k−D_k−(i−1)N_k}`, and the memory stores
///   `q_k = Q(L e + v)_k` with `v_k = w_{k−l_d}`, what the loop fed back.
/// - [`LearningPosition::AfterMemory`]: the memory stores
///   `m_k = e_k + q_{k−l_d}`, `q_k = Q(Σ wᵢ m_{k−D_k−(i−1)N_k})`, and the
///   output is `w_k = L(q)_k`.
///
/// `N_k` may change every sample (DVRC); reading the memory at a varying
/// position is the varying-delay block `v_k = q_{k−N_k}` of Fig. 2.
///
/// A supervisor watches the output `w`: beyond `bound_nm` it fades out linearly
/// over `fade_samples` and the state resets; a non-finite value switches it
/// off at once. The trip reason is kept for the user (sim-hal/MODELLING.md: criterion (8)
/// treats N as exogenous, the closed loop need not obey it).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RepetitiveController {
    learning: Sos,
    /// A staged L, fed the same input as `learning` until it has settled.
    shadow: Sos,
    shadow_remaining: Option<usize>,
    /// Set in the sample the staged L took over.
    switched: bool,
    q: Fir,
    preview_samples: usize,
    q_delay_samples: usize,
    weights: [f64; MAX_ORDER],
    order: usize,
    position: LearningPosition,
    memory: DelayLine,
    /// The last `l_d` samples of what the loop fed back: `q` after the
    /// memory, `w` before it.
    recent: DelayLine,
    bound_nm: f64,
    fade_samples: usize,
    state: RcState,
    trip: Option<RcTrip>,
}

impl RepetitiveController {
    /// The bytes [`new`](Self::new) allocates for `order` weights, delays up
    /// to `max_delay_samples`, `q_taps` taps of Q and a preview of
    /// `preview_samples`: the memory of `order` periods, Q, the recent samples
    /// (L's few sections are left out).
    pub const fn bytes(order: usize, max_delay_samples: usize, q_taps: usize, preview_samples: usize) -> u64 {
        DelayLine::bytes(order * max_delay_samples) + DelayLine::bytes(preview_samples) + Fir::bytes(q_taps)
    }

    /// `weights` is W (`[1.0]` standard, `[2.0, −1.0]` second order);
    /// `max_delay_samples` sizes the memory for delays up to that value.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        position: LearningPosition,
        learning: Sos,
        preview_samples: usize,
        q_taps: &[f64],
        weights: &[f64],
        max_delay_samples: usize,
        bound_nm: f64,
        fade_samples: usize,
    ) -> Result<Self, FilterError> {
        let invalid = |reason: String| FilterError::Invalid { what: "repetitive controller", reason };
        let q = Fir::new(q_taps)?;
        let q_delay_samples = q
            .linear_phase_delay_samples()
            .filter(|d| d.fract() == 0.0)
            .ok_or_else(|| invalid("Q must be linear phase with an odd tap count (whole-sample delay)".into()))?
            as usize;
        if weights.is_empty() || weights.len() > MAX_ORDER || weights.iter().any(|w| !w.is_finite()) {
            return Err(invalid(format!("W needs 1 to {MAX_ORDER} finite weights, got {weights:?}")));
        }
        if !(bound_nm.is_finite() && bound_nm > 0.0) {
            return Err(invalid(format!("memory bound {bound_nm} nm must be finite and > 0")));
        }
        if max_delay_samples <= preview_samples + q_delay_samples {
            return Err(invalid(format!(
                "maximum delay {max_delay_samples} must exceed l_d + q_d = {}",
                preview_samples + q_delay_samples
            )));
        }
        let mut w = [0.0; MAX_ORDER];
        w[..weights.len()].copy_from_slice(weights);
        let capacity = weights.len() * max_delay_samples;
        Ok(Self {
            shadow: learning.clone(),
            shadow_remaining: None,
            switched: false,
            learning,
            q,
            preview_samples,
            q_delay_samples,
            weights: w,
            order: weights.len(),
            position,
            memory: DelayLine::new(0, capacity)?,
            recent: DelayLine::new(preview_samples, preview_samples)?,
            bound_nm,
            fade_samples,
            state: RcState::Active,
            trip: None,
        })
    }

    /// Smallest delay N the memory loop can realise: `l_d + q_d + 1`.
    pub fn min_delay_samples(&self) -> usize {
        self.preview_samples + self.q_delay_samples + 1
    }

    /// Largest delay N the memory holds.
    pub fn max_delay_samples(&self) -> usize {
        self.memory.max_delay_samples() / self.order
    }

    pub fn state(&self) -> RcState {
        self.state
    }

    /// Why the supervisor last tripped, if it did.
    pub fn trip(&self) -> Option<RcTrip> {
        self.trip
    }

    pub fn q_taps(&self) -> &[f64] {
        self.q.taps()
    }

    pub fn learning(&self) -> &Sos {
        &self.learning
    }

    pub fn position(&self) -> LearningPosition {
        self.position
    }

    /// A new Q, same tap count and linear phase (so q_d, the delay the
    /// memory loop compensates, is unchanged). The memory keeps what it
    /// learned, which the next Q simply filters on.
    /// Allocation-free; on `Err` nothing changed.
    pub fn set_q_taps(&mut self, taps: &[f64]) -> Result<(), &'static str> {
        if asymmetric_tap(taps).is_some() {
            return Err("Q must be linear phase (symmetric taps)");
        }
        self.q.set_taps(taps)
    }

    /// Stages a new L (the running one's section count and preview l_d):
    /// it runs from rest beside the old one for `l.settle_samples`, then
    /// takes over — swapping coefficients under a running state would kick
    /// the output by L's large high-frequency gain. The shadow sees L's
    /// input, so it takes over where a filter running all along would be.
    /// Allocation-free; on `Err` nothing changed.
    pub fn stage_learning(&mut self, l: &LearningFilter) -> Result<(), &'static str> {
        self.shadow.set_coefficients(l.gain, &l.sections)?;
        self.shadow.reset();
        self.shadow_remaining = Some(l.settle_samples);
        Ok(())
    }

    /// Whether a staged L waits to take over.
    pub fn learning_staged(&self) -> bool {
        self.shadow_remaining.is_some()
    }

    /// True once after the step at whose end a staged L took over: the
    /// next step is the first with the new L.
    pub fn take_switched(&mut self) -> bool {
        core::mem::take(&mut self.switched)
    }

    /// The staged L takes over now (both filters are at rest, or the
    /// shadow has settled).
    fn switch_learning(&mut self) {
        core::mem::swap(&mut self.learning, &mut self.shadow);
        self.shadow_remaining = None;
        self.switched = true;
    }

    /// Clears all learned state (memory, L, Q), keeps the trip record.
    pub fn reset(&mut self) {
        if self.learning_staged() {
            self.switch_learning();
        }
        self.learning.reset();
        self.q.reset();
        self.memory.reset();
        self.recent.reset();
    }

    /// Off by request (no trip recorded); [`rearm`](Self::rearm) restarts it.
    pub fn disable(&mut self) {
        self.reset();
        self.state = RcState::Off;
    }

    /// Back to `Active` with a clean state after a trip.
    pub fn rearm(&mut self) {
        self.reset();
        self.state = RcState::Active;
    }

    /// One sample: tracking error in, RC output `w` out (added to the error
    /// before the feedback controller). `delay_samples` is N for this sample,
    /// whole or fractional (read between two samples, `rt::DelayResolution`;
    /// `None` while α has not yet covered one period: output 0). Delays are
    /// clamped into what the memory can realise. O(taps), no allocation.
    #[inline]
    pub fn step(&mut self, e: f64, delay_samples: Option<f64>) -> f64 {
        if self.state == RcState::Off {
            if self.learning_staged() {
                self.switch_learning();
            }
            return 0.0;
        }
        // The read comes first: it takes the sample stored D ≥ 1 steps ago,
        // before this step stores its own (so "D ago" is `delayed(D − 1)`).
        // A non-finite N (no estimator produces one) reads nothing rather
        // than an index computed from NaN.
        let read = match delay_samples.filter(|n| n.is_finite()) {
            None => 0.0,
            Some(n) => {
                let n = n.clamp(self.min_delay_samples() as f64, self.max_delay_samples() as f64);
                let d = n - (self.preview_samples + self.q_delay_samples) as f64;
                let mut read = 0.0;
                for (i, w) in self.weights[..self.order].iter().enumerate() {
                    read += w * self.read_memory(d + i as f64 * n);
                }
                read
            }
        };
        let (stored, w, l_input) = match self.position {
            LearningPosition::BeforeMemory => {
                self.recent.push(read);
                let fed_back = self.recent.delayed(self.preview_samples);
                let q = self.q.step(self.learning.step(e) + fed_back);
                self.memory.push(q);
                (q, read, e)
            }
            LearningPosition::AfterMemory => {
                let q = self.q.step(read);
                self.recent.push(q);
                let m = e + self.recent.delayed(self.preview_samples);
                self.memory.push(m);
                (m, self.learning.step(q), q)
            }
        };
        if let Some(n) = self.shadow_remaining {
            // The shadow sees L's input too, so from the next sample on it
            // carries on exactly where a filter running all along would be.
            self.shadow.step(l_input);
            if n <= 1 {
                self.switch_learning();
            } else {
                self.shadow_remaining = Some(n - 1);
            }
        }
        self.supervise(stored, w)
    }

    /// The memory `d ≥ 1` samples ago, linearly interpolated between whole
    /// samples (a whole `d` reads one sample exactly).
    #[inline]
    fn read_memory(&self, d: f64) -> f64 {
        let whole = d.floor();
        let fraction = d - whole;
        let newer = self.memory.delayed(whole as usize - 1);
        if fraction == 0.0 { newer } else { newer + fraction * (self.memory.delayed(whole as usize) - newer) }
    }

    /// Applies the fade gain and trips on divergence.
    #[inline]
    fn supervise(&mut self, m: f64, loop_out: f64) -> f64 {
        if !(m.is_finite() && loop_out.is_finite()) {
            self.trip_now(RcTrip::NonFinite);
            return 0.0;
        }
        match self.state {
            RcState::Active if loop_out.abs() > self.bound_nm => {
                self.trip = Some(RcTrip::MemoryBound { value_nm: loop_out.abs(), bound_nm: self.bound_nm });
                self.state = RcState::FadingOut { remaining: self.fade_samples };
                self.fade(loop_out)
            }
            RcState::Active => loop_out,
            RcState::FadingOut { .. } => self.fade(loop_out),
            RcState::Off => 0.0,
        }
    }

    fn fade(&mut self, loop_out: f64) -> f64 {
        let RcState::FadingOut { remaining } = self.state else {
            return 0.0;
        };
        if remaining == 0 {
            self.reset();
            self.state = RcState::Off;
            return 0.0;
        }
        self.state = RcState::FadingOut { remaining: remaining - 1 };
        loop_out * remaining as f64 / (self.fade_samples as f64 + 1.0)
    }

    fn trip_now(&mut self, why: RcTrip) {
        self.trip = Some(why);
        self.reset();
        self.state = RcState::Off;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::Biquad;

    fn identity_sos() -> Sos {
        Sos::new(1.0, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: 0.0 }]).unwrap()
    }

    const POSITIONS: [LearningPosition; 2] = [LearningPosition::BeforeMemory, LearningPosition::AfterMemory];

    fn rc_at(position: LearningPosition, weights: &[f64], bound: f64) -> RepetitiveController {
        RepetitiveController::new(position, identity_sos(), 0, &[1.0], weights, 100, bound, 10).unwrap()
    }

    fn rc(weights: &[f64], bound: f64) -> RepetitiveController {
        rc_at(LearningPosition::default(), weights, bound)
    }

    #[test]
    fn standard_memory_loop_accumulates_each_period() {
        // L = Q = 1, l_d = q_d = 0: w_k = a_{k−N}, a_k = e_k + w_k, so with a
        // constant error the output grows by e every N samples.
        for position in POSITIONS {
            let mut m = rc_at(position, &[1.0], 1e9);
            let n = 10;
            let mut w = 0.0;
            for _ in 0..(3 * n) {
                w = m.step(1.0, Some(n as f64));
            }
            assert_eq!(w, 2.0, "{position:?}: after three periods the output holds two periods of learning");
        }
    }

    #[test]
    fn high_order_weights_extrapolate() {
        // W = 2 − z^{−N}: w_k = 2 a_{k−N} − a_{k−2N}.
        for position in POSITIONS {
            let mut m = rc_at(position, &[2.0, -1.0], 1e9);
            let mut outs = Vec::new();
            for k in 0..40 {
                outs.push(m.step(if k < 5 { 1.0 } else { 0.0 }, Some(10.0)));
            }
            assert_eq!(outs[10], 2.0, "{position:?}");
            assert_eq!(outs[20], 3.0, "{position:?}: 2·a[k−10] − a[k−20] = 2·2 − 1");
        }
    }

    #[test]
    fn a_fractional_delay_reads_between_two_samples() {
        // N = 10.5, L = Q = 1: a unit impulse comes back split over the
        // samples 10 and 11, and a whole N = 10 brings it back at 10 alone.
        for position in POSITIONS {
            let mut m = rc_at(position, &[1.0], 1e9);
            let outs: Vec<f64> = (0..13).map(|k| m.step(if k == 0 { 1.0 } else { 0.0 }, Some(10.5))).collect();
            assert_eq!(&outs[9..13], &[0.0, 0.5, 0.5, 0.0], "{position:?}");
            let mut m = rc_at(position, &[1.0], 1e9);
            let outs: Vec<f64> = (0..12).map(|k| m.step(if k == 0 { 1.0 } else { 0.0 }, Some(10.0))).collect();
            assert_eq!(&outs[9..12], &[0.0, 1.0, 0.0], "{position:?}");
        }
    }

    #[test]
    fn a_non_finite_delay_reads_nothing() {
        for position in POSITIONS {
            let mut m = rc_at(position, &[1.0], 1e9);
            for _ in 0..30 {
                assert_eq!(m.step(1.0, Some(f64::NAN)), 0.0, "{position:?}");
                assert_eq!(m.step(1.0, Some(f64::INFINITY)), 0.0, "{position:?}");
            }
            assert_eq!(m.state(), RcState::Active);
        }
    }

    #[test]
    fn no_output_while_warming_up() {
        let mut m = rc(&[1.0], 1e9);
        for _ in 0..50 {
            assert_eq!(m.step(1.0, None), 0.0);
        }
    }

    #[test]
    fn supervisor_fades_out_on_growth_and_resets() {
        let mut m = rc(&[1.0], 5.0);
        let mut outs = Vec::new();
        for _ in 0..200 {
            outs.push(m.step(1.0, Some(10.0)));
        }
        assert!(matches!(m.trip(), Some(RcTrip::MemoryBound { .. })));
        assert_eq!(m.state(), RcState::Off);
        assert!(outs.iter().all(|w| w.abs() <= 5.0 + 1.0));
        assert_eq!(*outs.last().unwrap(), 0.0);
        m.rearm();
        assert_eq!(m.state(), RcState::Active);
    }

    #[test]
    fn supervisor_switches_off_on_nan() {
        let mut m = rc(&[1.0], 5.0);
        m.step(f64::NAN, Some(10.0));
        assert_eq!(m.trip(), Some(RcTrip::NonFinite));
        assert_eq!(m.step(1.0, Some(10.0)), 0.0);
    }

    /// A runs L₁ = 0.5/(1 − 0.5 z⁻¹) (a filter with memory) throughout; B
    /// runs L₀ = 1 and stages L₁ at sample 30 with 40 samples to settle.
    /// Returns both outputs and whether B had an L staged, per sample.
    fn staged_l_case(position: LearningPosition, n: usize, samples: usize) -> Vec<(f64, f64, bool)> {
        let l1 = || Sos::new(0.5, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: -0.5, a2: 0.0 }]).unwrap();
        let mut a = RepetitiveController::new(position, l1(), 0, &[1.0], &[1.0], 1000, 1e9, 10).unwrap();
        let mut b = RepetitiveController::new(position, identity_sos(), 0, &[1.0], &[1.0], 1000, 1e9, 10).unwrap();
        let staged = LearningFilter::from_sos(&l1(), 40).unwrap();
        (0..samples)
            .map(|k| {
                if k == 30 {
                    b.stage_learning(&staged).unwrap();
                }
                let e = (k as f64 * 0.3).sin();
                (a.step(e, Some(n as f64)), b.step(e, Some(n as f64)), b.learning_staged())
            })
            .collect()
    }

    #[test]
    fn a_staged_l_takes_over_where_a_filter_running_all_along_would_be() {
        // After the memory, L is the last filter: B matches A from the
        // takeover (sample 70) on, whatever the memory holds.
        for (k, (wa, wb, staged)) in staged_l_case(LearningPosition::AfterMemory, 10, 200).into_iter().enumerate() {
            if k >= 70 {
                assert!((wa - wb).abs() < 1e-9, "after memory, sample {k}: {wa} vs {wb}");
            }
            assert_eq!(staged, (30..69).contains(&k), "sample {k}");
        }
        // Before the memory, L feeds it: with N = 100 and Q = 1 the output at
        // k ∈ [170, 200) is (L e)_{k−100} + w_{k−100}, and w_{k−100} = 0 (read
        // before anything was stored), so B's L must match A's from k − 100 = 70.
        for (k, (wa, wb, _)) in staged_l_case(LearningPosition::BeforeMemory, 100, 200).into_iter().enumerate() {
            if k >= 170 {
                assert!((wa - wb).abs() < 1e-9, "before memory, sample {k}: {wa} vs {wb}");
            }
            if (130..170).contains(&k) {
                assert!((wa - wb).abs() > 1e-6, "sample {k} was learned with L₀ and must differ");
            }
        }
        let mut b = rc(&[1.0], 1e9);
        let two_sections = Sos::new(1.0, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: 0.0 }; 2]).unwrap();
        let wrong = LearningFilter::from_sos(&two_sections, 0).unwrap();
        assert!(b.stage_learning(&wrong).is_err(), "another section count must be refused");
        assert!(!b.learning_staged());
    }

    #[test]
    fn a_new_q_must_keep_length_and_symmetry() {
        let mut m = RepetitiveController::new(
            LearningPosition::default(),
            identity_sos(),
            0,
            &[0.25, 0.5, 0.25],
            &[1.0],
            100,
            1e9,
            10,
        )
        .unwrap();
        assert!(m.set_q_taps(&[0.2, 0.6, 0.2]).is_ok());
        assert_eq!(m.q_taps(), &[0.2, 0.6, 0.2]);
        assert!(m.set_q_taps(&[0.2, 0.6, 0.3]).is_err(), "asymmetric");
        assert!(m.set_q_taps(&[1.0]).is_err(), "shorter");
        assert_eq!(m.q_taps(), &[0.2, 0.6, 0.2], "a refused Q changes nothing");
    }

    #[test]
    fn rejects_bad_construction() {
        let even_q =
            RepetitiveController::new(LearningPosition::default(), identity_sos(), 0, &[0.5, 0.5], &[1.0], 100, 1.0, 1);
        assert!(even_q.is_err());
        assert!(
            RepetitiveController::new(LearningPosition::default(), identity_sos(), 0, &[1.0], &[], 100, 1.0, 1)
                .is_err()
        );
        assert!(
            RepetitiveController::new(LearningPosition::default(), identity_sos(), 0, &[1.0], &[1.0], 100, f64::NAN, 1)
                .is_err()
        );
        assert!(
            RepetitiveController::new(LearningPosition::default(), identity_sos(), 60, &[1.0; 81], &[1.0], 100, 1.0, 1)
                .is_err()
        );
    }
}
