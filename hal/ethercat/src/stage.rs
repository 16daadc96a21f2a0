//! The walking-piezo stage on EtherCAT: bring-up (init, identities, PDO
//! map, SM watchdog, DC SYNC0, OP) and the cycle. `end_cycle` sends the
//! outputs in one DC-synchronised process-data frame (`tx_rx_dc`: LRW + the
//! reference clock's FRMW + each subdevice's AL status) and checks its
//! answer: working counter, states, DC time, freshness. `begin_cycle`
//! decodes the inputs that frame brought back.

use std::time::{Duration, Instant};

use ethercrab::subdevice_group::{DcConfiguration, HasDc, Op};
use ethercrab::{
    DcSync, DefaultLock, MainDevice, MainDeviceConfig, PduStorage, SubDeviceGroup, SubDeviceState, Timeouts,
};
use hal::{CapacitiveSensor, CycleIo, DAC_CHANNELS, Encoder, ErrorKind, ErrorType, PiezoDac};

use crate::config::{EthercatConfig, Terminal};
use crate::error::{EcError, Names, leak};
use crate::link::{Link, Missed, Transport, now_ns};

pub const MAX_SUBDEVICES: usize = 16;
pub const MAX_PDI: usize = 64;
const MAX_FRAMES: usize = 16;
/// ESC register of the SyncManager watchdog time.
const SM_WATCHDOG_TIME: u16 = 0x0420;
const FRAME_DATA: usize = PduStorage::element_size(1100);
type Storage = PduStorage<MAX_FRAMES, FRAME_DATA>;
type OpGroup = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, Op, HasDc>;

/// The rig's stage.
pub struct EthercatStage {
    md: &'static MainDevice<'static>,
    group: OpGroup,
    link: Link,
    cfg: EthercatConfig,
    names: Names,
    expected_wkc: u16,
    frame_timeout: Duration,
    period_ns: u64,
    out_counts: [i16; DAC_CHANNELS],
    counts: i64,
    last_raw: u32,
    encoder_toggle: Toggle,
    sensor_toggle: Toggle,
    sensor_v: f64,
    sensor_status: u8,
    /// Where DC system time − host clock lies, as far as the cycles so far
    /// tell, and how far it may drift per cycle (1000 ppm of the period).
    dc_window: Option<(i64, i64)>,
    dc_drift_ns: i64,
    /// The SM watchdog's time (100 µs units), written by the first cycle.
    watchdog_units: u16,
    watchdog_armed: bool,
    /// The last exchange's failure, reported again by `begin_cycle`.
    failed: Option<EcError>,
}

impl core::fmt::Debug for EthercatStage {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("EthercatStage").field("link", &self.link).field("interface", &self.cfg.interface).finish()
    }
}

/// A TxPDO toggle's history: cycles it has stood still.
#[derive(Debug, Clone, Copy, Default)]
struct Toggle {
    last: Option<u8>,
    still: u32,
}

impl Toggle {
    /// Whether the inputs are stale after this cycle's `bit`.
    fn stale(&mut self, bit: u8, limit: u32, mask: u8) -> bool {
        if mask == 0 {
            return false;
        }
        if self.last == Some(bit) {
            self.still += 1;
        } else {
            self.still = 0;
        }
        self.last = Some(bit);
        self.still > limit
    }
}

/// Exchange round trips: a histogram in µs (the last bin: ≥ 1000 µs), the
/// exchanges that failed and why, and how many took longer than
/// `frame_timeout_us`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoundTrips {
    pub histogram_us: Vec<u64>,
    pub failed: Vec<String>,
    pub beyond_timeout: usize,
}

impl RoundTrips {
    /// The `q`-quantile in µs.
    pub fn quantile_us(&self, q: f64) -> usize {
        let total: u64 = self.histogram_us.iter().sum();
        let mut seen = 0;
        for (us, &n) in self.histogram_us.iter().enumerate() {
            seen += n;
            if seen as f64 >= q * total as f64 {
                return us;
            }
        }
        self.histogram_us.len() - 1
    }
}

