//! Bring-up of the EtherCAT segment: the MainDevice, init, identities
//! checked against the profile, each terminal's start-up list over CoE and
//! its PDO mapping read back into the cycle's layout, the SM watchdogs, DC
//! SYNC0, SAFE-OP and the OP request (`open`), OP itself on the thread that
//! runs the cycles (`enter_op`) — and `piezod probe`'s listing and round
//! trips.

use std::time::{Duration, Instant};

use ethercrab::SubDeviceState;
use ethercrab::subdevice_group::{DcConfiguration, PreOp, PreOpPdi};
use ethercrab::{DefaultLock, MainDevice, MainDeviceConfig, PduStorage, SubDeviceGroup, Timeouts};
use hal::{CycleIo, DAC_CHANNELS, ErrorKind, PiezoDac};

use crate::al_status;
use crate::checks::{DcWindow, MissedFrames, Toggle};
use crate::config::{EthercatConfig, Terminal};
use crate::dc::{self, dc_difference};
use crate::error::{EcError, Names, leak};
use crate::layout::Layout;
use crate::link::{Link, Missed, Transport};
use crate::objects::{Coe, Object, Pdo, RX_ASSIGN, TX_ASSIGN};
use crate::stage::{EthercatStage, MAX_PDI, MAX_SUBDEVICES};
use crate::terminals;
use crate::watchdog;

const MAX_FRAMES: usize = 16;
const FRAME_DATA: usize = PduStorage::element_size(1100);
type Storage = PduStorage<MAX_FRAMES, FRAME_DATA>;

/// Exchange round trips: a histogram in µs (the last bin: ≥ 1000 µs), the
/// exchanges that failed and why, and how many took longer than
/// `frame_timeout_us`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoundTrips {
    pub histogram_us: Vec<u64>,
    pub failed: Vec<Failure>,
    pub beyond_timeout: usize,
}

/// A failed exchange: why, and whether it failed by its own lateness (its
/// round trip beyond `frame_timeout_us`: this host's timing, not the
/// segment's state).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    pub why: String,
    pub late: bool,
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
    /// The PDOs its SII lists.
    pub pdos: Vec<crate::sii::SiiPdo>,
    /// Its PDO assignment and mappings read over CoE (RxPDOs, TxPDOs),
    /// and its SM parameters (0x1C32/0x1C33 :01 sync mode, :05 minimum
    /// cycle time in ns): `None` without CoE.
    pub coe: Option<CoeView>,
    /// The DC mode the bring-up gives it (`terminals::dc_mode`), said.
    pub dc_mode: String,
    /// Its link and error registers, when they could be read.
    pub health: Option<Health>,
}

/// Beckhoff's EL41xx documentation: firmware 01 cannot run DC below 400 µs
/// ("remains in SAFEOP"). The DAC terminal's version (0x100A) is read and a
/// shorter period refused before anything else is set up; a terminal that
/// does not say its version passes (probe shows what it says).
fn dac_firmware_check(
    link: &mut Link,
    md: &MainDevice<'_>,
    group: &SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, PreOp>,
    cfg: &EthercatConfig,
    period_s: f64,
) -> Result<(), String> {
    let t = cfg.dac.terminal();
    let sd = group.subdevice(md, usize::from(t.position)).map_err(|e| e.to_string())?;
    let Ok(version) = (Coe { link, timeout: BRING_UP }).text(&sd, Object(0x100a, 0)) else { return Ok(()) };
    if version.trim() == "01" && period_s < 400e-6 {
        return Err(format!(
            "{}: firmware {version} (0x100A) cannot run DC below 400 µs and stays in SAFE-OP (Beckhoff, EL41xx \
             documentation); the profile's period is {:.0} µs: update the terminal's firmware or lengthen the period",
            role_name("DAC", &t, product_name(t.product_id)),
            period_s * 1e6
        ));
    }
    Ok(())
}

/// What `probe` reads over CoE.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CoeView {
    pub rx_pdos: Vec<Pdo>,
    pub tx_pdos: Vec<Pdo>,
    /// (object, value) of those of 0x1C32:01/:05, 0x1C33:01/:05 it has.
    pub sync: Vec<(Object, u32)>,
    /// Its firmware version (0x100A), if it says.
    pub firmware: Option<String>,
}

