//! Typed requests: the one place that knows what each argument of a
//! [`Command`] means, in both directions. The daemon decodes every command
//! it receives with `Request::try_from(&command)`; the tools build commands
//! with `Command::try_from(&request)`.

use core::fmt;

use crate::messages::{COMMAND_DATA, Command, CommandReply, VERSION};
use crate::number::Compact;
use crate::signals::{Signal, Trigger};
use crate::state::{Axis, wire_enum};

wire_enum! {
    /// Why a request was refused: `CommandReply::code`.
    Reject {
        /// The command's layout version is not this protocol's.
        Version = 1 => "version",
        /// An unknown command kind (or reply code).
        Unknown = 2 => "unknown",
        /// A NaN or infinity anywhere in the arguments or the data.
        NotFinite = 3 => "not finite",
        OutOfRange = 4 => "out of range",
        /// The feedback loop would not be stable.
        Unstable = 5 => "unstable",
        /// Criterion (8) (or (4)) fails.
        Criterion = 6 => "criterion",
        /// The request does not apply to this stage or controller.
        NotApplicable = 7 => "not applicable",
        /// The daemon cannot take it now; retrying may succeed.
        Busy = 8 => "busy",
        /// An array argument of the wrong length (or a filter of another structure).
        Length = 9 => "length",
        /// The sender may not steer: a read-only bridge, or a peer without
        /// the operator's credentials.
        Denied = 10 => "denied",
    }
}

wire_enum! {
    /// `Command::kind`.
    CommandKind {
        FeedbackGain = 1 => "feedback-gain",
        Repetitive = 2 => "repetitive",
        DelayRange = 3 => "delay-range",
        Velocity = 4 => "velocity",
        ClearFault = 5 => "clear-fault",
        QFilter = 6 => "q-filter",
        LearningFilter = 7 => "learning-filter",
        IicLearning = 8 => "iic-learning",
        IicReset = 9 => "iic-reset",
        IicRho = 10 => "iic-rho",
        IicPhi = 11 => "iic-phi",
        Triangle = 12 => "triangle",
        Trial = 13 => "trial",
        Setpoint = 14 => "setpoint",
        BlackboxSave = 15 => "blackbox-save",
        RecordStart = 16 => "record-start",
        RecordStop = 17 => "record-stop",
        RecordTrigger = 18 => "record-trigger",
        OnTarget = 19 => "on-target",
        WaveLoad = 20 => "wave-load",
        WaveStart = 21 => "wave-start",
        WaveStop = 22 => "wave-stop",
        WaveShow = 23 => "wave-show",
        TriggerDistance = 24 => "trigger-distance",
        TriggerBand = 25 => "trigger-band",
        TriggerOnTarget = 26 => "trigger-on-target",
    }
}

/// A refused request: its code and the reason, for the user.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    pub code: Reject,
    pub reason: String,
}

impl Rejection {
    pub fn new(code: Reject, reason: impl Into<String>) -> Self {
        Self { code, reason: reason.into() }
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "rejected ({}, code {}): {}", self.code, self.code as u32, self.reason)
    }
}

impl std::error::Error for Rejection {}

impl From<Rejection> for CommandReply {
    fn from(r: Rejection) -> Self {
        CommandReply::rejected(r.code as u32, &r.reason)
    }
}

/// What every receiver checks first: the layout version, `len`, and that
/// every argument and data entry is finite.
fn check(c: &Command) -> Result<(), Rejection> {
    if c.version != VERSION {
        return Err(Rejection::new(Reject::Version, format!("command version {} ≠ {VERSION}", c.version)));
    }
    if c.len as usize > COMMAND_DATA {
        return Err(Rejection::new(
            Reject::Length,
            format!("len {} exceeds the {COMMAND_DATA} entries of data", c.len),
        ));
    }
    let not_finite = |what: &str, v: &[f64]| {
        v.iter()
            .position(|a| !a.is_finite())
            .map(|i| Rejection::new(Reject::NotFinite, format!("{what} {i} is not finite")))
    };
    // All of `data`, not only its first `len` entries: a NaN anywhere is refused.
    match not_finite("argument", &c.args).or_else(|| not_finite("data entry", &c.data)) {
        Some(r) => Err(r),
        None => Ok(()),
    }
}

