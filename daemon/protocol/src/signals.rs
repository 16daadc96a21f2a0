//! What the data recorder can record: every signal by name, its unit and
//! the axis it belongs to, how a cycle's value is read, and the trigger a
//! recording waits for. The daemon's RT thread reads the values
//! ([`Signal::value`]); the tools parse the names (`e_nm`, `y.e_nm`) and
//! the trigger syntax (`e_nm>50`), and label the file's channels, from this
//! one table.

use core::fmt;

use crate::messages::TelemetrySample;
use crate::state::{Axis, wire_enum};

wire_enum! {
    /// A recordable quantity, independent of the axis (the name tools use).
    Quantity {
        /// The reference the axis follows.
        Reference = 0 => "r_nm",
        /// The measured position the loop closes on (walking piezo: the
        /// encoder; nanopositioner: the axis's capacitive sensor).
        Measured = 1 => "y_nm",
        /// Reference − measured.
        Error = 2 => "e_nm",
        /// Nanopositioner: the axis's output (its DAC channel), after clamping.
        OutputVolts = 3 => "u_v",
        /// Nanopositioner: the learned feed-forward part of `u_v`.
        Feedforward = 4 => "ff_v",
        /// Walking piezo: the capacitive sensor (the encoder is `y_nm`).
        Capacitive = 5 => "cap_nm",
        /// Walking piezo: the controller's output, the stepping frequency.
        OutputHz = 6 => "u_hz",
        /// Walking piezo: the repetitive controller's memory output.
        Memory = 7 => "w_nm",
        /// Walking piezo: N(α), the memory loop's delay (0: none).
        Delay = 8 => "n_samples",
        /// Walking piezo: the leg angle α.
        Alpha = 9 => "alpha_rad",
        /// Walking piezo: leg 1's volts.
        Leg1 = 10 => "v1_v",
        Leg2 = 11 => "v2_v",
        Leg3 = 12 => "v3_v",
        Leg4 = 13 => "v4_v",
        /// Nanopositioner: trials completed (the trial the cycle belongs to).
        Trial = 14 => "trial",
        /// The loop's state ([`State`](crate::State) as its number).
        State = 15 => "state",
        /// The cycle's telemetry flags (`messages::FLAG_*`).
        Flags = 16 => "flags",
        /// The fault's code (0: none).
        Fault = 17 => "fault",
        /// How late the RT thread woke, µs.
        Wake = 18 => "wake_us",
        /// The cycle's execution time up to the record, µs.
        Exec = 19 => "exec_us",
        /// 1 while the axis is on target (`messages::FLAG_ON_TARGET_X`), else 0.
        OnTarget = 20 => "on_target",
        /// The digital output lines as the device took them (`messages::LINE_*` bits).
        Lines = 21 => "lines",
    }
}

/// Which stages a quantity exists on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// Every axis of either stage.
    EveryAxis,
    /// Each axis of a nanopositioner.
    NanopositionerAxis,
    /// The walking piezo's one axis.
    Walking,
    /// The loop as a whole (recorded on x).
    Loop,
}

impl Quantity {
    pub fn scope(self) -> Scope {
        use Quantity::*;
        match self {
            Reference | Measured | Error | OnTarget => Scope::EveryAxis,
            OutputVolts | Feedforward => Scope::NanopositionerAxis,
            Capacitive | OutputHz | Memory | Delay | Alpha | Leg1 | Leg2 | Leg3 | Leg4 => Scope::Walking,
            Trial | State | Flags | Fault | Wake | Exec | Lines => Scope::Loop,
        }
    }

    /// The unit, as the name's suffix says (empty: a count or a code).
    pub fn unit(self) -> &'static str {
        let name = self.name();
        ["nm", "v", "hz", "rad", "us", "samples"].into_iter().find(|u| name.ends_with(&format!("_{u}"))).unwrap_or("")
    }

    fn by_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|q| q.name() == name)
    }
}

