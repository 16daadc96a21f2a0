//! A nanopositioner change as the flight recorder keeps it, and back: the
//! buffers a load plays (exact, as arrays), the sizes of the storage the
//! others hand over (their contents do not reach the outputs).

use control_core::rt::Biquad;
use protocol::Axis;
use serde_json::json;

use super::distance::DistanceTrigger;
use super::link::{FeedbackCoefficients, ToAxis, ToRt};
use crate::rt::{ChangeRecord, Recorded};

/// The flight recorder's names of the three messages (an acquisition's
/// is "iic-record", the name dumps have always had).
pub const LOAD: &str = "iic-load";
pub const SPARE: &str = "iic-spare";
pub const ACQUIRE: &str = "iic-record";
pub const DISTANCE: &str = "iic-distance-trigger";

impl Recorded for ToAxis {
    fn record(&self) -> ChangeRecord {
        let axis = self.axis.name();
        match &self.message {
            ToRt::Load { feedforward, reference, clocks, feedback, trial_samples, generation } => {
                let clocks = clocks.map(|c| [c.pixels, c.lines, c.pixel_samples, c.width_samples]);
                let fields = json!({ "axis": axis, "trial_samples": trial_samples, "generation": generation,
                    "len": feedforward.len(), "reference": reference.is_some(), "feedback": feedback.is_some(),
                    "clocks": clocks });
                let mut r = ChangeRecord::new(LOAD, fields).with_array("feedforward", feedforward.clone());
                if let Some(reference) = reference {
                    r = r.with_array("reference", reference.clone());
                }
                if let Some(fb) = feedback {
                    let mut c = vec![fb.gain];
                    fb.sections.iter().for_each(|s| c.extend([s.b0, s.b1, s.b2, s.a1, s.a2]));
                    r = r.with_array("feedback", c);
                }
                r
            }
            ToRt::Spare(b) => ChangeRecord::new(SPARE, json!({ "axis": axis, "len": b.len() })),
            ToRt::Acquire { u, skip_trials, .. } => {
                ChangeRecord::new(ACQUIRE, json!({ "axis": axis, "len": u.len(), "skip_trials": skip_trials }))
            }
            ToRt::Distance { line, trigger } => {
                let spec = trigger.map(|t| {
                    json!({ "measured": t.measured, "rising": t.rising, "width": t.width,
                        "start_nm": t.start_nm, "step_nm": t.step_nm, "stop_nm": t.stop_nm })
                });
                ChangeRecord::new(DISTANCE, json!({ "axis": axis, "len": 0, "line": line, "trigger": spec }))
            }
        }
    }

    /// Its storage allocated anew.
    fn from_record(r: &ChangeRecord) -> Result<Self, String> {
        let field = |name: &str| r.fields.get(name).ok_or_else(|| format!("{}: no field {name}", r.kind));
        let uint = |name: &str| field(name)?.as_u64().ok_or_else(|| format!("{}: {name} is no count", r.kind));
        let array = |name: &str| r.arrays.iter().find(|(n, _)| *n == name).map(|(_, v)| v.clone());
        let axis_name = field("axis")?.as_str().unwrap_or_default();
        let axis = *Axis::ALL.iter().find(|a| a.name() == axis_name).ok_or_else(|| format!("no axis {axis_name}"))?;
        let len = usize::try_from(uint("len")?).map_err(|e| e.to_string())?;
        let message = match r.kind {
            LOAD => ToRt::Load {
                feedforward: array("feedforward").ok_or("a load without its feed-forward")?,
                reference: array("reference"),
                clocks: r.fields.get("clocks").and_then(scan_clocks),
                feedback: array("feedback").map(|c| feedback(&c)).transpose()?,
                trial_samples: usize::try_from(uint("trial_samples")?).map_err(|e| e.to_string())?,
                generation: uint("generation")?,
            },
            SPARE => ToRt::Spare(vec![0.0; len]),
            ACQUIRE => ToRt::Acquire {
                u: vec![0.0; len],
                y: vec![0.0; len],
                skip_trials: u32::try_from(uint("skip_trials")?).map_err(|e| e.to_string())?,
            },
            DISTANCE => ToRt::Distance {
                line: u32::try_from(uint("line")?).map_err(|e| e.to_string())?,
                trigger: r
                    .fields
                    .get("trigger")
                    .filter(|t| !t.is_null())
                    .map(|t| distance(t, uint("line")?))
                    .transpose()?,
            },
            other => return Err(format!("{other} is no nanopositioner change")),
        };
        Ok(ToAxis { axis, message })
    }
}