/// A change to the running loop, decoded.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// Walking piezo: the PI feedback k (s + 2π f_zc)/s. Nanopositioner:
    /// `k` is C_fb's gain (its zeros and poles stay; `f_zc_hz` is not used).
    FeedbackGain { k: f64, f_zc_hz: f64 },
    /// The repetitive controller on (rearmed, clean memory) or off.
    Repetitive { enabled: bool },
    /// DVRC's delay range [m, M] in samples.
    DelayRange { min_samples: usize, max_samples: usize },
    /// Ramp velocity, continuing from where the reference stands.
    Velocity { um_s: f64 },
    /// Leave the Fault state: start over from where the stage stands.
    ClearFault,
    /// A new Q: as many taps as the running one, symmetric.
    QFilter { taps: Vec<f64> },
    /// A new learning filter L (ascending powers of z⁻¹) with its preview.
    LearningFilter { num: Vec<f64>, den: Vec<f64>, preview_samples: usize },
    /// Nanopositioner: learning on or off (the feed-forward stays).
    IicLearning { enabled: bool },
    /// Nanopositioner: feed-forward to zero, learning anew on the model.
    IicReset,
    /// Nanopositioner: ρ on each of the trial's N/2 + 1 DFT bins.
    IicRho { rho: Vec<f64> },
    /// Nanopositioner: φ on each bin.
    IicPhi { phi: Vec<f64> },
    /// Nanopositioner: the triangle's amplitude, and its frequency (`None` keeps it).
    Triangle { amplitude_nm: f64, frequency_hz: Option<f64> },
    /// Nanopositioner: triangle periods per trial.
    Trial { periods: usize },
    /// Walking piezo: move to `nm` at `speed_um_s` (`None`: the current
    /// speed), then hold. Nanopositioner: the centre of the reference.
    Setpoint { nm: f64, speed_um_s: Option<f64> },
    /// Write the flight recorder's window to a dump now (either stage; the loop's, addressed to x).
    BlackboxSave,
    /// Start a recording of `signals`, one row every `divider` cycles,
    /// marked where `trigger` fires (the loop's, addressed to x).
    RecordStart { signals: Vec<Signal>, divider: u32, trigger: Trigger },
    /// End the running recording.
    RecordStop,
    /// Fire a recording's `command` trigger.
    RecordTrigger,
    /// The addressed axis's on-target window and settling time.
    OnTarget { window_nm: f64, settle_s: f64 },
    /// Part `part` (from 0) of `parts` of a wave table's numbers (the
    /// `wave` crate's wire form), all of one upload `token`; the last part
    /// loads the wave, checked, without playing it.
    WaveLoad { part: u32, parts: u32, token: u32, data: Vec<f64> },
    /// Play the loaded wave (from the next trial boundary).
    WaveStart,
    /// Stop the wave at the end of its period: the stage holds where it starts.
    WaveStop,
    /// What wave is loaded and whether it plays.
    WaveShow,
    /// A position-distance trigger on digital line `line` for the addressed
    /// axis (`None`: the line's trigger, of whatever kind, off).
    TriggerDistance { line: u32, spec: Option<DistanceSpec> },
    /// Digital line `line` high while the addressed axis's position lies
    /// inside (or outside) a band.
    TriggerBand { line: u32, spec: BandSpec },
    /// Digital line `line` high while the addressed axis is on target.
    TriggerOnTarget { line: u32 },
}

/// A band trigger: high while the measured position (`measured`, else the
/// reference) lies inside `[min_nm, max_nm]` (`inside`, else outside it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandSpec {
    pub measured: bool,
    pub min_nm: f64,
    pub max_nm: f64,
    pub inside: bool,
}