/// Bits of the stage a signal is looked up against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StageShape {
    pub walking: bool,
    /// Axes the stage controls (1, or 3 for a three-axis nanopositioner).
    pub axes: usize,
}

/// One recordable signal: a quantity on an axis (x for the loop's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Signal {
    pub quantity: Quantity,
    pub axis: Axis,
}

/// The loop's own values a cycle adds to its telemetry sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stamps {
    pub wake_late_ns: i64,
    pub exec_ns: i64,
    pub state: u32,
    pub fault: u8,
}

/// Why a signal list or trigger was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SignalError(pub String);

impl fmt::Display for SignalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SignalError {}

impl Signal {
    /// The wire number: quantity × 4 + axis.
    pub fn id(self) -> u32 {
        self.quantity as u32 * 4 + self.axis as u32
    }

    pub fn from_id(id: u32) -> Option<Self> {
        let quantity = Quantity::try_from(id / 4).ok()?;
        let axis = Axis::try_from(id % 4).ok()?;
        Some(Self { quantity, axis })
    }

    /// `y.e_nm`, or `state` for the loop's.
    pub fn name(self) -> String {
        match self.quantity.scope() {
            Scope::Loop => self.quantity.name().to_owned(),
            _ => format!("{}.{}", self.axis, self.quantity),
        }
    }

    /// Whether the stage has this signal; `Err` says why not.
    pub fn check(self, shape: StageShape) -> Result<(), SignalError> {
        let stage = if shape.walking { "the walking piezo" } else { "a nanopositioner" };
        match self.quantity.scope() {
            Scope::Walking if !shape.walking => {
                Err(SignalError(format!("{} is the walking piezo's; {stage} has none", self.quantity)))
            }
            Scope::NanopositionerAxis if shape.walking => Err(SignalError(format!(
                "{} is a nanopositioner's; the walking piezo's output is u_hz and its legs v1_v…v4_v",
                self.quantity
            ))),
            Scope::Loop if self.axis != Axis::X => {
                Err(SignalError(format!("{} is the loop's, on no axis", self.quantity)))
            }
            _ if self.axis.index() >= shape.axes => {
                Err(SignalError(format!("{}: {stage} has {} axis(es), no {}", self.name(), shape.axes, self.axis)))
            }
            _ => Ok(()),
        }
    }