/// A position-distance trigger's fields. f64 fields travel as JSON numbers,
/// which `serde_json` (with `float_roundtrip`) gives back bit for bit.
fn distance(t: &serde_json::Value, line: u64) -> Result<DistanceTrigger, String> {
    let number = |name: &str| t.get(name).and_then(serde_json::Value::as_f64).ok_or(format!("trigger: no {name}"));
    let flag = |name: &str| t.get(name).and_then(serde_json::Value::as_bool).ok_or(format!("trigger: no {name}"));
    let width = t.get("width").and_then(serde_json::Value::as_u64).and_then(|w| u32::try_from(w).ok());
    Ok(DistanceTrigger {
        line: u32::try_from(line).map_err(|e| e.to_string())?,
        measured: flag("measured")?,
        start_nm: number("start_nm")?,
        step_nm: number("step_nm")?,
        stop_nm: number("stop_nm")?,
        rising: flag("rising")?,
        width: width.ok_or("trigger: no width")?,
    })
}

/// A load's scan clocks: `[pixels, lines, pixel_samples, width_samples]` (absent or null: none).
fn scan_clocks(v: &serde_json::Value) -> Option<wave::ScanClocks> {
    let n: Vec<u32> =
        v.as_array()?.iter().map(|x| x.as_u64().and_then(|x| u32::try_from(x).ok())).collect::<Option<_>>()?;
    let [pixels, lines, pixel_samples, width_samples] = n[..] else { return None };
    Some(wave::ScanClocks { pixels, lines, pixel_samples, width_samples })
}

/// C_fb from its gain and sections, five coefficients each.
fn feedback(c: &[f64]) -> Result<FeedbackCoefficients, String> {
    let (gain, rest) = c.split_first().ok_or("an empty C_fb")?;
    if rest.len() % 5 != 0 {
        return Err("C_fb's sections are not five coefficients each".into());
    }
    let mut sections = heapless::Vec::new();
    for s in rest.chunks_exact(5) {
        let q = Biquad { b0: s[0], b1: s[1], b2: s[2], a1: s[3], a2: s[4] };
        sections.push(q).map_err(|_| "C_fb has more sections than a running loop takes")?;
    }
    Ok(FeedbackCoefficients { gain: *gain, sections })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_load_comes_back_bit_for_bit() {
        let mut sections = heapless::Vec::new();
        sections.push(Biquad { b0: 0.1, b1: -0.2, b2: 1e-300, a1: -1.9, a2: 0.95 }).unwrap();
        let feedback = Some(FeedbackCoefficients { gain: 3.3e-6, sections });
        let clocks = Some(wave::ScanClocks { pixels: 64, lines: 32, pixel_samples: 3, width_samples: 1 });
        let message = ToRt::Load {
            feedforward: vec![f64::MIN_POSITIVE, -0.0, 1.5],
            reference: Some(vec![2.0; 3]),
            clocks,
            feedback,
            trial_samples: 3,
            generation: 7,
        };
        let change = ToAxis { axis: Axis::Z, message };
        let back = ToAxis::from_record(&change.record()).unwrap();
        assert_eq!(back.axis, Axis::Z);
        let (
            ToRt::Load { feedforward: a, feedback: fa, clocks: ca, .. },
            ToRt::Load { feedforward: b, feedback: fb, clocks: cb, generation, .. },
        ) = (&change.message, &back.message)
        else {
            panic!("not a load")
        };
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(fa, fb);
        assert_eq!(ca, cb);
        assert_eq!(*generation, 7);
    }

    #[test]
    fn a_distance_trigger_and_its_switching_off_come_back_exactly() {
        let trigger = DistanceTrigger {
            line: 5,
            measured: true,
            start_nm: -1_234.567_890_123,
            step_nm: 0.1,
            stop_nm: 1e-300,
            rising: false,
            width: 3,
        };
        for t in [Some(trigger), None] {
            let change = ToAxis { axis: Axis::Y, message: ToRt::Distance { line: 5, trigger: t } };
            let back = ToAxis::from_record(&change.record()).unwrap();
            let ToRt::Distance { line, trigger: got } = back.message else { panic!("not a trigger") };
            assert_eq!((back.axis, line, got), (Axis::Y, 5, t));
        }
    }
}
