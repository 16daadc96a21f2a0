//! The EtherCAT backends of the walking piezo: the rig on a NIC (ethercrab
//! over a raw socket), and the same stack through the in-process emulator
//! with the profile's simulated stage behind its terminals — the EtherCAT
//! path for anyone without hardware, and for the tests. The nanopositioner
//! stays on its simulator: 20 kHz is below the 125 µs Beckhoff terminals
//! need.

use ecat_emu::esc::code;
use ecat_emu::{Rig, RigParams};
use hal_ethercat::{EthercatStage, Transport, Wire};
use sim_hal::{NanopositionerSim, WalkingPiezoSim};

use crate::assemble::Backend;
use crate::config::{Config, EmulatedFault, EmulatedFaultKind, StageKind};
use crate::error::Error;

/// Where the EtherCAT rig's output range comes from, for messages.
const LIMITS_SOURCE: &str = "ethercat.dac (±full_scale_v × amplifier gain + offset, within the amplifier rails)";

fn no_nanopositioner() -> Error {
    Error::Invalid(
        "the nanopositioner runs at 20 kHz, below the 125 µs cycle EtherCAT terminals need: run it with --hal sim"
            .into(),
    )
}

/// A `Backend` for the walking piezo on EtherCAT: `$name`, with
/// `$transport` (an expression of `cfg`) carrying the frames.
macro_rules! ethercat_backend {
    ($(#[$doc:meta])* $ty:ident, $name:literal, harmless = $harmless:literal, |$cfg:ident| $transport:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy)]
        pub struct $ty;

        impl Backend for $ty {
            type Walking = EthercatStage;
            type Nanopositioner = NanopositionerSim;
            const NAME: &'static str = $name;
            const OVERRUNS_HARMLESS: bool = $harmless;

            fn walking(&self, $cfg: &Config) -> Result<EthercatStage, Error> {
                let transport = $transport;
                EthercatStage::open(&$cfg.ethercat, 1.0 / $cfg.rt_loop.sample_rate_hz, transport).map_err(Error::Setup)
            }

            fn nanopositioner(&self, _: &Config) -> Result<NanopositionerSim, Error> {
                Err(no_nanopositioner())
            }

            fn limits_source(&self, _: StageKind) -> &'static str {
                LIMITS_SOURCE
            }
        }
    };
}

ethercat_backend!(
    /// The rig on `ethercat.interface` (needs CAP_NET_RAW).
    Ethercat,
    "ethercat",
    harmless = false,
    |cfg| Transport::RawSocket
);

ethercat_backend!(
    /// ethercrab against the in-process emulator, the `[sim]` stage behind
    /// it. Overruns harm nothing: no hardware, and CI is no RT host.
    EthercatEmulated,
    "ethercat-emulated",
    harmless = true,
    |cfg| Transport::InProcess(Box::new(EmulatedWire::new(cfg)?))
);

/// The emulated rig as ethercrab's wire, with the profile's scheduled fault.
#[derive(Debug)]
pub struct EmulatedWire {
    rig: Rig,
    fault: Option<(u64, EmulatedFault)>,
}

impl EmulatedWire {
    pub fn new(cfg: &Config) -> Result<Self, Error> {
        let sim =
            WalkingPiezoSim::new(&cfg.sim, cfg.rt_loop.sample_rate_hz).map_err(|e| Error::design("simulator", e))?;
        let e = &cfg.ethercat;
        let params = RigParams {
            amplifier_gain_v_per_v: e.dac.amplifier_gain_v_per_v,
            amplifier_offset_v: e.dac.amplifier_offset_v,
            sensor_nm_per_v: e.sensor.nm_per_v,
            sensor_offset_nm: e.sensor.offset_nm,
            encoder_preset_counts: cfg.emulator.encoder_preset_counts,
        };
        let fault = match cfg.emulator.fault {
            Some(f) if usize::from(f.position) > ecat_emu::rig::ADC => {
                return Err(Error::Invalid(format!(
                    "emulator.fault.position = {} is not a terminal of the rig (0…3)",
                    f.position
                )));
            }
            Some(f) => Some(((f.at_s * cfg.rt_loop.sample_rate_hz).round() as u64, f)),
            None => None,
        };
        Ok(EmulatedWire { rig: Rig::new(sim, params), fault })
    }

    fn inject(&mut self, f: EmulatedFault) {
        let at = usize::from(f.position);
        match f.kind {
            EmulatedFaultKind::LoseFrames => self.rig.faults.drop_frames = true,
            EmulatedFaultKind::Silence => self.rig.segment.escs[at].silent = true,
            EmulatedFaultKind::LoseMapping => self.rig.segment.escs[at].lose_mapping(),
            EmulatedFaultKind::LeaveOp => self.rig.segment.escs[at].leave_op(code::SYNC_ERROR),
            EmulatedFaultKind::FreezeInputs => self.rig.faults.frozen[at] = true,
            EmulatedFaultKind::ClockJump => self.rig.segment.escs[at].jump_clock(1_000_000),
        }
    }
}

impl Wire for EmulatedWire {
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        if let Some((frame_no, f)) = self.fault
            && self.rig.process_frames() >= frame_no
        {
            self.fault = None;
            self.inject(f);
        }
        self.rig.pass(frame, now_ns).unwrap_or(false)
    }
}
