//! `piezoctl set …`: the user's arguments and files turned into the typed
//! [`Request`] (and so the `Command`) a running daemon validates. Arrays come from plain files
//! (numbers separated by white space or commas, `#` comments), so taps
//! exported from MATLAB or NumPy load as they are.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use control_core::design::{QFilterParams, Window};
use serde::{Deserialize, Serialize};

use protocol::{BandSpec, DistanceSpec, Request};

use crate::error::Error;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

#[derive(Debug, Subcommand)]
pub enum SetWhat {
    /// PI feedback K(s) = k (s + 2π f_zc)/s. With a repetitive part the
    /// daemon redesigns L for the new T; checked: loop stable, criterion (8).
    #[command(allow_negative_numbers = true)]
    FeedbackGain {
        k: f64,
        #[arg(default_value_t = 5.0)]
        f_zc_hz: f64,
    },
    /// Repetitive controller on (rearm, clean memory) or off.
    Rc { state: OnOff },
    /// DVRC delay range [m, M] in samples (checked against criterion (8)).
    DelayRange { m: usize, big_m: usize },
    /// Ramp velocity, continuing from where the reference stands.
    #[command(allow_negative_numbers = true)]
    Velocity { um_s: f64 },
    /// A new Q filter: taps from a file, or a windowed low-pass designed
    /// here (as many taps as the running Q; checked against criterion (8)).
    QFilter {
        #[arg(long, conflicts_with = "cutoff_hz")]
        taps_file: Option<PathBuf>,
        #[arg(long)]
        cutoff_hz: Option<f64>,
        #[arg(long, default_value_t = QFilterParams::default().taps)]
        taps: usize,
        #[arg(long, default_value_t = 4000.0)]
        sample_rate_hz: f64,
    },
    /// A new learning filter L from a TOML file with `num`, `den` (ascending
    /// powers of z⁻¹) and `preview_samples` (checked against criterion (8)).
    LearningFilter { file: PathBuf },
    /// Leave the Fault state and start over from where the stage stands.
    ClearFault,
    /// Nanopositioner: IIC learning on or off (the feed-forward stays).
    IicLearning { state: OnOff },
    /// Nanopositioner: feed-forward to zero, learning anew (identifying
    /// first when there is no model).
    IicReset,
    /// Nanopositioner: ρ per DFT bin of the trial (N/2 + 1 values) from a file.
    IicRho { file: PathBuf },
    /// Nanopositioner: φ per DFT bin from a file.
    IicPhi { file: PathBuf },
    /// Nanopositioner: triangle amplitude (nm) and frequency (Hz; 0 keeps
    /// it). The learned feed-forward scales with the amplitude; a new trial
    /// length identifies G_m anew.
    #[command(allow_negative_numbers = true)]
    Triangle {
        amplitude_nm: f64,
        #[arg(default_value_t = 0.0)]
        frequency_hz: f64,
    },
    /// Nanopositioner: triangle periods per trial (a new trial length
    /// identifies G_m anew).
    Trial { periods: usize },
    /// Walking piezo: move to this position at `--speed-um-s` (default: the
    /// current speed), then hold. Nanopositioner: the centre of the
    /// reference (the setpoint when the amplitude is 0).
    #[command(allow_negative_numbers = true)]
    Setpoint {
        nm: f64,
        #[arg(long, default_value_t = 0.0)]
        speed_um_s: f64,
        /// Then wait until the axis is on target there (exit 3 if it is not
        /// within --timeout).
        #[arg(long)]
        wait_on_target: bool,
        /// Seconds --wait-on-target waits.
        #[arg(long, default_value_t = 5.0, requires = "wait_on_target")]
        timeout: f64,
    },
    /// The axis's on-target window (nm) and settling time (s): on target
    /// once its reference holds still and the position has stayed within
    /// the window of it that long.
    OnTarget { window_nm: f64, settle_s: f64 },
    /// Nanopositioner: a position-distance trigger on digital line LINE
    /// (3 to 7): a pulse each time the axis's reference (or, with
    /// --measured, its measured position) passes the next of START, START +
    /// STEP, … up to STOP, while it rises (or, with --falling, falls).
    #[command(allow_negative_numbers = true)]
    TriggerDistance {
        line: u32,
        start_nm: f64,
        step_nm: f64,
        stop_nm: f64,
        #[arg(long)]
        measured: bool,
        #[arg(long)]
        falling: bool,
        /// The pulse's length: whole cycles (default one at 20 kHz).
        #[arg(long, default_value_t = 50e-6)]
        width_s: f64,
    },
    /// Nanopositioner: digital line LINE (3 to 7) high while the axis's
    /// measured position (or, with --reference, its reference) lies inside
    /// [MIN, MAX] (or, with --outside, outside it).
    #[command(allow_negative_numbers = true)]
    TriggerBand {
        line: u32,
        min_nm: f64,
        max_nm: f64,
        #[arg(long)]
        reference: bool,
        #[arg(long)]
        outside: bool,
    },
    /// Nanopositioner: digital line LINE (3 to 7) high while the axis is on
    /// target (its window and settling time, as `set on-target` sets them).
    TriggerOnTarget { line: u32 },
    /// Nanopositioner: line LINE's trigger (of whatever kind) off.
    TriggerOff { line: u32 },
}

