//! The `[ethercat]` section of a walking-piezo profile: the interface, the
//! cycle's DC shift, the fault limits and the terminal map — which
//! subdevice position is which terminal (vendor, product and revision
//! checked at start-up), the encoder's counter width and the sensor's
//! channel, and the analogue scaling of the amplifier and the sensor.
//! Where each value sits in the process data is not the profile's: the
//! bring-up reads it from each terminal's PDO mapping over CoE
//! (`layout.rs`).

use profile_bounds::{Bound, Bounded};
use serde::{Deserialize, Serialize};

/// Beckhoff's vendor ID and the product codes of the rig's terminals.
pub const BECKHOFF: u32 = 0x0000_0002;
pub const EK1100: u32 = 0x044c_2c52;
pub const EL4134: u32 = 0x1026_3052;
pub const EL5101: u32 = 0x13ed_3052;
pub const EL3102: u32 = 0x0c1e_3052;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EthercatConfig {
    /// The NIC the segment hangs on (raw-socket transport).
    pub interface: String,
    /// The cycle's frame leaves this long after SYNC0 (µs; ethercrab's
    /// `sync0_shift`): the terminals latch inputs and apply outputs at
    /// SYNC0, so the frame finds fresh inputs and its outputs wait for the
    /// next pulse. The loop keeps this phase against the DC time.
    pub cycle_shift_us: f64,
    /// A frame's reply later than this is a fault (µs; below the period,
    /// so the fault lands in the cycle it happens).
    pub frame_timeout_us: f64,
    /// Cycles an input terminal may show the same TxPDO toggle before its
    /// inputs count as stale.
    pub stale_cycles: u32,
    /// Lost or late frames in a row the loop rides through, told that its
    /// inputs are not new (IgH- and SOEM-based controllers do the same);
    /// one more is a fault. A DC terminal at the slave stack's sync error
    /// limit (4) leaves OP at its third SYNC0 without a frame anyway.
    pub max_missed_frames: u32,
    /// Missed frames within one second beyond this are a fault, however
    /// spread out.
    pub max_missed_frames_per_s: u32,
    /// |DC time advance − host clock advance| over one cycle beyond this is
    /// lost DC sync (ns).
    pub dc_tolerance_ns: u64,
    /// Before SYNC0 is switched on, every terminal's system-time difference
    /// to the reference clock (0x092C) must stay below this (ns).
    pub dc_settle_ns: u32,
    /// The DAC terminal's SyncManager watchdog: its outputs drop to 0 V
    /// this long after the last frame (ms).
    pub watchdog_ms: f64,
    pub coupler: Terminal,
    pub dac: DacTerminal,
    pub encoder: EncoderTerminal,
    pub sensor: SensorTerminal,
}

/// A terminal's identity: its position and the identity it must report.
const IDENTITY: [Bound; 4] = [
    Bound::new("position", 0.0, 15.0),
    Bound::new("vendor_id", 0.0, 4_294_967_295.0),
    Bound::new("product_id", 0.0, 4_294_967_295.0),
    Bound::new("revision", 0.0, 4_294_967_295.0),
];

/// The range of each of its numbers (cross-field rules, e.g. the frame timeout below the period, are `validate`'s).
impl Bounded for EthercatConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("cycle_shift_us", 0.0, 1e5),
        Bound::new("frame_timeout_us", 1.0, 1e5),
        Bound::new("stale_cycles", 1.0, 1000.0),
        Bound::new("max_missed_frames", 0.0, 10.0),
        Bound::new("max_missed_frames_per_s", 0.0, 1000.0),
        Bound::new("dc_tolerance_ns", 100.0, 1e7),
        Bound::new("dc_settle_ns", 10.0, 1e7),
        Bound::new("watchdog_ms", 0.1, 6553.5),
    ];
}

/// A subdevice position and the identity expected there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Terminal {
    pub position: u16,
    pub vendor_id: u32,
    pub product_id: u32,
    /// The revision it must report (the SII's revision number, e.g.
    /// 0x00120000 for an EL5101-0000-0018): a terminal's default
    /// process-data layout can differ between revisions. Unset: any.
    pub revision: Option<u32>,
}

/// The range of each of its numbers.
impl Bounded for Terminal {
    const BOUNDS: &'static [Bound] = &IDENTITY;
}

