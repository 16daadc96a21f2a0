//! The IPC thread's side of wave tables: a wave arrives in parts (a
//! command carries 4096 numbers), is joined, decoded, compiled and checked
//! against the profile here — whoever sent it, before anything reaches
//! the learners — and is kept as the loaded wave until `wave-start` hands
//! it to them. A part out of order or of another upload ends the upload
//! with a clear refusal; nothing of it is kept.

use std::sync::Arc;

use protocol::{Reject, Rejection, WAVE_PARTS};
use wave::{Compiled, WaveError};

use crate::config::IicLoop;

/// An upload under way.
#[derive(Debug)]
struct Upload {
    token: u32,
    parts: u32,
    next: u32,
    data: Vec<f64>,
}

#[derive(Debug)]
pub struct WaveDesk {
    iic: IicLoop,
    rate_hz: f64,
    upload: Option<Upload>,
    loaded: Option<Arc<Compiled>>,
    /// Whether the loaded wave is the one the learners play.
    playing: bool,
}

impl WaveDesk {
    pub fn new(iic: IicLoop, rate_hz: f64) -> Self {
        Self { iic, rate_hz, upload: None, loaded: None, playing: false }
    }

    /// Part `part` of `parts` of upload `token`; the last loads the wave.
    pub fn part(&mut self, part: u32, parts: u32, token: u32, data: Vec<f64>) -> Result<String, Rejection> {
        let fresh = (part == 0).then(|| Upload { token, parts, next: 0, data: Vec::new() });
        // Taken out: a part that is not the one expected ends the upload.
        let expected =
            fresh.or_else(|| self.upload.take()).filter(|u| u.token == token && u.parts == parts && u.next == part);
        let Some(mut u) = expected else {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!(
                    "part {part} of {parts} (upload {token}) is not the one expected: send the wave again from part 0"
                ),
            ));
        };
        debug_assert!(parts <= WAVE_PARTS, "decoding bounds the parts");
        u.data.extend_from_slice(&data);
        u.next += 1;
        if u.next < parts {
            self.upload = Some(u);
            return Ok(format!("part {} of {parts} taken", part + 1));
        }
        let file = wave::wire::decode(&u.data).map_err(rejection)?;
        if file.cycles != 0 {
            return Err(Rejection::new(
                Reject::NotApplicable,
                "cycles must be 0: the IIC learns a wave period by period and plays it until `wave stop`",
            ));
        }
        let wave = self.iic.wave(&file, self.rate_hz).map_err(rejection)?;
        let text = format!("loaded: {}; `wave start` plays it", describe(&wave));
        (self.loaded, self.playing) = (Some(Arc::new(wave)), false);
        Ok(text)
    }

    /// The loaded wave, for `wave-start`.
    pub fn loaded(&self) -> Result<Arc<Compiled>, Rejection> {
        self.loaded.clone().ok_or_else(|| Rejection::new(Reject::NotApplicable, "no wave is loaded: `wave load` first"))
    }

    /// The learners took it (`true`) or stopped it.
    pub fn set_playing(&mut self, playing: bool) {
        self.playing = playing;
    }

    /// `wave-show`: the loaded wave, and whether it plays.
    pub fn show(&self) -> Result<String, Rejection> {
        let w = self.loaded()?;
        Ok(format!("{}; {}", describe(&w), if self.playing { "playing" } else { "not playing" }))
    }
}

/// A wave in a reply's few words: its axes, period, clocks.
fn describe(w: &Compiled) -> String {
    let axes: Vec<&str> = (0..3).filter(|&i| w.axes[i].is_some()).map(|i| wave::AXES[i].name()).collect();
    let mut s = format!(
        "{} over {} cycles ({:.4} s)",
        axes.join(","),
        w.period_samples(),
        w.period_samples() as f64 / w.rate_hz
    );
    if let Some(c) = w.clocks {
        s += &format!(", raster {}x{} clocked", c.pixels, c.lines);
    }
    s
}

fn rejection(e: WaveError) -> Rejection {
    let code = match e {
        WaveError::Wire(_) => Reject::Length,
        WaveError::Invalid { .. } | WaveError::Limit { .. } => Reject::OutOfRange,
    };
    Rejection::new(code, e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// The default nanopositioner's desk, and a sine wave's wire form.
    fn desk_and_wave() -> (WaveDesk, Vec<f64>) {
        let text = include_str!("../../../../deploy/nanopositioner-iic.toml");
        let p = Config::parse(text).unwrap().check().unwrap().nanopositioner().unwrap();
        let text =
            "[x]\nsegments = [{ kind = \"sine\", amplitude_nm = 1000.0, frequency_hz = 100.0, duration_s = 0.1 }]";
        let file: wave::WaveFile = toml::from_str(text).unwrap();
        (WaveDesk::new(p.iic, p.common.rate.hz()), wave::wire::encode(&file).unwrap())
    }

    #[test]
    fn parts_in_order_load_the_wave() {
        let (mut desk, numbers) = desk_and_wave();
        let (a, b) = numbers.split_at(3);
        assert_eq!(desk.part(0, 2, 7, a.to_vec()).unwrap(), "part 1 of 2 taken");
        assert!(desk.part(1, 2, 7, b.to_vec()).unwrap().starts_with("loaded: x over 2000 cycles"));
        assert!(desk.show().unwrap().ends_with("not playing"));
    }

    #[test]
    fn a_part_out_of_order_or_of_another_upload_ends_the_upload_and_loads_nothing() {
        let (mut desk, numbers) = desk_and_wave();
        let (a, rest) = numbers.split_at(3);
        let (b, c) = rest.split_at(3);
        // The second part skipped.
        desk.part(0, 3, 7, a.to_vec()).unwrap();
        let skipped = desk.part(2, 3, 7, c.to_vec()).unwrap_err();
        assert_eq!(skipped.code, Reject::OutOfRange);
        assert!(skipped.reason.contains("part 2 of 3 (upload 7) is not the one expected"), "{}", skipped.reason);
        // The upload is gone: its second part is not taken either.
        assert!(desk.part(1, 3, 7, b.to_vec()).is_err(), "nothing of the ended upload is kept");
        // A part of another upload in between ends this one too.
        desk.part(0, 3, 7, a.to_vec()).unwrap();
        assert!(desk.part(1, 3, 8, b.to_vec()).is_err());
        assert!(desk.part(1, 3, 7, b.to_vec()).is_err());
        assert!(desk.loaded().is_err(), "nothing was loaded");
        // Sent again from part 0, in order, it loads.
        desk.part(0, 3, 9, a.to_vec()).unwrap();
        desk.part(1, 3, 9, b.to_vec()).unwrap();
        assert!(desk.part(2, 3, 9, c.to_vec()).unwrap().starts_with("loaded:"));
    }
}