/// A subdevice's link and error registers (ESC register map: Beckhoff's
/// ESC datasheet, section II; the addresses as ethercrab's `RegisterAddress`
/// names them where it does).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// DL status (0x0110): bits 4–7 are the physical link of ports 0–3.
    pub dl_status: u16,
    /// Invalid frames and RX errors over the four ports (0x0300–0x0307).
    pub rx_errors: u32,
    /// Links lost over the four ports (0x0310–0x0313).
    pub lost_links: u32,
    /// Process-data (SM) and PDI watchdog expiries (0x0442, 0x0443).
    pub sm_watchdog_expiries: u8,
    pub pdi_watchdog_expiries: u8,
    /// DC system-time difference (0x092C): local copy − received, ns
    /// (bit 31 the sign, "local smaller").
    pub dc_difference_ns: i64,
}

impl Health {
    /// The ports with a physical link.
    pub fn ports_with_link(&self) -> Vec<u8> {
        (0..4u8).filter(|p| self.dl_status & (0x10 << p) != 0).collect()
    }
}

/// The sum of the bytes of `word` (four 8-bit counters).
fn counters(word: u32) -> u32 {
    word.to_le_bytes().iter().map(|&b| u32::from(b)).sum()
}

/// Reads `sd`'s link and error registers; `None` when one does not answer.
fn health<S>(link: &mut Link, sd: &ethercrab::SubDeviceRef<'_, S>) -> Option<Health> {
    let mut read32 = |register: u16| link.run(sd.register_read::<u32>(register), BRING_UP).ok()?.ok();
    let (rx_low, rx_high, lost) = (read32(0x0300)?, read32(0x0304)?, read32(0x0310)?);
    let watchdogs = read32(0x0440)?;
    let difference = read32(0x092C)?;
    let dl_status = read32(0x0110)? as u16;
    Some(Health {
        dl_status,
        rx_errors: counters(rx_low) + counters(rx_high),
        lost_links: counters(lost),
        sm_watchdog_expiries: (watchdogs >> 16) as u8,
        pdi_watchdog_expiries: (watchdogs >> 24) as u8,
        dc_difference_ns: dc_difference(difference),
    })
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
/// How long the terminals may take from SAFE-OP to OP.
pub const OP_WAIT_S: u64 = 5;

/// A bring-up step's [`Link::run`] timeout.
pub(crate) const BRING_UP: Duration = Duration::from_secs(BRING_UP_S);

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
    // The EEPROM's busy flag gets 200 ms rather than ethercrab's 10: a bring-up
    // on a loaded host (the emulator in process, CI's two cores) can be
    // descheduled for longer than 10 ms between two polls, and the read
    // then timed out though the ESC had answered. Bring-up only; the RT
    // path waits on no EEPROM.
    let timeouts = Timeouts {
        pdu: Duration::MAX,
        state_transition: Duration::from_secs(5),
        eeprom: Duration::from_millis(200),
        ..Timeouts::default()
    };
    let md = Box::leak(Box::new(MainDevice::new(pdu_loop, timeouts, MainDeviceConfig::default())));
    Ok((md, tx, rx))
}

/// A bring-up step without an answer, said so an operator knows where to
/// look.
fn no_reply(interface: &str, m: Missed) -> String {
    match m {
        Missed::Lost => "EtherCAT: the emulated segment lost a bring-up frame".into(),
        Missed::Late => format!(
            "EtherCAT: no reply from the segment on {interface:?} within {BRING_UP_S} s: is the coupler cabled to this NIC and powered (`ip link show {interface}` says LOWER_UP)?"
        ),
    }
}

/// The MainDevice, the transport and the segment found and initialised
/// (INIT → PRE-OP): the first steps of `probe` and of `open`.
fn init_segment(
    transport: Transport,
    interface: &str,
) -> Result<(&'static MainDevice<'static>, Link, SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, PreOp>), String> {
    let (md, tx, rx) = main_device()?;
    let mut link = Link::open(transport, tx, rx, interface)?;
    let group = link
        .run(md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercrab::std::ethercat_now), BRING_UP)
        .map_err(|m| no_reply(interface, m))?
        .map_err(|e| format!("EtherCAT init: {e}"))?;
    Ok((md, link, group))
}

/// Which subdevices refused a transition and why (AL status 0x0130 with
/// its error flag, AL status code 0x0134), read after it failed: "" when
/// none says so.
fn refusals(link: &mut Link, md: &MainDevice<'_>, who: &[(u16, String)]) -> String {
    let mut out = String::new();
    for (i, (address, name)) in who.iter().enumerate() {
        let read = |link: &mut Link, register| {
            link.run(ethercrab::Command::fprd(*address, register).receive::<u16>(md), BRING_UP)
        };
        let (Ok(Ok(status)), Ok(Ok(code))) = (read(link, 0x0130), read(link, 0x0134)) else { continue };
        if status & 0x10 != 0 {
            out += &format!(
                "; subdevice {i} ({name}) refused it (AL state {}): {}",
                status & 0x0f,
                al_status::describe(code)
            );
        }
    }
    out
}

