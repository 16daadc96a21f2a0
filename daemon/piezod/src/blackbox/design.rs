//! The design's outputs for a dump's header, as the controller stores
//! them: the walking piezo's C_fb (the PI), ZPETC L, FIR Q and high-order
//! RC's W; the nanopositioner's C_fb per axis (its feed-forward is the
//! learner's and changes with every update: the loads it sends are in the
//! recording itself).

use control_core::design::{DiscreteTf, DvrcDesign};
use serde_json::{Value, json};

use crate::config::{Config, IicLoop, StageKind};
use crate::design_report::DesignSummary;

fn tf(t: &DiscreteTf) -> Value {
    json!({ "num": t.num().coeffs(), "den": t.den().coeffs(), "ts_s": t.ts_s() })
}

/// What the profile designs, or why it could not be described.
pub fn outputs(cfg: &Config) -> Value {
    match cfg.stage {
        StageKind::WalkingPiezo => {
            let params = cfg.dvrc_design_params();
            match DvrcDesign::new(&params) {
                Ok(d) => json!({
                    "c_fb": tf(&d.controller),
                    "l": tf(&d.learning.filter),
                    "l_preview_samples": d.learning.preview_samples,
                    "q_taps": d.q_taps,
                    "w": cfg.repetitive.high_order_weights,
                    "summary": DesignSummary::new(&params, &d),
                }),
                Err(e) => json!({ "error": e.to_string() }),
            }
        }
        StageKind::Nanopositioner => match cfg.iic_loop() {
            Ok(IicLoop { trial_samples, axes, .. }) => {
                let axes: Vec<Value> =
                    axes.iter().map(|a| json!({ "axis": a.axis.name(), "c_fb": tf(&a.cfb) })).collect();
                json!({ "trial_samples": trial_samples, "axes": axes })
            }
            Err(e) => json!({ "error": e.to_string() }),
        },
    }
}