/// A position-distance trigger: a pulse of `width_s` each time the
/// position passes the next of `start_nm, start_nm + step_nm, …` up to
/// `stop_nm`, while it rises (`rising`) or falls, on the measured position or the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceSpec {
    pub measured: bool,
    pub start_nm: f64,
    pub step_nm: f64,
    pub stop_nm: f64,
    pub rising: bool,
    pub width_s: f64,
}

/// The most parts one wave upload may have: 256 × 4096 numbers.
pub const WAVE_PARTS: u32 = 256;

/// `v` as a whole number of at least `min`, or why not.
fn whole(v: f64, min: usize, what: &str) -> Result<usize, Rejection> {
    if v.fract() != 0.0 || v < min as f64 || v > u32::MAX as f64 {
        return Err(Rejection::new(
            Reject::OutOfRange,
            format!("{what} {} must be a whole number in [{min}, {}]", Compact(v), u32::MAX),
        ));
    }
    Ok(v as usize)
}

/// An on/off argument: exactly 1 or 0.
fn flag(v: f64, what: &str) -> Result<bool, Rejection> {
    match v {
        1.0 => Ok(true),
        0.0 => Ok(false),
        _ => Err(Rejection::new(Reject::OutOfRange, format!("{what} {} must be 1 (on) or 0 (off)", Compact(v)))),
    }
}

/// 0 on the wire means "keep what runs".
fn unless_zero(v: f64) -> Option<f64> {
    (v != 0.0).then_some(v)
}

impl TryFrom<&Command> for Request {
    type Error = Rejection;

    /// Checks the version, `len` and that everything is finite, then
    /// decodes the arguments of the kind.
    fn try_from(c: &Command) -> Result<Self, Rejection> {
        check(c)?;
        let kind = CommandKind::try_from(c.kind)
            .map_err(|_| Rejection::new(Reject::Unknown, format!("unknown command kind {}", c.kind)))?;
        let [a0, a1, ..] = c.args;
        Ok(match kind {
            CommandKind::FeedbackGain => Request::FeedbackGain { k: a0, f_zc_hz: a1 },
            CommandKind::Repetitive => Request::Repetitive { enabled: flag(a0, "repetitive")? },
            CommandKind::DelayRange => {
                Request::DelayRange { min_samples: whole(a0, 0, "m")?, max_samples: whole(a1, 0, "M")? }
            }
            CommandKind::Velocity => Request::Velocity { um_s: a0 },
            CommandKind::ClearFault => Request::ClearFault,
            CommandKind::QFilter => Request::QFilter { taps: c.data().to_vec() },
            CommandKind::LearningFilter => {
                let data = c.data();
                if a0.fract() != 0.0 || !(1.0..data.len() as f64).contains(&a0) {
                    return Err(Rejection::new(
                        Reject::Length,
                        format!(
                            "num length {} must be whole and leave a denominator in the {} entries",
                            Compact(a0),
                            data.len()
                        ),
                    ));
                }
                let (num, den) = data.split_at(a0 as usize);
                Request::LearningFilter {
                    num: num.to_vec(),
                    den: den.to_vec(),
                    preview_samples: whole(a1, 0, "preview")?,
                }
            }
            CommandKind::IicLearning => Request::IicLearning { enabled: flag(a0, "iic-learning")? },
            CommandKind::IicReset => Request::IicReset,
            CommandKind::IicRho => Request::IicRho { rho: c.data().to_vec() },
            CommandKind::IicPhi => Request::IicPhi { phi: c.data().to_vec() },
            CommandKind::Triangle => Request::Triangle { amplitude_nm: a0, frequency_hz: unless_zero(a1) },
            CommandKind::Trial => Request::Trial { periods: whole(a0, 1, "periods per trial")? },
            CommandKind::Setpoint => Request::Setpoint { nm: a0, speed_um_s: unless_zero(a1) },
            CommandKind::BlackboxSave => Request::BlackboxSave,
            CommandKind::RecordStart => record_start(c)?,
            CommandKind::RecordStop => Request::RecordStop,
            CommandKind::RecordTrigger => Request::RecordTrigger,
            CommandKind::OnTarget => Request::OnTarget { window_nm: a0, settle_s: a1 },
            CommandKind::WaveLoad => wave_load(c)?,
            CommandKind::WaveStart => Request::WaveStart,
            CommandKind::WaveStop => Request::WaveStop,
            CommandKind::WaveShow => Request::WaveShow,
            CommandKind::TriggerDistance => trigger_distance(c)?,
            CommandKind::TriggerBand => trigger_band(c)?,
            CommandKind::TriggerOnTarget => match *c.data() {
                [line] => Request::TriggerOnTarget { line: whole(line, 0, "line")? as u32 },
                _ => return Err(Rejection::new(Reject::Length, "trigger-on-target carries [line]")),
            },
        })
    }
}