/// What `piezod probe` shows: every subdevice on the segment, its
/// identity, state and process-data sizes, after a PRE-OP bring-up.
pub fn probe(transport: Transport, interface: &str) -> Result<Vec<Found>, String> {
    let (md, mut link, group) = init_segment(transport, interface)?;
    let group = link
        .run(group.into_pre_op_pdi(md), BRING_UP)
        .map_err(|m| no_reply(interface, m))?
        .map_err(|e| format!("PRE-OP with PDI: {e}"))?;
    let mut out = vec![];
    for (i, sd) in group.iter(md).enumerate() {
        let id = sd.identity();
        let status = link.run(sd.status(), BRING_UP).ok().and_then(Result::ok);
        let size = link.run(sd.eeprom_size(md), BRING_UP).ok().and_then(Result::ok).unwrap_or(0);
        // A read returns one SII chunk (4 or 8 bytes): read on to the size.
        let mut sii = vec![0u8; size.min(64 * 1024)];
        let mut at = 0;
        while at < sii.len() {
            let chunk = link.run(sd.eeprom_read_raw(md, (at / 2) as u16, &mut sii[at..]), BRING_UP);
            match chunk {
                Ok(Ok(n)) if n > 0 => at += n,
                _ => break,
            }
        }
        let pdos = crate::sii::pdos(&sii[..at]);
        let health = health(&mut link, &sd);
        let coe = coe_view(&mut Coe { link: &mut link, timeout: BRING_UP }, &sd);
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
            pdos,
            coe,
            dc_mode: terminals::dc_mode(id.product_id)
                .map_or_else(|| "none (no DC op mode known: SYNC off)".to_string(), |m| m.to_string()),
            health,
        });
    }
    Ok(out)
}

/// The assignment, mappings and SM parameters of `sd`, if it has CoE.
fn coe_view<S: std::ops::Deref<Target = ethercrab::SubDevice>>(
    coe: &mut Coe<'_>,
    sd: &ethercrab::SubDeviceRef<'_, S>,
) -> Option<CoeView> {
    let rx_pdos = coe.assignment(sd, RX_ASSIGN).ok()?;
    let tx_pdos = coe.assignment(sd, TX_ASSIGN).ok()?;
    let sync = [Object(0x1c32, 1), Object(0x1c32, 5), Object(0x1c33, 1), Object(0x1c33, 5)]
        .into_iter()
        .filter_map(|o| {
            let bytes = if o.1 == 1 { 2 } else { 4 };
            coe.number(sd, o, bytes).ok().map(|v| (o, v))
        })
        .collect();
    let firmware = coe.text(sd, Object(0x100a, 0)).ok();
    Some(CoeView { rx_pdos, tx_pdos, sync, firmware })
}