    /// The signal's value in a cycle: `sample` is the cycle's telemetry (in
    /// a cycle that measured nothing, NaN but for its outputs). Reads fields
    /// only: allocation-free for the RT thread.
    #[inline]
    pub fn value(self, s: &TelemetrySample, stamps: &Stamps) -> f64 {
        use Quantity::*;
        let i = self.axis.index();
        match (self.quantity, i) {
            (Reference, _) => s.axis(i).r_nm,
            (Measured, _) => s.axis(i).y_nm,
            (Error, _) => s.axis(i).e_nm,
            (Feedforward, _) => s.axis(i).feedforward_v,
            (OutputVolts, _) => s.volts[i.min(3)],
            (Capacitive, _) => s.capacitive_nm,
            (OutputHz, _) => s.u_hz,
            (Memory, _) => s.w_nm,
            (Delay, _) => s.delay_samples as f64,
            (Alpha, _) => s.alpha_rad,
            (Leg1, _) => s.volts[0],
            (Leg2, _) => s.volts[1],
            (Leg3, _) => s.volts[2],
            (Leg4, _) => s.volts[3],
            (Trial, _) => s.trial as f64,
            (State, _) => stamps.state as f64,
            (Flags, _) => s.flags as f64,
            (Lines, _) => s.lines as f64,
            (Fault, _) => stamps.fault as f64,
            (Wake, _) => stamps.wake_late_ns as f64 / 1000.0,
            (Exec, _) => stamps.exec_ns as f64 / 1000.0,
            (OnTarget, _) => {
                if s.flags & (crate::messages::FLAG_ON_TARGET_X << i) != 0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }

    /// Every signal the stage has, x first.
    pub fn every(shape: StageShape) -> Vec<Signal> {
        let axes = &Axis::ALL[..shape.axes.min(3)];
        let mut out: Vec<Signal> = axes
            .iter()
            .flat_map(|&axis| Quantity::ALL.iter().map(move |&quantity| Signal { quantity, axis }))
            .filter(|s| s.quantity.scope() != Scope::Loop && s.check(shape).is_ok())
            .collect();
        out.extend(
            Quantity::ALL
                .iter()
                .filter(|q| q.scope() == Scope::Loop)
                .map(|&quantity| Signal { quantity, axis: Axis::X }),
        );
        out
    }

    /// One name: `e_nm` (every axis the stage has, or the loop's), or
    /// `y.e_nm` (one axis).
    fn parse(name: &str, shape: StageShape) -> Result<Vec<Signal>, SignalError> {
        let unknown = || {
            let names: Vec<&str> = Quantity::ALL.iter().map(|q| q.name()).collect();
            SignalError(format!("unknown signal '{name}': expected one of {}, optionally as x.NAME", names.join(", ")))
        };
        let (axis, quantity) = match name.split_once('.') {
            Some((a, q)) => {
                let axis = Axis::ALL.iter().copied().find(|x| x.name() == a).ok_or_else(unknown)?;
                (Some(axis), Quantity::by_name(q).ok_or_else(unknown)?)
            }
            None => (None, Quantity::by_name(name).ok_or_else(unknown)?),
        };
        let axes: Vec<Axis> = match (axis, quantity.scope()) {
            (Some(a), _) => vec![a],
            (None, Scope::Loop | Scope::Walking) => vec![Axis::X],
            (None, _) => Axis::ALL[..shape.axes.min(3)].to_vec(),
        };
        axes.into_iter()
            .map(|axis| {
                let s = Signal { quantity, axis };
                s.check(shape).map(|()| s)
            })
            .collect()
    }

    /// A comma-separated list (`e_nm,y_nm,u_v`), each name once, at most
    /// [`RECORD_SIGNALS`](crate::messages::RECORD_SIGNALS) in all.
    pub fn parse_list(list: &str, shape: StageShape) -> Result<Vec<Signal>, SignalError> {
        let mut out: Vec<Signal> = Vec::new();
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            for s in Self::parse(name, shape)? {
                if !out.contains(&s) {
                    out.push(s);
                }
            }
        }
        let max = crate::messages::RECORD_SIGNALS;
        if out.is_empty() {
            return Err(SignalError("no signal named".into()));
        }
        if out.len() > max {
            return Err(SignalError(format!("{} signals named; a recording takes at most {max}", out.len())));
        }
        Ok(out)
    }
}

impl fmt::Display for Signal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// The direction a threshold is crossed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Edge {
    /// From below the level to at or above it (`>`).
    Rising = 0,
    /// From above the level to at or below it (`<`).
    Falling = 1,
    /// Either (`<>`).
    Either = 2,
}

impl Edge {
    /// Whether going from `before` to `now` crosses `level` this way (a NaN crosses nothing).
    #[inline]
    pub fn crossed(self, before: f64, now: f64, level: f64) -> bool {
        let up = before < level && now >= level;
        let down = before > level && now <= level;
        match self {
            Edge::Rising => up,
            Edge::Falling => down,
            Edge::Either => up || down,
        }
    }
}

/// What starts a recording's post-trigger part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// At once: the first cycle recorded.
    Immediate,
    /// On the `record-trigger` request (`piezoctl trigger`).
    Command,
    /// The first cycle whose value of `signal` crossed `level`.
    Threshold { signal: Signal, edge: Edge, level: f64 },
    /// The first cycle in Fault.
    Fault,
    /// The first cycle of a new IIC trial.
    Trial,
}