/// A subdevice as the bring-up found it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    pub position: u16,
    pub address: u16,
    pub name: String,
    pub vendor_id: u32,
    pub product_id: u32,
    pub revision: u32,
    pub state: String,
    pub inputs_bytes: usize,
    pub outputs_bytes: usize,
}

fn role_name(role: &str, t: &Terminal, product: &str) -> &'static str {
    leak(format!("subdevice {} ({role}, {product})", t.position))
}

fn product_name(id: u32) -> &'static str {
    match id {
        crate::config::EK1100 => "EK1100",
        crate::config::EL4134 => "EL4134",
        crate::config::EL5101 => "EL5101",
        crate::config::EL3102 => "EL3102",
        _ => "unknown product",
    }
}

/// How long one bring-up step (a future of many frames) may take.
const BRING_UP_S: u64 = 10;

fn bring_up_deadline() -> Option<Instant> {
    Some(Instant::now() + Duration::from_secs(BRING_UP_S))
}

/// The MainDevice. ethercrab's own PDU timeout is "never": its timer would
/// register with async-io's reactor on every frame, and when that reactor's
/// thread lags, the registering thread (the RT one) inserts into its timer
/// map itself — an allocation. [`Link::run`]'s deadline bounds every frame
/// instead (bring-up: [`BRING_UP_S`] per step; a cycle: `frame_timeout_us`).
fn main_device() -> Result<(&'static MainDevice<'static>, ethercrab::PduTx<'static>, ethercrab::PduRx<'static>), String>
{
    // The storage and the MainDevice live as long as the process: the
    // stage borrows them for the RT thread's whole life.
    let storage: &'static Storage = Box::leak(Box::new(Storage::new()));
    let (tx, rx, pdu_loop) = storage.try_split().map_err(|()| "EtherCAT frame storage already in use".to_string())?;
    let timeouts = Timeouts { pdu: Duration::MAX, state_transition: Duration::from_secs(5), ..Timeouts::default() };
    let md = Box::leak(Box::new(MainDevice::new(pdu_loop, timeouts, MainDeviceConfig::default())));
    Ok((md, tx, rx))
}

/// What `piezod probe` shows: every subdevice on the segment, its
/// identity, state and process-data sizes, after a PRE-OP bring-up.
pub fn probe(transport: Transport, interface: &str) -> Result<Vec<Found>, String> {
    let (md, tx, rx) = main_device()?;
    let mut link = Link::open(transport, tx, rx, interface)?;
    let group = link
        .run(md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercrab::std::ethercat_now), bring_up_deadline())
        .map_err(|m| format!("no reply from the segment ({m:?})"))?
        .map_err(|e| format!("EtherCAT init: {e}"))?;
    let group = link
        .run(group.into_pre_op_pdi(md), bring_up_deadline())
        .map_err(|m| format!("no reply ({m:?})"))?
        .map_err(|e| format!("PRE-OP with PDI: {e}"))?;
    let mut out = vec![];
    for (i, sd) in group.iter(md).enumerate() {
        let id = sd.identity();
        let status = link.run(sd.status(), bring_up_deadline()).ok().and_then(Result::ok);
        out.push(Found {
            position: i as u16,
            address: sd.configured_address(),
            name: sd.name().to_string(),
            vendor_id: id.vendor_id,
            product_id: id.product_id,
            revision: id.revision,
            state: status.map_or("unknown".into(), |(s, c)| format!("{s} ({c})")),
            inputs_bytes: sd.inputs_raw().len(),
            outputs_bytes: sd.outputs_raw().len(),
        });
    }
    Ok(out)
}