/// Each role's subdevice is there and is the terminal the profile names:
/// vendor and product, and the revision where it names one.
fn check_identities(
    md: &MainDevice<'_>,
    group: &SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, PreOp>,
    cfg: &EthercatConfig,
) -> Result<(), String> {
    let roles = [
        ("coupler", cfg.coupler),
        ("DAC", cfg.dac.terminal()),
        ("encoder", cfg.encoder.terminal()),
        ("sensor", cfg.sensor.terminal()),
    ];
    for (role, t) in roles {
        let sd = group.subdevice(md, usize::from(t.position)).map_err(|_| {
            format!("ethercat.{}: no subdevice at position {} ({} found)", role.to_lowercase(), t.position, group.len())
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
        if let Some(revision) = t.revision.filter(|&r| r != id.revision) {
            return Err(format!(
                "subdevice at position {} ({role}, {}): expected revision {revision:#010x}, found {:#010x}: another \
                 revision may map other objects; check what `piezod probe` shows of it before setting \
                 ethercat.{}.revision to it",
                t.position,
                product_name(t.product_id),
                id.revision,
                role.to_lowercase()
            ));
        }
    }
    Ok(())
}

/// One terminal's PDO assignment as read over CoE: who it is, its RxPDOs
/// (outputs) and TxPDOs (inputs).
struct Mapping {
    who: &'static str,
    rx: Vec<Pdo>,
    tx: Vec<Pdo>,
}

/// The DAC's, the encoder's and the sensor's mappings (`lists` in that
/// order), each checked against the process-data sizes ethercrab gave
/// its SyncManagers from the same objects.
fn read_mappings(
    link: &mut Link,
    md: &MainDevice<'_>,
    group: &SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, PreOpPdi>,
    lists: &[(&str, Terminal, Vec<crate::objects::Step>); 3],
) -> Result<[Mapping; 3], String> {
    let read = |link: &mut Link, (role, t, _): &(&str, Terminal, Vec<crate::objects::Step>)| {
        let sd = group.subdevice(md, usize::from(t.position)).map_err(|e| e.to_string())?;
        let who = role_name(role, t, product_name(t.product_id));
        let mut coe = Coe { link, timeout: BRING_UP };
        let (rx, tx) = (coe.assignment(&sd, RX_ASSIGN), coe.assignment(&sd, TX_ASSIGN));
        let (rx, tx) = (rx.map_err(|e| format!("{who}: {e}"))?, tx.map_err(|e| format!("{who}: {e}"))?);
        let bytes =
            |pdos: &[Pdo]| pdos.iter().flat_map(|p| &p.entries).map(|e| usize::from(e.1)).sum::<usize>().div_ceil(8);
        let (have_in, have_out) = (sd.inputs_raw().len(), sd.outputs_raw().len());
        if (bytes(&tx), bytes(&rx)) != (have_in, have_out) {
            return Err(format!(
                "{who}: its mapping gives {} input and {} output bytes, the process data has {have_in} and {have_out}",
                bytes(&tx),
                bytes(&rx)
            ));
        }
        Ok(Mapping { who, rx, tx })
    };
    Ok([read(link, &lists[0])?, read(link, &lists[1])?, read(link, &lists[2])?])
}

impl EthercatStage {
    /// Brings the segment to SAFE-OP with DC SYNC0 at `period_s` and OP
    /// requested: every terminal's identity and revision checked against
    /// the profile, the DAC's firmware, the start-up lists written and read
    /// back, the mappings read into the layout, the clocks settled, the
    /// watchdogs set. The terminals wait there (no frames needed) until
    /// `enter_op`.
    pub fn open(cfg: &EthercatConfig, period_s: f64, transport: Transport) -> Result<Self, String> {
        cfg.validate(period_s)?;
        let (md, mut link, mut group) = init_segment(transport, &cfg.interface)?;
        let no_reply = |m: Missed| no_reply(&cfg.interface, m);
        check_identities(md, &group, cfg)?;
        dac_firmware_check(&mut link, md, &group, cfg, period_s)?;
        // The start-up lists, in PRE-OP, each setting read back.
        let lists = [
            ("DAC", cfg.dac.terminal(), terminals::dac_start_up()),
            ("encoder", cfg.encoder.terminal(), terminals::encoder_start_up(cfg.encoder.counter_bits)),
            ("sensor", cfg.sensor.terminal(), terminals::sensor_start_up()),
        ];
        for (role, t, steps) in &lists {
            let sd = group.subdevice(md, usize::from(t.position)).map_err(|e| e.to_string())?;
            let mut coe = Coe { link: &mut link, timeout: BRING_UP };
            coe.start_up(&sd, steps).map_err(|e| {
                format!(
                    "{}, revision {:#010x}: its start-up list: {e}",
                    role_name(role, t, product_name(t.product_id)),
                    sd.identity().revision
                )
            })?;
        }
        // Each terminal's DC mode from its ESI op mode; the coupler has
        // none and stays the reference clock only.
        let dc_plan = dc::plan(md, &mut group);
        let group =
            link.run(group.into_pre_op_pdi(md), BRING_UP).map_err(no_reply)?.map_err(|e| format!("PRE-OP: {e}"))?;
        // The mappings as assigned now, read over CoE: where each value
        // sits (the DAC's outputs, the others' inputs).
        let [dac, encoder, sensor] = read_mappings(&mut link, md, &group, &lists)?;
        let layout = Layout::resolve(
            [(dac.who, &dac.rx), (encoder.who, &encoder.tx), (sensor.who, &sensor.tx)],
            cfg.encoder.counter_bits,
            cfg.sensor.channel,
        )?;
        dc::settle(&mut link, md, &group, cfg.dc_settle_ns)?;
        // The watchdog before SAFE-OP (watchdog.rs says why), on every
        // terminal with outputs: the encoder terminal has some too.
        let time = watchdog::units(cfg.watchdog_ms);
        for (i, sd) in group.iter(md).enumerate() {
            if !sd.outputs_raw().is_empty() {
                let who = format!("subdevice {i} ({})", sd.name());
                watchdog::arm(&mut link, &sd, time, &who, BRING_UP)?;
            }
        }
        let period = Duration::from_secs_f64(period_s);
        // The first SYNC0 100 ms ahead, as ethercrab's examples start it:
        // a start time that passes before the last terminal is written
        // means no SYNC0 there at all.
        let dc = DcConfiguration {
            start_delay: Duration::from_millis(100),
            sync0_period: period,
            sync0_shift: Duration::from_secs_f64(cfg.cycle_shift_us * 1e-6),
        };
        dc::assign_units(&mut link, md, &dc_plan)?;
        let group = link
            .run(group.configure_dc_sync(md, dc), BRING_UP)
            .map_err(no_reply)?
            .map_err(|e| format!("DC SYNC0: {e}"))?;
        dc::check(&mut link, md, &dc_plan)?;
        let who: Vec<(u16, String)> =
            group.iter(md).map(|sd| (sd.configured_address(), sd.name().to_string())).collect();
        let group = match link.run(group.into_safe_op(md), BRING_UP).map_err(no_reply)? {
            Ok(g) => g,
            Err(e) => return Err(format!("SAFE-OP: {e}{}", refusals(&mut link, md, &who))),
        };
        // OP is requested here and reached in `start`, on the thread that
        // then runs the cycles: DC terminals grant it only after process
        // data has come in step with SYNC0 for a while (the SSC: 200 ms),
        // and count every SYNC0 without it once in OP.
        let group = link.run(group.request_into_op(md), BRING_UP).map_err(no_reply)?.map_err(|e| format!("OP: {e}"))?;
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
        al_status::prepare();
        Ok(EthercatStage {
            md,
            group,
            link,
            cfg: cfg.clone(),
            layout,
            names,
            expected_wkc,
            frame_timeout: Duration::from_secs_f64(cfg.frame_timeout_us * 1e-6),
            period_ns: (period_s * 1e9).round() as u64,
            out_counts: [0; DAC_CHANNELS],
            counts: 0,
            last_raw: 0,
            toggles: [Toggle::default(); 2],
            sensor_v: 0.0,
            sensor_invalid: None,
            encoder_invalid: None,
            dc_window: DcWindow::default(),
            shift_ns: (cfg.cycle_shift_us * 1e3).round() as i64,
            phase_correction_ns: 0,
            phase_error_ns: 0,
            dc_drift_ns: (period_s * 1e9 / 1000.0).ceil() as i64,
            missed: MissedFrames::new((1.0 / period_s).round() as u32),
            fresh: true,
            states: [SubDeviceState::None; MAX_SUBDEVICES],
            n_states: 0,
            op_asked: [0; MAX_SUBDEVICES],
            failed: None,
            left_op: [None; MAX_SUBDEVICES],
        })
    }

    /// SAFE-OP → OP on the calling thread: process data (outputs at 0 V)
    /// once per SYNC0 period at the cycle shift after it, as ethercrab's
    /// `next_cycle_wait` tells, until every terminal reports OP. Returns
    /// right after that exchange, so the caller's first cycle follows
    /// within a period. `Err` names the first terminal still out of OP
    /// after [`OP_WAIT_S`] and why (its AL status code).
    pub fn enter_op(&mut self) -> Result<(), EcError> {
        let start = Instant::now();
        loop {
            let sent = Instant::now();
            let response = match self.link.run(self.group.tx_rx_dc(self.md), BRING_UP) {
                Ok(Ok(r)) => r,
                Ok(Err(_)) => {
                    return Err(EcError::new(ErrorKind::Other, self.names.group, "process-data frame refused", None));
                }
                Err(_) => {
                    return Err(EcError::new(ErrorKind::Timeout, self.names.group, "no reply while entering OP", None));
                }
            };
            if response.all_op() {
                break;
            }
            if start.elapsed() > Duration::from_secs(OP_WAIT_S) {
                let states = &response.subdevice_states;
                let i = states.iter().position(|s| *s != SubDeviceState::Op).unwrap_or(0);
                let seen = states.get(i).map(|s| (i64::from(u8::from(*s)), 8));
                let why = self.why_not_op(i);
                return Err(EcError::new(ErrorKind::Disconnected, self.name_of(i as u16), why, seen));
            }
            std::thread::sleep((sent + response.extra.next_cycle_wait).saturating_duration_since(Instant::now()));
        }
        self.last_raw = self.read_counter();
        self.decode_sensor();
        Ok(())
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
            let took = start.elapsed();
            rt.histogram_us[(took.as_micros() as usize).min(1000)] += 1;
            let late = took > self.frame_timeout;
            rt.beyond_timeout += usize::from(late);
            if let Err(e) = r {
                rt.failed.push(Failure { why: e.to_string(), late });
            }
            next += period;
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        rt
    }
}
