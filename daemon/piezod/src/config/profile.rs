//! The profile's types: the sections of a stage's TOML file, their paper
//! defaults, reading and parsing. `Config::check` (in `check.rs`)
//! validates it.

use std::path::Path;

use control_core::design::{
    ActuatorParams, DvrcDesignParams, PiParams, QFilterParams, RepetitiveParams, WalkingPiezoPlant, ZpetcOptions,
};
use serde::{Deserialize, Serialize};
use sim_hal::{NanopositionerSimParams, WalkingPiezoSimParams};

use profile_bounds::{Bound, Bounded};

use super::blackbox::BlackboxConfig;
use super::iic::IicConfig;
use super::rate::Rate;
use crate::error::ConfigError;
use crate::rt::OverrunPolicy;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Which stage the profile describes.
    pub stage: StageKind,
    #[serde(rename = "loop")]
    pub rt_loop: LoopConfig,
    pub plant: WalkingPiezoPlant,
    pub feedback: PiParams,
    pub learning: ZpetcOptions,
    pub q_filter: QFilterParams,
    pub repetitive: RepetitiveParams,
    pub actuator: ActuatorParams,
    pub reference: ReferenceConfig,
    /// The daemon: real-time settings, fault limits, safe stop.
    pub daemon: DaemonConfig,
    /// The simulated stage (`--hal sim`, `piezoctl simulate`).
    pub sim: WalkingPiezoSimParams,
    /// Robust IIC (nanopositioner profiles).
    pub iic: IicConfig,
    /// The simulated nanopositioner axis.
    pub nanopositioner: NanopositionerSimParams,
    pub design: DesignConfig,
    /// The EtherCAT rig (`--hal ethercat` / `ethercat-emulated`).
    pub ethercat: hal_ethercat::EthercatConfig,
    /// The EtherCAT emulator (`--hal ethercat-emulated`).
    pub emulator: EmulatorConfig,
    /// The flight recorder.
    pub blackbox: BlackboxConfig,
}

/// Longest stop ramp: well inside the units' `TimeoutStopSec=5s`.
pub const MAX_STOP_RAMP_S: f64 = 2.0;

/// Largest profile file piezod reads (the shipped ones are < 10 KiB).
pub const MAX_PROFILE_BYTES: u64 = 1 << 20;

/// The in-process EtherCAT emulator's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorConfig {
    /// The EL5101's counter when the stage's encoder reads 0 (near 65535:
    /// the counter wraps early in the run).
    pub encoder_preset_counts: u16,
    /// The emulated terminals' sync error counter limit (0x10F1:02): each
    /// SYNC0 without a frame adds 3 once two have passed, each frame takes
    /// 1 off, and a terminal in OP at the limit leaves it (0x001A). The
    /// slave stack's default, 4, is what a real terminal holds an RT host
    /// to (one missed frame); a host that is not one (CI, a laptop) needs
    /// room for its scheduling: 1200 lets 100 ms without frames pass at
    /// 4 kHz, and still catches a bring-up that pauses them longer.
    pub sync_error_limit: u16,
    /// A fault the emulator injects, for testing the fault handling.
    pub fault: Option<EmulatedFault>,
    /// A CSV file of what the terminals saw: every process-data frame's DAC
    /// words and leg volts, the moment the EL4134 drops them (`dropped`: its
    /// watchdog, a sync error), the fault's start and end (absolute; written
    /// off the RT thread).
    pub wire_log: Option<std::path::PathBuf>,
    /// Foreign frames the wire carries beside each reply (VLAN-tagged,
    /// truncated, duplicated, unknown index), for testing that they never
    /// reach ethercrab.
    pub foreign_frames: u8,
    /// ESI files (Beckhoff's XML device descriptions): each emulated
    /// terminal one of them describes — same product and revision — takes
    /// its SyncManagers, PDOs, default assignment and DC mode from it
    /// instead of the emulator's own data.
    pub esi: Vec<std::path::PathBuf>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            encoder_preset_counts: 0,
            sync_error_limit: ecat_emu::firmware::DEFAULT_SYNC_ERROR_LIMIT,
            fault: None,
            wire_log: None,
            foreign_frames: 0,
            esi: Vec::new(),
        }
    }
}

/// The range of each of its numbers.
impl Bounded for EmulatorConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("encoder_preset_counts", 0.0, 65535.0),
        Bound::new("sync_error_limit", 0.0, 65535.0),
        Bound::new("foreign_frames", 0.0, 8.0),
    ];
}