/// `trigger-distance`: start, step, stop and width in the arguments; the
/// line, then (for a trigger, not for off) measured and rising flags, in the data.
fn trigger_distance(c: &Command) -> Result<Request, Rejection> {
    let [start_nm, step_nm, stop_nm, width_s] = c.args;
    let (line, spec) = match *c.data() {
        [line] => (line, None),
        [line, measured, rising] => {
            let (measured, rising) = (flag(measured, "measured")?, flag(rising, "rising")?);
            (line, Some(DistanceSpec { measured, start_nm, step_nm, stop_nm, rising, width_s }))
        }
        _ => return Err(Rejection::new(Reject::Length, "trigger-distance carries [line] or [line, measured, rising]")),
    };
    Ok(Request::TriggerDistance { line: whole(line, 0, "line")? as u32, spec })
}

/// `trigger-band`: min and max in the arguments; the line, measured and inside flags in the data.
fn trigger_band(c: &Command) -> Result<Request, Rejection> {
    let [min_nm, max_nm, ..] = c.args;
    let [line, measured, inside] = *c.data() else {
        return Err(Rejection::new(Reject::Length, "trigger-band carries [line, measured, inside]"));
    };
    let spec = BandSpec { measured: flag(measured, "measured")?, min_nm, max_nm, inside: flag(inside, "inside")? };
    Ok(Request::TriggerBand { line: whole(line, 0, "line")? as u32, spec })
}

/// `wave-load`: part, parts and token in the arguments, the part's numbers in the data.
fn wave_load(c: &Command) -> Result<Request, Rejection> {
    let [part, parts, token, _] = c.args;
    let parts = whole(parts, 1, "parts")? as u32;
    if parts > WAVE_PARTS {
        return Err(Rejection::new(Reject::Length, format!("{parts} parts: a wave takes at most {WAVE_PARTS}")));
    }
    let part = whole(part, 0, "part")? as u32;
    if part >= parts {
        return Err(Rejection::new(Reject::OutOfRange, format!("part {part} of {parts}: parts count from 0")));
    }
    Ok(Request::WaveLoad { part, parts, token: whole(token, 0, "token")? as u32, data: c.data().to_vec() })
}

/// `record-start`: the trigger in the arguments; the divider, then the
/// signals' ids, in the data.
fn record_start(c: &Command) -> Result<Request, Rejection> {
    let trigger = Trigger::from_wire(c.args)
        .ok_or_else(|| Rejection::new(Reject::OutOfRange, "no such trigger (kind, signal or edge)"))?;
    let Some((&divider, ids)) = c.data().split_first() else {
        return Err(Rejection::new(Reject::Length, "record-start carries its divider and signals in data"));
    };
    let divider = whole(divider, 1, "divider")? as u32;
    if ids.is_empty() || ids.len() > crate::messages::RECORD_SIGNALS {
        return Err(Rejection::new(
            Reject::Length,
            format!("{} signals: a recording takes 1 to {}", ids.len(), crate::messages::RECORD_SIGNALS),
        ));
    }
    let signals = ids
        .iter()
        .map(|&id| {
            Signal::from_id(whole(id, 0, "signal id")? as u32)
                .ok_or_else(|| Rejection::new(Reject::OutOfRange, format!("no signal has id {}", Compact(id))))
        })
        .collect::<Result<_, _>>()?;
    Ok(Request::RecordStart { signals, divider, trigger })
}

