//! The profile by stage: what [`Config::check`] makes of a profile file
//! that passed. The stage is decided here, once; each stage's profile holds
//! its own sections as the code uses them, the loop's [`Rate`] made once,
//! and what every stage shares. What runs is one `match` on [`Profile`].

use control_core::design::{ActuatorParams, DvrcDesignParams};
use sim_hal::{NanopositionerSimParams, WalkingPiezoSimParams};

use super::blackbox::BlackboxConfig;
use super::budget::MemoryBudget;
use super::iic_loop::IicLoop;
use super::profile::{Config, DaemonConfig, EmulatorConfig, HalBackend, ReferenceConfig};
use super::rate::Rate;
use super::rules;
use crate::error::Error;

/// A checked profile, by stage.
#[derive(Debug, Clone)]
pub enum Profile {
    WalkingPiezo(Box<WalkingProfile>),
    Nanopositioner(Box<NanopositionerProfile>),
}

/// What every stage's profile holds.
#[derive(Debug, Clone)]
pub struct Common {
    /// The profile file as read: the flight recorder writes it into every
    /// dump (a replay checks it again), and the sections every stage shares
    /// are read from it.
    pub file: Config,
    pub rate: Rate,
    /// The telemetry ring's length.
    pub telemetry_samples: usize,
    /// Largest |reference − position| before the loop faults: the
    /// profile's, or its stage's default.
    pub following_error_nm: f64,
    /// The seed of the stage's simulator (its `[sim]` or `[nanopositioner]`).
    pub sim_seed: u64,
    /// Protective limits the profile switched off, and combinations known
    /// to perform badly, one sentence each.
    pub warnings: Vec<String>,
    pub memory: MemoryBudget,
}

impl Common {
    /// How piezod runs the loop (`[daemon]`).
    pub fn daemon(&self) -> &DaemonConfig {
        &self.file.daemon
    }

    /// The flight recorder (`[blackbox]`).
    pub fn blackbox(&self) -> &BlackboxConfig {
        &self.file.blackbox
    }

    fn of(
        cfg: &Config,
        default_following_error_nm: f64,
        sim_seed: u64,
        warnings: Vec<String>,
        memory: MemoryBudget,
    ) -> Self {
        Self {
            file: cfg.clone(),
            rate: cfg.rate(),
            telemetry_samples: cfg.telemetry_samples(),
            following_error_nm: cfg.daemon.following_error_limit_nm.unwrap_or(default_following_error_nm),
            sim_seed,
            warnings,
            memory,
        }
    }
}

/// The walking piezo: DVRC and its baselines, on the simulator or EtherCAT.
#[derive(Debug, Clone)]
pub struct WalkingProfile {
    pub common: Common,
    /// Plant, C_fb, L, Q, the repetitive controller and the criterion's grid, at the loop's rate.
    pub design: DvrcDesignParams,
    pub actuator: ActuatorParams,
    pub reference: ReferenceConfig,
    pub sim: WalkingPiezoSimParams,
    /// The backend that drives it.
    pub hal: HalBackend,
    pub ethercat: hal_ethercat::EthercatConfig,
    pub emulator: EmulatorConfig,
}

/// The nanopositioner: robust IIC on one to three simulated axes.
#[derive(Debug, Clone)]
pub struct NanopositionerProfile {
    pub common: Common,
    pub iic: IicLoop,
    pub sim: NanopositionerSimParams,
}

/// The sections only the walking piezo reads.
const WALKING_SECTIONS: &[&str] = &[
    "plant",
    "feedback",
    "learning",
    "q_filter",
    "repetitive",
    "actuator",
    "reference",
    "sim",
    "ethercat",
    "emulator",
];
/// The sections only the nanopositioner reads.
const NANOPOSITIONER_SECTIONS: &[&str] = &["iic", "nanopositioner"];

impl WalkingProfile {
    /// 10 µm: the feedback-only error at 10 µm/s is ≈ 110 nm rms.
    const FOLLOWING_ERROR_NM: f64 = 10_000.0;

    /// `cfg`, whose values are within their bounds, checked as a walking piezo.
    pub(super) fn of(cfg: &Config, mut warnings: Vec<String>) -> Result<Self, Error> {
        rules::other_stage_sections(cfg, NANOPOSITIONER_SECTIONS, "the nanopositioner")?;
        rules::walking(cfg)?;
        warnings.extend(rules::walking_warnings(cfg));
        let memory = MemoryBudget::walking(cfg)?;
        let common = Common::of(cfg, Self::FOLLOWING_ERROR_NM, cfg.sim.seed, warnings, memory);
        Ok(Self {
            design: cfg.dvrc_design_params(),
            actuator: cfg.actuator,
            reference: cfg.reference.clone(),
            sim: cfg.sim.clone(),
            hal: cfg.daemon.hal,
            ethercat: cfg.ethercat.clone(),
            emulator: cfg.emulator.clone(),
            common,
        })
    }
}

impl NanopositionerProfile {
    /// 6 µm: before learning, the feedback alone lags the 5 µm triangle by
    /// up to 3.2 µm; 2/3 of its travel.
    const FOLLOWING_ERROR_NM: f64 = 6_000.0;

    /// `cfg`, whose values are within their bounds, checked as a nanopositioner.
    pub(super) fn of(cfg: &Config, warnings: Vec<String>) -> Result<Self, Error> {
        rules::other_stage_sections(cfg, WALKING_SECTIONS, "the walking piezo")?;
        rules::nanopositioner(cfg)?;
        let memory = MemoryBudget::nanopositioner(cfg)?;
        let iic = IicLoop::of(cfg)?;
        let common = Common::of(cfg, Self::FOLLOWING_ERROR_NM, cfg.nanopositioner.seed, warnings, memory);
        Ok(Self { common, iic, sim: cfg.nanopositioner.clone() })
    }
}

impl Profile {
    /// What every stage has.
    pub fn common(&self) -> &Common {
        match self {
            Self::WalkingPiezo(p) => &p.common,
            Self::Nanopositioner(p) => &p.common,
        }
    }

    /// The walking piezo's profile, or why this is not one.
    pub fn walking(self) -> Result<WalkingProfile, Error> {
        match self {
            Self::WalkingPiezo(p) => Ok(*p),
            Self::Nanopositioner(_) => Err(Error::Invalid(
                "the profile describes the nanopositioner (stage = \"nanopositioner\"), not the walking piezo".into(),
            )),
        }
    }

    /// The nanopositioner's profile, or why this is not one.
    pub fn nanopositioner(self) -> Result<NanopositionerProfile, Error> {
        match self {
            Self::Nanopositioner(p) => Ok(*p),
            Self::WalkingPiezo(_) => Err(Error::Invalid(
                "the profile describes the walking piezo (stage = \"walking-piezo\"), not the nanopositioner".into(),
            )),
        }
    }
}