/// The file format of `set learning-filter` (and `piezoctl design --export-learning`).
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningFile {
    /// Ascending powers of z⁻¹.
    pub num: Vec<f64>,
    pub den: Vec<f64>,
    pub preview_samples: usize,
}

impl SetWhat {
    /// The request this asks for; files are read here.
    pub fn request(&self) -> Result<Request, Error> {
        let on = |s: &OnOff| matches!(s, OnOff::On);
        let nonzero = |v: f64| (v != 0.0).then_some(v);
        Ok(match self {
            SetWhat::FeedbackGain { k, f_zc_hz } => Request::FeedbackGain { k: *k, f_zc_hz: *f_zc_hz },
            SetWhat::Rc { state } => Request::Repetitive { enabled: on(state) },
            SetWhat::DelayRange { m, big_m } => Request::DelayRange { min_samples: *m, max_samples: *big_m },
            SetWhat::Velocity { um_s } => Request::Velocity { um_s: *um_s },
            SetWhat::QFilter { taps_file: Some(path), .. } => Request::QFilter { taps: read_numbers(path)? },
            SetWhat::QFilter { cutoff_hz: Some(cutoff_hz), taps, sample_rate_hz, .. } => {
                let q = QFilterParams { taps: *taps, cutoff_hz: *cutoff_hz, window: Window::Hamming };
                Request::QFilter { taps: q.design(*sample_rate_hz).map_err(|e| Error::Invalid(e.to_string()))? }
            }
            SetWhat::QFilter { .. } => return Err(Error::Invalid("q-filter needs --taps-file or --cutoff-hz".into())),
            SetWhat::LearningFilter { file } => {
                let text = read_text(file)?;
                let l: LearningFile = toml::from_str(&text).map_err(|e| Error::file(file, e))?;
                Request::LearningFilter { num: l.num, den: l.den, preview_samples: l.preview_samples }
            }
            SetWhat::ClearFault => Request::ClearFault,
            SetWhat::IicLearning { state } => Request::IicLearning { enabled: on(state) },
            SetWhat::IicReset => Request::IicReset,
            SetWhat::IicRho { file } => Request::IicRho { rho: read_numbers(file)? },
            SetWhat::IicPhi { file } => Request::IicPhi { phi: read_numbers(file)? },
            SetWhat::Triangle { amplitude_nm, frequency_hz } => {
                Request::Triangle { amplitude_nm: *amplitude_nm, frequency_hz: nonzero(*frequency_hz) }
            }
            SetWhat::Trial { periods } => Request::Trial { periods: *periods },
            SetWhat::Setpoint { nm, speed_um_s, .. } => Request::Setpoint { nm: *nm, speed_um_s: nonzero(*speed_um_s) },
            SetWhat::OnTarget { window_nm, settle_s } => {
                Request::OnTarget { window_nm: *window_nm, settle_s: *settle_s }
            }
            SetWhat::TriggerDistance { line, start_nm, step_nm, stop_nm, measured, falling, width_s } => {
                let (start_nm, step_nm, stop_nm, width_s) = (*start_nm, *step_nm, *stop_nm, *width_s);
                let spec = DistanceSpec { measured: *measured, start_nm, step_nm, stop_nm, rising: !falling, width_s };
                Request::TriggerDistance { line: *line, spec: Some(spec) }
            }
            SetWhat::TriggerBand { line, min_nm, max_nm, reference, outside } => {
                let spec = BandSpec { measured: !reference, min_nm: *min_nm, max_nm: *max_nm, inside: !outside };
                Request::TriggerBand { line: *line, spec }
            }
            SetWhat::TriggerOnTarget { line } => Request::TriggerOnTarget { line: *line },
            SetWhat::TriggerOff { line } => Request::TriggerDistance { line: *line, spec: None },
        })
    }
}

/// The most a request's file may hold: numbers as text for far more taps
/// or bins than any request carries (the daemon bounds those).
const MAX_INPUT_BYTES: u64 = 16 << 20;

/// A request's file as text: a regular file of at most [`MAX_INPUT_BYTES`].
pub(crate) fn read_text(path: &Path) -> Result<String, Error> {
    let bytes = protocol::bounded_file::read(path, MAX_INPUT_BYTES, protocol::bounded_file::Links::Follow)
        .map_err(|e| Error::file(path, e))?;
    String::from_utf8(bytes).map_err(|e| Error::file(path, e))
}

/// Numbers separated by white space or commas; `#` starts a comment.
pub fn read_numbers(path: &Path) -> Result<Vec<f64>, Error> {
    let text = read_text(path)?;
    text.lines()
        .map(|l| l.split('#').next().unwrap_or_default())
        .flat_map(|l| l.split(|c: char| c == ',' || c.is_whitespace()))
        .filter(|w| !w.is_empty())
        .map(|w| w.parse::<f64>().map_err(|e| Error::file(path, format!("'{w}': {e}"))))
        .collect()
}