/// A fault the EtherCAT emulator injects `at_s` after start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatedFault {
    pub at_s: f64,
    pub kind: EmulatedFaultKind,
    /// The subdevice position it concerns (unused for lost frames).
    #[serde(default)]
    pub position: u16,
    /// How long it lasts (s); none: for good. Only faults that can pass by
    /// themselves (lose-frames, silence, lose-mapping, freeze-inputs): a
    /// terminal out of OP or a clock off stays so until re-initialised.
    #[serde(default)]
    pub for_s: Option<f64>,
    /// lose-frames only: exactly this many process-data frames, then none
    /// (what `ethercat.max_missed_frames` rides through, or not).
    #[serde(default)]
    pub frames: Option<u32>,
}

/// The range of each of its numbers.
impl Bounded for EmulatedFault {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("at_s", 0.0, 1e6),
        Bound::new("position", 0.0, 15.0),
        Bound::new("for_s", 1e-3, 1e6),
        Bound::new("frames", 1.0, 1e6),
    ];
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EmulatedFaultKind {
    /// Every frame from then on is lost.
    LoseFrames,
    /// The terminal stops answering at all.
    Silence,
    /// The terminal loses its process-data mapping: it answers its AL
    /// status, but the working counter falls short.
    LoseMapping,
    /// The terminal drops to SAFE-OP with an error.
    LeaveOp,
    /// The terminal's inputs stop updating.
    FreezeInputs,
    /// The terminal's clock jumps by 1 ms.
    ClockJump,
    /// The segment's supply fails (`position` is ignored): every frame is
    /// lost, every terminal drops its outputs to 0 V and comes back, when
    /// `for_s` has passed, as at power-on — INIT, without its station
    /// address — answering frames again.
    PowerCycle,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    pub sample_rate_hz: f64,
    /// On target: the reference held still and |reference − position| ≤
    /// this window for `on_target_settle_s` (every axis; `piezoctl set
    /// --axis A on-target` changes one at run time).
    pub on_target_window_nm: f64,
    pub on_target_settle_s: f64,
}

/// The range of each of its numbers.
impl Bounded for LoopConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("sample_rate_hz", 100.0, 100_000.0),
        Bound::new("on_target_window_nm", ON_TARGET_WINDOW_NM.0, ON_TARGET_WINDOW_NM.1),
        Bound::new("on_target_settle_s", ON_TARGET_SETTLE_S.0, ON_TARGET_SETTLE_S.1),
    ];
}

/// The on-target window's range (nm) and the settling time's (s), for the
/// profile and the run-time request alike.
pub const ON_TARGET_WINDOW_NM: (f64, f64) = (1e-3, 1e6);
pub const ON_TARGET_SETTLE_S: (f64, f64) = (0.0, 10.0);

impl Default for LoopConfig {
    fn default() -> Self {
        Self { sample_rate_hz: 4000.0, on_target_window_nm: 10.0, on_target_settle_s: 0.01 }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageKind {
    /// Walking piezo actuator, DVRC family, 4 kHz.
    #[default]
    WalkingPiezo,
    /// Nanopositioner x axis, robust IIC, 20 kHz.
    Nanopositioner,
}

/// How piezod runs the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Names this daemon instance (systemd instance, IPC service prefix).
    pub instance: String,
    /// The HAL backend that drives the stage (`piezod run --hal` overrides).
    pub hal: HalBackend,
    /// SCHED_FIFO priority of the RT thread (1–99).
    pub rt_priority: i32,
    /// CPU the RT thread is pinned to; none: no pinning.
    pub rt_cpu: Option<usize>,
    pub rt_stack_kib: usize,
    pub overrun_policy: OverrunPolicy,
    /// More consecutive overruns than this is a fault.
    pub max_consecutive_overruns: u64,
    /// A wake-up later than this many periods is not caught up: the missed
    /// cycles are skipped and counted (with `--require-rt` or on hardware:
    /// a fault at once).
    pub max_lateness_periods: u64,
    /// Largest credible encoder change per cycle.
    pub encoder_jump_limit_nm: f64,
    /// Largest |reference − position| before the loop faults (LinuxCNC's
    /// FERROR). Unset: the stage's default (10 µm for the walking piezo, 6 µm for the nanopositioner).
    pub following_error_limit_nm: Option<f64>,
    /// Cycles of an unchanged encoder count while moving that mean "stuck" (0: off).
    pub encoder_stuck_cycles: u64,
    /// Voltage every DAC channel is driven to on fault and stop.
    pub safe_v: f64,
    /// Time of the ramp to the safe voltage on a stop.
    pub stop_ramp_s: f64,
    /// In Fault, how long the device may leave the safe outputs unconfirmed
    /// (every cycle's write refused or its frame lost) before piezod calls
    /// the link dead and ends (exit 3, saying so).
    pub dead_link_s: f64,
    /// Interval of the live summary and the systemd STATUS line.
    pub summary_interval_s: f64,
}

/// The range of each of its numbers.
impl Bounded for DaemonConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("rt_priority", 1.0, 99.0),
        Bound::new("rt_cpu", 0.0, 1023.0),
        Bound::new("rt_stack_kib", 256.0, 65_536.0),
        Bound::new("max_consecutive_overruns", 1.0, 10_000.0),
        Bound::new("max_lateness_periods", 1.0, 100_000.0),
        Bound::new("encoder_jump_limit_nm", 1.0, 1e6),
        Bound::new("encoder_stuck_cycles", 0.0, 1e7).or_off(0.0, "the stuck-encoder fault"),
        Bound::new("following_error_limit_nm", 1.0, 1e6),
        Bound::new("safe_v", -1000.0, 1000.0),
        // The systemd units stop with TimeoutStopSec=5s: the ramp and the
        // teardown must fit (a test reads the units).
        Bound::new("stop_ramp_s", 0.0, MAX_STOP_RAMP_S),
        Bound::new("dead_link_s", 0.01, 10.0),
        Bound::new("summary_interval_s", 0.1, 3600.0),
    ];
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            instance: "walking-piezo".into(),
            hal: HalBackend::Sim,
            rt_priority: 80,
            rt_cpu: None,
            rt_stack_kib: 512,
            overrun_policy: OverrunPolicy::CatchUp,
            max_consecutive_overruns: 10,
            max_lateness_periods: 40,
            encoder_jump_limit_nm: 5000.0,
            following_error_limit_nm: None,
            encoder_stuck_cycles: 2000,
            safe_v: 0.0,
            stop_ramp_s: 0.1,
            dead_link_s: 0.5,
            summary_interval_s: 1.0,
        }
    }
}