impl Request {
    pub fn kind(&self) -> CommandKind {
        match self {
            Request::FeedbackGain { .. } => CommandKind::FeedbackGain,
            Request::Repetitive { .. } => CommandKind::Repetitive,
            Request::DelayRange { .. } => CommandKind::DelayRange,
            Request::Velocity { .. } => CommandKind::Velocity,
            Request::ClearFault => CommandKind::ClearFault,
            Request::QFilter { .. } => CommandKind::QFilter,
            Request::LearningFilter { .. } => CommandKind::LearningFilter,
            Request::IicLearning { .. } => CommandKind::IicLearning,
            Request::IicReset => CommandKind::IicReset,
            Request::IicRho { .. } => CommandKind::IicRho,
            Request::IicPhi { .. } => CommandKind::IicPhi,
            Request::Triangle { .. } => CommandKind::Triangle,
            Request::Trial { .. } => CommandKind::Trial,
            Request::Setpoint { .. } => CommandKind::Setpoint,
            Request::BlackboxSave => CommandKind::BlackboxSave,
            Request::RecordStart { .. } => CommandKind::RecordStart,
            Request::RecordStop => CommandKind::RecordStop,
            Request::RecordTrigger => CommandKind::RecordTrigger,
            Request::OnTarget { .. } => CommandKind::OnTarget,
            Request::WaveLoad { .. } => CommandKind::WaveLoad,
            Request::WaveStart => CommandKind::WaveStart,
            Request::WaveStop => CommandKind::WaveStop,
            Request::WaveShow => CommandKind::WaveShow,
            Request::TriggerDistance { .. } => CommandKind::TriggerDistance,
            Request::TriggerBand { .. } => CommandKind::TriggerBand,
            Request::TriggerOnTarget { .. } => CommandKind::TriggerOnTarget,
        }
    }

    /// Whether every number it carries is finite (what decoding guarantees).
    pub fn is_finite(&self) -> bool {
        let (args, data) = self.wire();
        args.iter().chain(&data).all(|v| v.is_finite())
    }

    /// The scalar arguments and the array of the wire form.
    fn wire(&self) -> ([f64; 4], Vec<f64>) {
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let args = |a: f64, b: f64| [a, b, 0.0, 0.0];
        match self {
            Request::FeedbackGain { k, f_zc_hz } => (args(*k, *f_zc_hz), Vec::new()),
            Request::Repetitive { enabled } | Request::IicLearning { enabled } => {
                (args(flag(*enabled), 0.0), Vec::new())
            }
            Request::DelayRange { min_samples, max_samples } => {
                (args(*min_samples as f64, *max_samples as f64), Vec::new())
            }
            Request::Velocity { um_s } => (args(*um_s, 0.0), Vec::new()),
            Request::ClearFault
            | Request::IicReset
            | Request::BlackboxSave
            | Request::RecordStop
            | Request::RecordTrigger
            | Request::WaveStart
            | Request::WaveStop
            | Request::WaveShow => ([0.0; 4], Vec::new()),
            Request::WaveLoad { part, parts, token, data } => {
                ([f64::from(*part), f64::from(*parts), f64::from(*token), 0.0], data.clone())
            }
            Request::TriggerDistance { line, spec: None } | Request::TriggerOnTarget { line } => {
                ([0.0; 4], vec![f64::from(*line)])
            }
            Request::TriggerBand { line, spec: b } => {
                (args(b.min_nm, b.max_nm), vec![f64::from(*line), flag(b.measured), flag(b.inside)])
            }
            Request::TriggerDistance { line, spec: Some(d) } => (
                [d.start_nm, d.step_nm, d.stop_nm, d.width_s],
                vec![f64::from(*line), flag(d.measured), flag(d.rising)],
            ),
            Request::RecordStart { signals, divider, trigger } => {
                let ids = signals.iter().map(|s| s.id() as f64);
                (trigger.wire(), std::iter::once(*divider as f64).chain(ids).collect())
            }
            Request::QFilter { taps: v } | Request::IicRho { rho: v } | Request::IicPhi { phi: v } => {
                ([0.0; 4], v.clone())
            }
            Request::LearningFilter { num, den, preview_samples } => {
                (args(num.len() as f64, *preview_samples as f64), num.iter().chain(den).copied().collect())
            }
            Request::Triangle { amplitude_nm, frequency_hz } => {
                (args(*amplitude_nm, frequency_hz.unwrap_or(0.0)), Vec::new())
            }
            Request::Trial { periods } => (args(*periods as f64, 0.0), Vec::new()),
            Request::Setpoint { nm, speed_um_s } => (args(*nm, speed_um_s.unwrap_or(0.0)), Vec::new()),
            Request::OnTarget { window_nm, settle_s } => (args(*window_nm, *settle_s), Vec::new()),
        }
    }
}