/// The four-channel ±10 V output terminal and the piezo amplifier after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DacTerminal {
    pub position: u16,
    pub vendor_id: u32,
    pub product_id: u32,
    /// As [`Terminal::revision`].
    pub revision: Option<u32>,
    pub full_scale_v: f64,
    /// Leg volts per DAC volt, and leg volts at 0 V out.
    pub amplifier_gain_v_per_v: f64,
    pub amplifier_offset_v: f64,
    /// The amplifier's output rails.
    pub amplifier_min_v: f64,
    pub amplifier_max_v: f64,
}

/// The range of each of its numbers.
impl Bounded for DacTerminal {
    const BOUNDS: &'static [Bound] = &[
        IDENTITY[0],
        IDENTITY[1],
        IDENTITY[2],
        IDENTITY[3],
        Bound::new("full_scale_v", 0.1, 100.0),
        Bound::new("amplifier_gain_v_per_v", 1e-3, 1e3),
        Bound::new("amplifier_offset_v", -1e3, 1e3),
        Bound::new("amplifier_min_v", -1e3, 1e3),
        Bound::new("amplifier_max_v", -1e3, 1e3),
    ];
}

/// The incremental-encoder terminal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderTerminal {
    pub position: u16,
    pub vendor_id: u32,
    pub product_id: u32,
    /// As [`Terminal::revision`].
    pub revision: Option<u32>,
    /// 16 or 32: the MDP 511 maps 0x1602/0x1A03 or 0x1603/0x1A04 are
    /// assigned at start-up.
    pub counter_bits: u32,
    pub nm_per_count: f64,
}

/// The range of each of its numbers.
impl Bounded for EncoderTerminal {
    const BOUNDS: &'static [Bound] = &[
        IDENTITY[0],
        IDENTITY[1],
        IDENTITY[2],
        IDENTITY[3],
        Bound::new("counter_bits", 16.0, 32.0),
        Bound::new("nm_per_count", 1e-6, 1e6),
    ];
}

/// The ±10 V input terminal reading the capacitive sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorTerminal {
    pub position: u16,
    pub vendor_id: u32,
    pub product_id: u32,
    /// As [`Terminal::revision`].
    pub revision: Option<u32>,
    /// The input the sensor is wired to: 1 or 2.
    pub channel: u16,
    pub full_scale_v: f64,
    /// Sensor scale and the displacement at 0 V.
    pub nm_per_v: f64,
    pub offset_nm: f64,
}

/// The range of each of its numbers.
impl Bounded for SensorTerminal {
    const BOUNDS: &'static [Bound] = &[
        IDENTITY[0],
        IDENTITY[1],
        IDENTITY[2],
        IDENTITY[3],
        Bound::new("channel", 1.0, 2.0),
        Bound::new("full_scale_v", 0.1, 100.0),
        Bound::new("nm_per_v", -1e9, 1e9),
        Bound::new("offset_nm", -1e9, 1e9),
    ];
}

impl Default for EthercatConfig {
    fn default() -> Self {
        EthercatConfig {
            interface: "eth1".into(),
            cycle_shift_us: 125.0,
            frame_timeout_us: 200.0,
            stale_cycles: 3,
            max_missed_frames: 2,
            max_missed_frames_per_s: 40,
            dc_tolerance_ns: 20_000,
            dc_settle_ns: 1000,
            watchdog_ms: 100.0,
            coupler: Terminal { position: 0, vendor_id: BECKHOFF, product_id: EK1100, revision: None },
            dac: DacTerminal::default(),
            encoder: EncoderTerminal::default(),
            sensor: SensorTerminal::default(),
        }
    }
}

impl Default for DacTerminal {
    fn default() -> Self {
        DacTerminal {
            position: 1,
            vendor_id: BECKHOFF,
            product_id: EL4134,
            revision: None,
            full_scale_v: 10.0,
            amplifier_gain_v_per_v: 4.8,
            amplifier_offset_v: 0.0,
            amplifier_min_v: 0.0,
            amplifier_max_v: 48.0,
        }
    }
}

impl Default for EncoderTerminal {
    fn default() -> Self {
        EncoderTerminal {
            position: 2,
            vendor_id: BECKHOFF,
            product_id: EL5101,
            revision: None,
            counter_bits: 16,
            nm_per_count: 0.64,
        }
    }
}

impl Default for SensorTerminal {
    fn default() -> Self {
        SensorTerminal {
            position: 3,
            vendor_id: BECKHOFF,
            product_id: EL3102,
            revision: None,
            channel: 1,
            full_scale_v: 10.0,
            nm_per_v: 1000.0,
            offset_nm: 0.0,
        }
    }
}