impl EthercatStage {
    /// Brings the segment to OP with DC SYNC0 at `period_s`, checking every
    /// terminal's identity and process-data size against the profile.
    pub fn open(cfg: &EthercatConfig, period_s: f64, transport: Transport) -> Result<Self, String> {
        cfg.validate(period_s)?;
        let (md, tx, rx) = main_device()?;
        let mut link = Link::open(transport, tx, rx, &cfg.interface)?;
        let no_reply = |m: Missed| format!("EtherCAT: no reply from the segment on {:?} ({m:?})", cfg.interface);
        let mut group = link
            .run(md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercrab::std::ethercat_now), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("EtherCAT init: {e}"))?;
        let roles = [
            ("coupler", cfg.coupler),
            ("DAC", cfg.dac.terminal()),
            ("encoder", cfg.encoder.terminal()),
            ("sensor", cfg.sensor.terminal()),
        ];
        for (role, t) in roles {
            let sd = group.subdevice(md, usize::from(t.position)).map_err(|_| {
                format!(
                    "ethercat.{}: no subdevice at position {} ({} found)",
                    role.to_lowercase(),
                    t.position,
                    group.len()
                )
            })?;
            let id = sd.identity();
            if (id.vendor_id, id.product_id) != (t.vendor_id, t.product_id) {
                return Err(format!(
                    "subdevice at position {} ({role}): expected vendor {:#x} product {:#010x} ({}), found vendor {:#x} product {:#010x} ({})",
                    t.position,
                    t.vendor_id,
                    t.product_id,
                    product_name(t.product_id),
                    id.vendor_id,
                    id.product_id,
                    sd.name()
                ));
            }
        }
        for mut sd in group.iter_mut(md) {
            sd.set_dc_sync(DcSync::Sync0);
        }
        let group = link
            .run(group.into_pre_op_pdi(md), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("PRE-OP: {e}"))?;
        // Process-data sizes: what the terminal map reads must be there.
        let need = [
            (cfg.dac.terminal(), 0, cfg.dac.channel_offsets.iter().max().copied().unwrap_or(0) + 2, "DAC outputs"),
            (
                cfg.encoder.terminal(),
                cfg.encoder.counter_offset.max(cfg.encoder.status_offset) + (cfg.encoder.counter_bits / 8) as usize,
                0,
                "encoder inputs",
            ),
            (cfg.sensor.terminal(), cfg.sensor.value_offset.max(cfg.sensor.status_offset) + 2, 0, "sensor inputs"),
        ];
        for (t, inputs, outputs, what) in need {
            let sd = group.subdevice(md, usize::from(t.position)).map_err(|e| e.to_string())?;
            let (have_in, have_out) = (sd.inputs_raw().len(), sd.outputs_raw().len());
            if have_in < inputs || have_out < outputs {
                return Err(format!(
                    "subdevice at position {}: the {what} need {} input and {} output bytes, its PDOs give {have_in} and {have_out}",
                    t.position, inputs, outputs
                ));
            }
        }
        // The DAC's SM watchdog counts in 100 µs units (divider 2498 →
        // (2498+2)·40 ns). It stays off (0) until the RT loop's first cycle
        // arms it: between bring-up and that cycle no frames flow, and the
        // outputs hold the 0 V written here.
        let dac = group.subdevice(md, usize::from(cfg.dac.position)).map_err(|e| e.to_string())?;
        link.run(dac.register_write(0x0400u16, 2498u16), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("watchdog divider: {e}"))?;
        // Every terminal's watchdog off until then (the encoder terminal has
        // outputs too): one broadcast write.
        link.run(ethercrab::Command::bwr(SM_WATCHDOG_TIME).ignore_wkc().send(md, 0u16), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("SM watchdog: {e}"))?;
        let period = Duration::from_secs_f64(period_s);
        let dc = DcConfiguration {
            start_delay: Duration::from_millis(10),
            sync0_period: period,
            sync0_shift: Duration::from_secs_f64(cfg.cycle_shift_us * 1e-6),
        };
        let group = link
            .run(group.configure_dc_sync(md, dc), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("DC SYNC0: {e}"))?;
        let group = link
            .run(group.into_safe_op(md), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("SAFE-OP: {e}"))?;
        let group = link
            .run(group.request_into_op(md), bring_up_deadline())
            .map_err(no_reply)?
            .map_err(|e| format!("OP: {e}"))?;
        // Expected working counter of the LRW: 1 per terminal with inputs,
        // 2 per terminal with outputs.
        let expected_wkc = group
            .iter(md)
            .map(|sd| u16::from(!sd.inputs_raw().is_empty()) + 2 * u16::from(!sd.outputs_raw().is_empty()))
            .sum();
        let names = Names {
            group: leak(format!("the EtherCAT segment on {}", cfg.interface)),
            dac: role_name("DAC", &cfg.dac.terminal(), product_name(cfg.dac.product_id)),
            encoder: role_name("encoder", &cfg.encoder.terminal(), product_name(cfg.encoder.product_id)),
            sensor: role_name("sensor", &cfg.sensor.terminal(), product_name(cfg.sensor.product_id)),
            dc_reference: role_name("DC reference", &cfg.coupler, product_name(cfg.coupler.product_id)),
        };
        let mut stage = EthercatStage {
            md,
            group,
            link,
            cfg: cfg.clone(),
            names,
            expected_wkc,
            frame_timeout: Duration::from_secs_f64(cfg.frame_timeout_us * 1e-6),
            period_ns: (period_s * 1e9).round() as u64,
            out_counts: [0; DAC_CHANNELS],
            counts: 0,
            last_raw: 0,
            encoder_toggle: Toggle::default(),
            sensor_toggle: Toggle::default(),
            sensor_v: 0.0,
            sensor_status: 0,
            dc_window: None,
            dc_drift_ns: (period_s * 1e9 / 1000.0).ceil() as i64,
            watchdog_units: (cfg.watchdog_ms * 10.0).round() as u16,
            watchdog_armed: false,
            failed: None,
        };
        // Exchange until every terminal reports OP (outputs at 0 V).
        let start = Instant::now();
        loop {
            let response = stage
                .link
                .run(stage.group.tx_rx_dc(stage.md), bring_up_deadline())
                .map_err(no_reply)?
                .map_err(|e| format!("OP: {e}"))?;
            if response.all_op() {
                break;
            }
            if start.elapsed() > Duration::from_secs(5) {
                return Err(format!(
                    "EtherCAT: not every subdevice reached OP in 5 s: {:?}",
                    response.subdevice_states
                ));
            }
            std::thread::sleep(period);
        }
        stage.last_raw = stage.read_counter();
        stage.decode_sensor();
        Ok(stage)
    }

    fn input(&self, t: &Terminal, at: usize, len: usize) -> [u8; 4] {
        let mut b = [0u8; 4];
        if let Ok(sd) = self.group.subdevice(self.md, usize::from(t.position)) {
            let inputs = sd.inputs_raw();
            if let Some(src) = inputs.get(at..at + len) {
                b[..len].copy_from_slice(src);
            }
        }
        b
    }

    fn read_counter(&self) -> u32 {
        let e = &self.cfg.encoder;
        u32::from_le_bytes(self.input(&e.terminal(), e.counter_offset, (e.counter_bits / 8) as usize))
    }

    fn decode_sensor(&mut self) {
        let s = &self.cfg.sensor;
        let v = self.input(&s.terminal(), s.value_offset, 2);
        let status = self.input(&s.terminal(), s.status_offset, 1)[0];
        self.sensor_v = f64::from(i16::from_le_bytes([v[0], v[1]])) / 32767.0 * s.full_scale_v;
        self.sensor_status = status;
    }

    /// The exchange and its checks; `Err` names the subdevice.
    fn exchange(&mut self) -> Result<(), EcError> {
        // Outputs into the PDI.
        let dac = &self.cfg.dac;
        if let Ok(sd) = self.group.subdevice(self.md, usize::from(dac.position)) {
            let mut out = sd.outputs_raw_mut();
            for (ch, &at) in dac.channel_offsets.iter().enumerate() {
                if let Some(dst) = out.get_mut(at..at + 2) {
                    dst.copy_from_slice(&self.out_counts[ch].to_le_bytes());
                }
            }
        }
        if !self.watchdog_armed {
            let arm = ethercrab::Command::bwr(SM_WATCHDOG_TIME).ignore_wkc().send(self.md, self.watchdog_units);
            // Once, at the first cycle, with a longer deadline than a
            // cycle's (a cold first frame may take longer).
            let armed = matches!(self.link.run(arm, Some(Instant::now() + Duration::from_millis(100))), Ok(Ok(_)));
            if !armed {
                return Err(EcError::new(ErrorKind::Timeout, self.names.dac, "SM watchdog could not be armed", None));
            }
            self.watchdog_armed = true;
        }
        let host_before = now_ns();
        let deadline = Instant::now() + self.frame_timeout;
        let response = match self.link.run(self.group.tx_rx_dc(self.md), Some(deadline)) {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => {
                return Err(EcError::new(ErrorKind::Other, self.names.group, "process-data frame refused", None));
            }
            Err(Missed::Lost) => return Err(EcError::new(ErrorKind::Timeout, self.names.group, "frame lost", None)),
            Err(Missed::Late) => {
                return Err(EcError::new(
                    ErrorKind::Timeout,
                    self.names.group,
                    "frame late (no reply within ethercat.frame_timeout_us)",
                    None,
                ));
            }
        };
        for (i, state) in response.subdevice_states.iter().enumerate() {
            if *state == SubDeviceState::None {
                let device = self.name_of(i as u16);
                return Err(EcError::new(
                    ErrorKind::Disconnected,
                    device,
                    "does not answer (no AL status reply)",
                    None,
                ));
            }
            if *state != SubDeviceState::Op {
                let device = self.name_of(i as u16);
                return Err(EcError::new(
                    ErrorKind::Disconnected,
                    device,
                    "left OP (AL state, expected 8 = OP)",
                    Some((i64::from(u8::from(*state)), 8)),
                ));
            }
        }
        if response.working_counter != self.expected_wkc {
            return Err(EcError::new(
                ErrorKind::Disconnected,
                self.names.group,
                "working counter of the process data",
                Some((i64::from(response.working_counter), i64::from(self.expected_wkc))),
            ));
        }
        // DC: the reference clock's time was read while the frame passed it,
        // so DC − host lies in [dc − after, dc − before]. Those intervals
        // of successive cycles must overlap (widened by the clocks' drift
        // and the tolerance); a jump or a stopped clock breaks that. No
        // estimate is involved, so a slow or preempted exchange only widens
        // its own interval and is never a false fault.
        let host_after = now_ns();
        let dc = response.extra.dc_system_time as i64;
        let (lo_k, hi_k) = (dc.wrapping_sub(host_after as i64), dc.wrapping_sub(host_before as i64));
        if let Some((lo, hi)) = self.dc_window {
            let (lo, hi) = (lo - self.dc_drift_ns, hi + self.dc_drift_ns);
            let tol = self.cfg.dc_tolerance_ns as i64;
            let off = if lo_k > hi {
                lo_k - hi
            } else if hi_k < lo {
                hi_k - lo
            } else {
                0
            };
            if off.abs() > tol {
                self.dc_window = Some((lo_k, hi_k));
                return Err(EcError::new(
                    ErrorKind::Other,
                    self.names.dc_reference,
                    "distributed clock lost sync (ns off the host clock; tolerance)",
                    Some((off, tol)),
                ));
            }
            let (nlo, nhi) = (lo.max(lo_k), hi.min(hi_k));
            self.dc_window = Some(if nlo <= nhi { (nlo, nhi) } else { (lo_k, hi_k) });
        } else {
            self.dc_window = Some((lo_k, hi_k));
        }
        // Freshness: each input terminal's toggle moves.
        let e = &self.cfg.encoder;
        let bit = self.input(&e.terminal(), e.status_offset, 1)[0] & e.toggle_mask;
        if self.encoder_toggle.stale(bit, self.cfg.stale_cycles, e.toggle_mask) {
            return Err(EcError::new(
                ErrorKind::Timeout,
                self.names.encoder,
                "stale inputs (TxPDO toggle unchanged, cycles)",
                Some((i64::from(self.encoder_toggle.still), i64::from(self.cfg.stale_cycles))),
            ));
        }
        let s = &self.cfg.sensor;
        let bit = self.input(&s.terminal(), s.status_offset, 1)[0] & s.toggle_mask;
        if self.sensor_toggle.stale(bit, self.cfg.stale_cycles, s.toggle_mask) {
            return Err(EcError::new(
                ErrorKind::Timeout,
                self.names.sensor,
                "stale inputs (TxPDO toggle unchanged, cycles)",
                Some((i64::from(self.sensor_toggle.still), i64::from(self.cfg.stale_cycles))),
            ));
        }
        Ok(())
    }

    fn name_of(&self, position: u16) -> &'static str {
        if position == self.cfg.dac.position {
            self.names.dac
        } else if position == self.cfg.encoder.position {
            self.names.encoder
        } else if position == self.cfg.sensor.position {
            self.names.sensor
        } else if position == self.cfg.coupler.position {
            self.names.dc_reference
        } else {
            self.names.group
        }
    }

    /// Round trips of `cycles` process-data exchanges (outputs at 0 V), one
    /// per period, outside any RT loop: what `piezod probe --exchange`
    /// reports for a rig or a veth pair. Failed exchanges are counted, not
    /// fatal.
    pub fn measure_round_trips(&mut self, cycles: usize) -> RoundTrips {
        let mut rt = RoundTrips { histogram_us: vec![0; 1001], failed: Vec::new(), beyond_timeout: 0 };
        let period = Duration::from_nanos(self.period_ns);
        let mut next = Instant::now();
        for _ in 0..cycles {
            let _ = self.write_volts(&[self.cfg.limits_v().0.max(0.0); DAC_CHANNELS]);
            let start = Instant::now();
            let r = self.end_cycle();
            let us = start.elapsed().as_micros() as usize;
            rt.histogram_us[us.min(1000)] += 1;
            rt.beyond_timeout += usize::from(start.elapsed() > self.frame_timeout);
            if let Err(e) = r {
                rt.failed.push(e.to_string());
            }
            next += period;
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        rt
    }

    /// The SYNC0 period the segment runs at.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
}

