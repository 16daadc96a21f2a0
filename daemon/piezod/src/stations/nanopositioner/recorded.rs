//! A nanopositioner change as the flight recorder keeps it, and back: the
//! buffers a load plays (exact, as arrays), the sizes of the storage the
//! others hand over (their contents do not reach the outputs).

use control_core::rt::Biquad;
use protocol::Axis;
use serde_json::json;

use super::link::{FeedbackCoefficients, ToAxis, ToRt};
use crate::rt::{ChangeRecord, Recorded};

/// The flight recorder's names of the three messages (an acquisition's
/// is "iic-record", the name dumps have always had).
pub const LOAD: &str = "iic-load";
pub const SPARE: &str = "iic-spare";
pub const ACQUIRE: &str = "iic-record";
pub const TRIGGER: &str = "iic-trigger";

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
            // The spec in serde's form: its f64 fields travel as JSON
            // numbers, which `serde_json` (with `float_roundtrip`) gives back bit for bit.
            ToRt::Trigger { line, trigger } => {
                ChangeRecord::new(TRIGGER, json!({ "axis": axis, "len": 0, "line": line, "trigger": trigger }))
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
            TRIGGER => ToRt::Trigger {
                line: u32::try_from(uint("line")?).map_err(|e| e.to_string())?,
                trigger: serde_json::from_value(field("trigger")?.clone()).map_err(|e| format!("{TRIGGER}: {e}"))?,
            },
            other => return Err(format!("{other} is no nanopositioner change")),
        };
        Ok(ToAxis { axis, message })
    }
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
    fn every_trigger_and_its_switching_off_come_back_exactly() {
        use super::super::distance::DistanceTrigger;
        use super::super::line_trigger::{BandTrigger, OnTargetTrigger, TriggerSpec};
        let distance = DistanceTrigger {
            measured: true,
            start_nm: -1_234.567_890_123,
            step_nm: 0.1,
            stop_nm: 1e-300,
            rising: false,
            width: 3,
        };
        let band = BandTrigger { measured: false, min_nm: -0.1, max_nm: 1.0 / 3.0, inside: false };
        let on_target = OnTargetTrigger { window_nm: 2.000_000_000_000_1, settle_cycles: 200 };
        let specs = [TriggerSpec::Distance(distance), TriggerSpec::Band(band), TriggerSpec::OnTarget(on_target)];
        for t in specs.map(Some).into_iter().chain([None]) {
            let change = ToAxis { axis: Axis::Y, message: ToRt::Trigger { line: 5, trigger: t } };
            let back = ToAxis::from_record(&change.record()).unwrap();
            let ToRt::Trigger { line, trigger: got } = back.message else { panic!("not a trigger") };
            assert_eq!((back.axis, line, got), (Axis::Y, 5, t));
        }
    }
}