impl EthercatConfig {
    /// Checks what the bring-up relies on; the message names the key.
    pub fn validate(&self, period_s: f64) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("ethercat.{name} = {v} must be finite and > 0")) }
        };
        positive("frame_timeout_us", self.frame_timeout_us)?;
        positive("watchdog_ms", self.watchdog_ms)?;
        positive("dac.full_scale_v", self.dac.full_scale_v)?;
        positive("dac.amplifier_gain_v_per_v", self.dac.amplifier_gain_v_per_v)?;
        positive("encoder.nm_per_count", self.encoder.nm_per_count)?;
        positive("sensor.full_scale_v", self.sensor.full_scale_v)?;
        if !(self.sensor.nm_per_v.is_finite() && self.sensor.nm_per_v != 0.0) {
            return Err(format!("ethercat.sensor.nm_per_v = {} must be finite and non-zero", self.sensor.nm_per_v));
        }
        let period_us = period_s * 1e6;
        if !(self.cycle_shift_us.is_finite() && (0.0..period_us).contains(&self.cycle_shift_us)) {
            return Err(format!(
                "ethercat.cycle_shift_us = {} must lie in [0, {period_us}) (the period)",
                self.cycle_shift_us
            ));
        }
        if self.frame_timeout_us >= period_us {
            return Err(format!(
                "ethercat.frame_timeout_us = {} must be below the period ({period_us} µs): a late frame is a fault in its own cycle",
                self.frame_timeout_us
            ));
        }
        if !(2.0 * period_s * 1e3..=6553.5).contains(&self.watchdog_ms) {
            return Err(format!("ethercat.watchdog_ms = {} must lie in [2 periods, 6553.5 ms]", self.watchdog_ms));
        }
        if self.max_missed_frames > 10 {
            return Err(format!("ethercat.max_missed_frames = {} must be at most 10", self.max_missed_frames));
        }
        if self.encoder.counter_bits != 16 && self.encoder.counter_bits != 32 {
            return Err(format!("ethercat.encoder.counter_bits = {} must be 16 or 32", self.encoder.counter_bits));
        }
        if !(1..=2).contains(&self.sensor.channel) {
            return Err(format!("ethercat.sensor.channel = {} must be 1 or 2", self.sensor.channel));
        }
        if !(self.dac.amplifier_min_v.is_finite()
            && self.dac.amplifier_max_v.is_finite()
            && self.dac.amplifier_offset_v.is_finite()
            && self.dac.amplifier_min_v < self.dac.amplifier_max_v)
        {
            return Err("ethercat.dac: amplifier_min_v < amplifier_max_v, all finite, with a finite offset".into());
        }
        if !self.sensor.offset_nm.is_finite() {
            return Err("ethercat.sensor.offset_nm must be finite".into());
        }
        let positions = [self.coupler.position, self.dac.position, self.encoder.position, self.sensor.position];
        for (i, p) in positions.iter().enumerate() {
            if positions[..i].contains(p) {
                return Err(format!("ethercat: position {p} is given to two terminals"));
            }
        }
        Ok(())
    }

    /// The leg-voltage range the DAC and the amplifier can reach.
    pub fn limits_v(&self) -> (f64, f64) {
        let d = &self.dac;
        let lo = d.amplifier_gain_v_per_v * -d.full_scale_v + d.amplifier_offset_v;
        let hi = d.amplifier_gain_v_per_v * d.full_scale_v + d.amplifier_offset_v;
        (lo.max(d.amplifier_min_v), hi.min(d.amplifier_max_v))
    }
}

impl Terminal {
    fn of(position: u16, vendor_id: u32, product_id: u32, revision: Option<u32>) -> Terminal {
        Terminal { position, vendor_id, product_id, revision }
    }
}

/// The subdevice each terminal entry names.
impl DacTerminal {
    pub fn terminal(&self) -> Terminal {
        Terminal::of(self.position, self.vendor_id, self.product_id, self.revision)
    }
}

impl EncoderTerminal {
    pub fn terminal(&self) -> Terminal {
        Terminal::of(self.position, self.vendor_id, self.product_id, self.revision)
    }
}

impl SensorTerminal {
    pub fn terminal(&self) -> Terminal {
        Terminal::of(self.position, self.vendor_id, self.product_id, self.revision)
    }
}