impl ErrorType for EthercatStage {
    type Error = EcError;
}

impl CycleIo for EthercatStage {
    fn begin_cycle(&mut self) -> Result<(), EcError> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        let raw = self.read_counter();
        let delta = if self.cfg.encoder.counter_bits == 16 {
            i64::from((raw as u16).wrapping_sub(self.last_raw as u16) as i16)
        } else {
            i64::from(raw.wrapping_sub(self.last_raw) as i32)
        };
        self.counts += delta;
        self.last_raw = raw;
        self.decode_sensor();
        Ok(())
    }

    fn end_cycle(&mut self) -> Result<(), EcError> {
        let r = self.exchange();
        // A failed exchange stays failed for the next begin; a later good
        // one (the safe writes after a fault) clears it.
        self.failed = r.err();
        r
    }
}

impl Encoder for EthercatStage {
    fn counts(&mut self) -> Result<i64, EcError> {
        Ok(self.counts)
    }

    fn nm_per_count(&self) -> f64 {
        self.cfg.encoder.nm_per_count
    }
}

impl CapacitiveSensor for EthercatStage {
    fn displacement_nm(&mut self) -> Result<f64, EcError> {
        if self.sensor_status & self.cfg.sensor.error_mask != 0 {
            return Err(EcError::new(
                ErrorKind::OutOfRange,
                self.names.sensor,
                "input over range or in error (status byte)",
                Some((i64::from(self.sensor_status), 0)),
            ));
        }
        Ok(self.cfg.sensor.offset_nm + self.cfg.sensor.nm_per_v * self.sensor_v)
    }

    fn resolution_nm(&self) -> f64 {
        (self.cfg.sensor.nm_per_v * self.cfg.sensor.full_scale_v / 32767.0).abs()
    }
}

impl PiezoDac for EthercatStage {
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), EcError> {
        let d = &self.cfg.dac;
        let (lo, hi) = self.cfg.limits_v();
        let mut counts = [0i16; DAC_CHANNELS];
        for (c, &v) in counts.iter_mut().zip(volts) {
            if !(lo..=hi).contains(&v) {
                return Err(EcError::new(
                    ErrorKind::OutOfRange,
                    self.names.dac,
                    "leg volts outside the amplifier's reach",
                    None,
                ));
            }
            let dac_v = (v - d.amplifier_offset_v) / d.amplifier_gain_v_per_v;
            *c = (dac_v / d.full_scale_v * 32767.0).round().clamp(-32767.0, 32767.0) as i16;
        }
        self.out_counts = counts;
        Ok(())
    }

    fn limits_v(&self) -> (f64, f64) {
        self.cfg.limits_v()
    }
}