/// A request and the axis it addresses: what a [`Command`] decodes to.
#[derive(Debug, Clone, PartialEq)]
pub struct Addressed {
    pub axis: Axis,
    pub request: Request,
}

impl TryFrom<&Command> for Addressed {
    type Error = Rejection;

    /// [`Request`]'s checks, then the axis (0, 1 or 2).
    fn try_from(c: &Command) -> Result<Self, Rejection> {
        let request = Request::try_from(c)?;
        let axis = Axis::try_from(c.axis).map_err(|_| {
            Rejection::new(Reject::OutOfRange, format!("axis {}: expected 0 (x), 1 (y) or 2 (z)", c.axis))
        })?;
        Ok(Self { axis, request })
    }
}

impl TryFrom<&Addressed> for Command {
    type Error = Rejection;

    fn try_from(a: &Addressed) -> Result<Self, Rejection> {
        let mut c = Command::try_from(&a.request)?;
        c.axis = a.axis as u32;
        Ok(c)
    }
}

impl TryFrom<&Request> for Command {
    type Error = Rejection;

    /// The wire form, addressed to x; an array longer than a command holds is refused.
    fn try_from(r: &Request) -> Result<Self, Rejection> {
        let (args, data) = r.wire();
        Command::with_data(r.kind() as u32, args, &data).ok_or_else(|| {
            Rejection::new(
                Reject::Length,
                format!("{} values do not fit one request ({COMMAND_DATA} at most)", data.len()),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(r: Request) {
        let c = Command::try_from(&r).unwrap();
        assert_eq!(Request::try_from(&c).unwrap(), r);
    }

    #[test]
    fn every_request_survives_the_wire() {
        round_trip(Request::FeedbackGain { k: 2.8e-3, f_zc_hz: 5.0 });
        round_trip(Request::Repetitive { enabled: true });
        round_trip(Request::DelayRange { min_samples: 3050, max_samples: 3238 });
        round_trip(Request::Velocity { um_s: -12.5 });
        round_trip(Request::ClearFault);
        round_trip(Request::BlackboxSave);
        let shape = crate::signals::StageShape { walking: false, axes: 3 };
        round_trip(Request::RecordStart {
            signals: Signal::parse_list("e_nm,state", shape).unwrap(),
            divider: 4,
            trigger: Trigger::parse("z.y_nm<-3", shape).unwrap(),
        });
        round_trip(Request::RecordStop);
        round_trip(Request::RecordTrigger);
        round_trip(Request::QFilter { taps: vec![0.25, 0.5, 0.25] });
        round_trip(Request::LearningFilter { num: vec![1.0, 2.0], den: vec![1.0, -0.5], preview_samples: 7 });
        round_trip(Request::IicLearning { enabled: false });
        round_trip(Request::IicReset);
        round_trip(Request::IicRho { rho: vec![0.6; 2001] });
        round_trip(Request::IicPhi { phi: vec![1.0; 3] });
        round_trip(Request::Triangle { amplitude_nm: 2500.0, frequency_hz: None });
        round_trip(Request::Triangle { amplitude_nm: 2500.0, frequency_hz: Some(25.0) });
        round_trip(Request::Trial { periods: 5 });
        round_trip(Request::Setpoint { nm: -300.0, speed_um_s: Some(4.0) });
        round_trip(Request::OnTarget { window_nm: 5.0, settle_s: 0.01 });
        round_trip(Request::WaveLoad { part: 1, parts: 3, token: 77, data: vec![1.0, 2.5] });
        round_trip(Request::WaveStart);
        round_trip(Request::WaveStop);
        round_trip(Request::WaveShow);
        round_trip(Request::TriggerDistance { line: 3, spec: None });
        let spec =
            DistanceSpec { measured: true, start_nm: -1.0, step_nm: 0.5, stop_nm: 2.0, rising: false, width_s: 1e-4 };
        round_trip(Request::TriggerDistance { line: 4, spec: Some(spec) });
        let band = BandSpec { measured: false, min_nm: -3.5, max_nm: 12.0, inside: false };
        round_trip(Request::TriggerBand { line: 5, spec: band });
        round_trip(Request::TriggerOnTarget { line: 6 });
        let to_z = Addressed { axis: Axis::Z, request: Request::IicReset };
        let c = Command::try_from(&to_z).unwrap();
        assert_eq!((c.axis, Addressed::try_from(&c).unwrap()), (2, to_z));
    }

    #[test]
    fn bad_commands_are_refused_with_their_code() {
        let code = |c: &Command| Request::try_from(c).unwrap_err().code;
        let mut c = Command::new(CommandKind::Velocity as u32, [f64::NAN, 0.0, 0.0, 0.0]);
        assert_eq!(code(&c), Reject::NotFinite);
        c.args[0] = 1.0;
        c.version = 1;
        assert_eq!(code(&c), Reject::Version);
        assert_eq!(code(&Command::new(99, [0.0; 4])), Reject::Unknown);
        assert_eq!(code(&Command::new(CommandKind::Trial as u32, [2.5, 0.0, 0.0, 0.0])), Reject::OutOfRange);
        assert_eq!(code(&Command::new(CommandKind::Trial as u32, [0.0; 4])), Reject::OutOfRange);
        assert_eq!(code(&Command::new(CommandKind::DelayRange as u32, [-1.0, 3.0, 0.0, 0.0])), Reject::OutOfRange);
        let rc = |v| Command::new(CommandKind::Repetitive as u32, [v, 0.0, 0.0, 0.0]);
        assert_eq!(code(&rc(0.5)), Reject::OutOfRange, "rc takes exactly 0 or 1");
        assert_eq!(code(&rc(-1.0)), Reject::OutOfRange);
        assert_eq!(Request::try_from(&rc(1.0)).unwrap(), Request::Repetitive { enabled: true });
        let mut beyond = Command::with_data(CommandKind::QFilter as u32, [0.0; 4], &[0.5, 0.5]).unwrap();
        beyond.data[7] = f64::NAN;
        assert_eq!(code(&beyond), Reject::NotFinite, "a NaN beyond len is a NaN in the request");
        let l = Command::with_data(CommandKind::LearningFilter as u32, [2.0, 0.0, 0.0, 0.0], &[1.0, 2.0]).unwrap();
        assert_eq!(code(&l), Reject::Length, "no denominator left");
        let mut to_w = Command::new(CommandKind::IicReset as u32, [0.0; 4]);
        to_w.axis = 3;
        assert_eq!(Addressed::try_from(&to_w).unwrap_err().code, Reject::OutOfRange, "no axis 3");
        let long = Request::QFilter { taps: vec![0.0; COMMAND_DATA + 1] };
        assert_eq!(Command::try_from(&long).unwrap_err().code, Reject::Length);
    }
}