impl Trigger {
    /// `immediate`, `command`, `fault`, `trial`, or a threshold:
    /// `SIGNAL>LEVEL` (rising), `SIGNAL<LEVEL` (falling), `SIGNAL<>LEVEL`
    /// (either way); an unqualified per-axis signal is x's.
    pub fn parse(text: &str, shape: StageShape) -> Result<Self, SignalError> {
        let text = text.trim();
        match text {
            "immediate" => return Ok(Trigger::Immediate),
            "command" => return Ok(Trigger::Command),
            "fault" => return Ok(Trigger::Fault),
            "trial" if !shape.walking => return Ok(Trigger::Trial),
            "trial" => return Err(SignalError("the trial trigger is a nanopositioner's".into())),
            _ => {}
        }
        let (name, edge, level) = ["<>", ">", "<"]
            .into_iter()
            .find_map(|op| text.split_once(op).map(|(n, l)| (n, op, l)))
            .map(|(n, op, l)| {
                let edge = match op {
                    ">" => Edge::Rising,
                    "<" => Edge::Falling,
                    _ => Edge::Either,
                };
                (n.trim(), edge, l.trim())
            })
            .ok_or_else(|| {
                SignalError(format!(
                    "trigger '{text}': expected immediate, command, fault, trial, or SIGNAL>LEVEL, SIGNAL<LEVEL, SIGNAL<>LEVEL"
                ))
            })?;
        let level: f64 = level
            .parse()
            .ok()
            .filter(|l: &f64| l.is_finite())
            .ok_or_else(|| SignalError(format!("trigger '{text}': the level '{level}' is not a finite number")))?;
        let signal = Self::parse_one(name, shape)?;
        Ok(Trigger::Threshold { signal, edge, level })
    }

    /// One signal: an unqualified per-axis name is x's.
    fn parse_one(name: &str, shape: StageShape) -> Result<Signal, SignalError> {
        let loop_wide = Quantity::by_name(name).is_some_and(|q| q.scope() == Scope::Loop);
        let name = if name.contains('.') || loop_wide { name.to_owned() } else { format!("x.{name}") };
        Ok(Signal::parse(&name, shape)?[0])
    }

    /// The wire form: kind, signal id, edge, level.
    pub fn wire(self) -> [f64; 4] {
        match self {
            Trigger::Immediate => [0.0; 4],
            Trigger::Command => [1.0, 0.0, 0.0, 0.0],
            Trigger::Threshold { signal, edge, level } => [2.0, signal.id() as f64, edge as u32 as f64, level],
            Trigger::Fault => [3.0, 0.0, 0.0, 0.0],
            Trigger::Trial => [4.0, 0.0, 0.0, 0.0],
        }
    }

    pub fn from_wire([kind, signal, edge, level]: [f64; 4]) -> Option<Self> {
        Some(match kind as u32 {
            0 => Trigger::Immediate,
            1 => Trigger::Command,
            2 => Trigger::Threshold {
                signal: Signal::from_id(signal as u32)?,
                edge: match edge as u32 {
                    0 => Edge::Rising,
                    1 => Edge::Falling,
                    2 => Edge::Either,
                    _ => return None,
                },
                level,
            },
            3 => Trigger::Fault,
            4 => Trigger::Trial,
            _ => return None,
        })
    }
}

