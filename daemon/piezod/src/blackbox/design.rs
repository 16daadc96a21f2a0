//! The design's outputs for a dump's header, as the controller stores
//! them: the walking piezo's C_fb (the PI), ZPETC L, FIR Q and high-order
//! RC's W; the nanopositioner's C_fb per axis (its feed-forward is the
//! learner's and changes with every update: the loads it sends are in the
//! recording itself).

use control_core::design::{DiscreteTf, DvrcDesign};
use serde_json::{Value, json};

use crate::config::{NanopositionerProfile, WalkingProfile};
use crate::design_report::DesignSummary;

fn tf(t: &DiscreteTf) -> Value {
    json!({ "num": t.num().coeffs(), "den": t.den().coeffs(), "ts_s": t.ts_s() })
}

/// What the walking piezo's profile designs, or why it could not be described.
pub fn walking(p: &WalkingProfile) -> Value {
    match DvrcDesign::new(&p.design) {
        Ok(d) => json!({
            "c_fb": tf(&d.controller),
            "l": tf(&d.learning.filter),
            "l_preview_samples": d.learning.preview_samples,
            "q_taps": d.q_taps,
            "w": p.design.repetitive.high_order_weights,
            "summary": DesignSummary::new(&p.design, &d),
        }),
        Err(e) => json!({ "error": e.to_string() }),
    }
}

/// What the nanopositioner's profile designs: its trial and each axis's C_fb.
pub fn nanopositioner(p: &NanopositionerProfile) -> Value {
    let axes: Vec<Value> = p.iic.axes.iter().map(|a| json!({ "axis": a.axis.name(), "c_fb": tf(&a.cfb) })).collect();
    json!({ "trial_samples": p.iic.trial_samples, "axes": axes })
}