/// The backends piezod can drive a stage with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum HalBackend {
    /// The simulated stage of the profile's `[sim]` / `[nanopositioner]`
    /// section, paced in real time.
    #[default]
    Sim,
    /// The walking piezo's rig on EtherCAT (ethercrab, raw socket on
    /// `ethercat.interface`).
    Ethercat,
    /// The same backend, through the in-process EtherCAT emulator with the
    /// simulated stage behind it: the EtherCAT path without hardware.
    EthercatEmulated,
}

/// The motion the stage runs when the daemon starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    /// Ramp velocity from the position at start (paper: 10 µm/s).
    pub velocity_um_s: f64,
    /// Soft travel limits (LinuxCNC's MIN_LIMIT/MAX_LIMIT): setpoints beyond
    /// them are refused, a ramp that reaches one stops there and holds.
    pub min_position_nm: f64,
    pub max_position_nm: f64,
}

/// The range of each of its numbers.
impl Bounded for ReferenceConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("velocity_um_s", -10_000.0, 10_000.0),
        Bound::new("min_position_nm", -1e9, 1e9),
        Bound::new("max_position_nm", -1e9, 1e9),
    ];
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self { velocity_um_s: 10.0, min_position_nm: -5e6, max_position_nm: 5e6 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DesignConfig {
    /// Points of the DC-to-Nyquist grid on which criterion (8) is checked.
    pub criterion_grid_points: usize,
}

/// The range of each of its numbers.
impl Bounded for DesignConfig {
    const BOUNDS: &'static [Bound] =
        &[Bound::new("criterion_grid_points", 2.0, control_core::design::MAX_GRID_POINTS as f64)];
}

impl Default for DesignConfig {
    fn default() -> Self {
        Self { criterion_grid_points: 20_001 }
    }
}

impl Config {
    /// Reads and parses a profile; [`check`](Self::check) validates it.
    /// A profile is a regular file of at most [`MAX_PROFILE_BYTES`]
    /// (`/dev/urandom`, a FIFO or a huge file is refused before it is read)
    /// whose last line ends with a newline.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        use protocol::bounded_file::{self, BoundedReadError, Links};
        let parse = |message: String| ConfigError::Parse { path: path.to_owned(), message };
        let bytes = bounded_file::read(path, MAX_PROFILE_BYTES, Links::Follow).map_err(|e| match e {
            BoundedReadError::Io(source) => ConfigError::Io { path: path.to_owned(), source },
            BoundedReadError::NotRegular => parse("not a regular file: a profile is a TOML file".into()),
            too_large => parse(format!("{too_large}: a profile is at most {MAX_PROFILE_BYTES} bytes")),
        })?;
        let text = String::from_utf8(bytes).map_err(|e| parse(format!("not UTF-8: {e}")))?;
        // A text file ends with a newline (every editor writes one); one
        // cut short mid-line (an interrupted copy, a full disk) may still
        // parse, with a number cut to fewer digits.
        if !text.is_empty() && !text.ends_with('\n') {
            return Err(parse(
                "the file does not end with a newline: it may have been cut short, and what a cut-short \
                 profile lost would run on defaults; if it is whole, end its last line with a newline"
                    .into(),
            ));
        }
        Self::parse(&text).map_err(parse)
    }

    /// Parses a profile. It must name its stage: an empty file, or one
    /// that forgot `stage`, is not silently the walking piezo.
    pub fn parse(text: &str) -> Result<Self, String> {
        let table: toml::Table = toml::from_str(text).map_err(|e: toml::de::Error| e.to_string())?;
        if !table.contains_key("stage") {
            return Err("no stage: the profile must say stage = \"walking-piezo\" or stage = \"nanopositioner\" \
                 (the shipped profiles in deploy/ are complete examples)"
                .into());
        }
        toml::from_str(text).map_err(|e: toml::de::Error| e.to_string())
    }

    /// The loop's rate: the one place the profile's `loop.sample_rate_hz`
    /// is read.
    pub fn rate(&self) -> Rate {
        Rate::from_hz(self.rt_loop.sample_rate_hz)
    }

    /// The telemetry ring's length: one second, as long as the IPC thread
    /// may stall unnoticed.
    pub(super) fn telemetry_samples(&self) -> usize {
        self.rate().samples_in(1.0)
    }

    /// The walking piezo's design inputs at the loop's rate.
    pub(super) fn dvrc_design_params(&self) -> DvrcDesignParams {
        DvrcDesignParams {
            sample_rate_hz: self.rate().hz(),
            plant: self.plant.clone(),
            feedback: self.feedback,
            learning: self.learning,
            q_filter: self.q_filter,
            repetitive: self.repetitive.clone(),
            criterion_grid_points: self.design.criterion_grid_points,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_or_stageless_profile_is_refused() {
        for text in ["", "[q_filter]\ntaps = 101\n"] {
            assert!(Config::parse(text).unwrap_err().starts_with("no stage:"), "{text}");
        }
    }

    #[test]
    fn a_stage_alone_is_the_paper() {
        let c = Config::parse("stage = \"walking-piezo\"\n").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.q_filter.taps, 101);
        assert_eq!(c.plant.c, 14.9e9);
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_name() {
        let e = Config::parse("stage = \"walking-piezo\"\n[q_filter]\ntap = 101\n").unwrap_err().to_string();
        assert!(e.contains("tap"), "{e}");
        let e = Config::parse("stage = \"walking-piezo\"\n[nonsense]\n").unwrap_err().to_string();
        assert!(e.contains("nonsense"), "{e}");
    }

    #[test]
    fn wrong_types_are_rejected() {
        assert!(Config::parse("stage = \"walking-piezo\"\n[q_filter]\ntaps = \"many\"\n").is_err());
        assert!(Config::parse("stage = \"walking-piezo\"\n[q_filter]\nwindow = \"kaiser\"\n").is_err());
        assert!(Config::parse("stage = \"walking-piezo\"\n[repetitive]\ndelay_variation_samples = -5\n").is_err());
    }

    #[test]
    fn shipped_nanopositioner_profile_is_the_paper() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/nanopositioner-iic.toml");
        let c = Config::load(&path).unwrap();
        assert_eq!(c.stage, StageKind::Nanopositioner);
        assert_eq!(c.rt_loop.sample_rate_hz, 20_000.0);
        assert_eq!(c.iic, IicConfig::default());
        assert_eq!(c.nanopositioner, NanopositionerSimParams::default());
    }

    #[test]
    fn shipped_profile_parses_and_is_the_paper() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/walking-piezo-dvrc.toml");
        assert_eq!(Config::load(&path).unwrap(), Config::default());
    }

    #[test]
    fn a_profile_cut_mid_line_is_refused() {
        let path = std::env::temp_dir().join(format!("piezod-unit-{}-cut.toml", std::process::id()));
        // `travel_nm = 9000.0` cut after two digits still parses, as 90 nm.
        std::fs::write(&path, "stage = \"nanopositioner\"\n[iic]\ntravel_nm = 90").unwrap();
        let e = Config::load(&path).unwrap_err().to_string();
        assert!(e.contains("does not end with a newline: it may have been cut short"), "{e}");
        std::fs::write(&path, "stage = \"nanopositioner\"\n[iic]\ntravel_nm = 9000.0\n").unwrap();
        assert_eq!(Config::load(&path).unwrap().iic.travel_nm, 9000.0);
        let _ = std::fs::remove_file(&path);
    }
}