impl fmt::Display for Trigger {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Trigger::Immediate => f.write_str("immediate"),
            Trigger::Command => f.write_str("command"),
            Trigger::Threshold { signal, edge, level } => {
                let op = match edge {
                    Edge::Rising => ">",
                    Edge::Falling => "<",
                    Edge::Either => "<>",
                };
                write!(f, "{signal}{op}{level}")
            }
            Trigger::Fault => f.write_str("fault"),
            Trigger::Trial => f.write_str("trial"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const THREE: StageShape = StageShape { walking: false, axes: 3 };
    const WALKING: StageShape = StageShape { walking: true, axes: 1 };

    #[test]
    fn names_expand_per_axis_and_refuse_what_the_stage_lacks() {
        let s = Signal::parse_list("e_nm,y_nm,u_v", THREE).unwrap();
        let names: Vec<String> = s.iter().map(|s| s.name()).collect();
        assert_eq!(names, ["x.e_nm", "y.e_nm", "z.e_nm", "x.y_nm", "y.y_nm", "z.y_nm", "x.u_v", "y.u_v", "z.u_v"]);
        assert_eq!(Signal::parse_list("y.e_nm,state,y.e_nm", THREE).unwrap().len(), 2, "each once");
        assert!(Signal::parse_list("u_v", WALKING).unwrap_err().0.contains("u_hz"));
        assert!(Signal::parse_list("y.e_nm", WALKING).unwrap_err().0.contains("no y"));
        assert!(Signal::parse_list("alpha_rad", THREE).unwrap_err().0.contains("walking piezo's"));
        assert!(Signal::parse_list("e_mm", THREE).unwrap_err().0.contains("unknown signal 'e_mm'"));
        assert!(Signal::parse_list("", THREE).is_err());
        for s in Signal::every(THREE).into_iter().chain(Signal::every(WALKING)) {
            assert_eq!(Signal::from_id(s.id()), Some(s));
        }
        assert_eq!(Signal::every(WALKING).len(), 13 + 7);
        assert_eq!(Signal::every(THREE).len(), 18 + 7);
        assert_eq!(Quantity::Wake.unit(), "us");
        assert_eq!(Quantity::Trial.unit(), "");
    }

    #[test]
    fn values_come_from_their_fields() {
        let mut s = TelemetrySample { e_nm: 1.5, volts: [0.1, 0.2, 0.3, 0.4], ..Default::default() };
        s.more_axes[1].e_nm = -2.0;
        let stamps = Stamps { wake_late_ns: 2500, exec_ns: 0, state: 3, fault: 7 };
        let v = |n: &str| Signal::parse_list(n, THREE).unwrap()[0].value(&s, &stamps);
        assert_eq!((v("x.e_nm"), v("z.e_nm"), v("y.u_v")), (1.5, -2.0, 0.2));
        assert_eq!((v("wake_us"), v("state"), v("fault")), (2.5, 3.0, 7.0));
    }

    #[test]
    fn triggers_parse_round_trip_and_cross_once() {
        let t = Trigger::parse("e_nm>50", THREE).unwrap();
        assert_eq!(t.to_string(), "x.e_nm>50");
        assert_eq!(Trigger::from_wire(t.wire()), Some(t));
        let t = Trigger::parse("y.e_nm<>-2.5", THREE).unwrap();
        assert_eq!(
            t,
            Trigger::Threshold {
                signal: Signal { quantity: Quantity::Error, axis: Axis::Y },
                edge: Edge::Either,
                level: -2.5
            }
        );
        assert_eq!(Trigger::from_wire(t.wire()), Some(t));
        assert_eq!(Trigger::parse("wake_us>100", THREE).unwrap().to_string(), "wake_us>100");
        for kind in ["immediate", "command", "fault", "trial"] {
            let t = Trigger::parse(kind, THREE).unwrap();
            assert_eq!((t.to_string(), Trigger::from_wire(t.wire())), (kind.to_owned(), Some(t)));
        }
        assert!(Trigger::parse("trial", WALKING).is_err());
        assert!(Trigger::parse("e_nm>fifty", THREE).unwrap_err().0.contains("not a finite number"));
        assert!(Trigger::parse("e_nm=5", THREE).is_err());
        assert!(Edge::Rising.crossed(49.0, 50.0, 50.0) && !Edge::Rising.crossed(50.0, 51.0, 50.0));
        assert!(Edge::Falling.crossed(1.0, -1.0, 0.0) && !Edge::Falling.crossed(-1.0, 1.0, 0.0));
        assert!(Edge::Either.crossed(-1.0, 1.0, 0.0) && Edge::Either.crossed(1.0, -1.0, 0.0));
        assert!(!Edge::Either.crossed(f64::NAN, 1.0, 0.0));
    }
}
