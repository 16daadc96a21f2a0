//! Distributed clocks at bring-up: each terminal's DC mode as its ESI
//! describes it (`terminals::dc_mode`: SYNC0 alone, or SYNC0 + SYNC1 a
//! stated time after it, and the latch units its AssignActivate hands to
//! the terminal) set, and read back once SYNC0 is configured; and the
//! clocks settled before SYNC0 is switched on.

use std::time::{Duration, Instant};

use ethercrab::subdevice_group::PreOpPdi;
use ethercrab::{DcSync, DefaultLock, MainDevice, SubDeviceGroup};

use crate::bringup::BRING_UP;
use crate::link::Link;
use crate::stage::{MAX_PDI, MAX_SUBDEVICES};
use crate::terminals::{self, DcMode};

/// ESC registers (Beckhoff's ESC datasheet, section II): cyclic unit
/// control (0x0980, the low byte of AssignActivate) with the activation
/// after it (0x0981), and SYNC1's time after SYNC0 (0x09A4).
const CYCLIC_UNIT_CONTROL: u16 = 0x0980;
const SYNC1_CYCLE_TIME: u16 = 0x09a4;
/// 0x0981: cyclic operation and SYNC0, as ethercrab switches them on.
const CYCLIC_SYNC0: u16 = 0x0300;

/// One subdevice's DC mode: where it sits, its station address, its name,
/// and the mode (`None`: no DC op mode, e.g. the coupler, which stays the
/// reference clock only).
#[derive(Debug, Clone)]
pub(crate) struct Planned {
    pub position: usize,
    pub address: u16,
    pub name: String,
    pub mode: Option<DcMode>,
}

/// Each subdevice's mode, by its product, handed to ethercrab (which
/// writes 0x0981, the SYNC0/SYNC1 times and the start time for all of
/// them in `configure_dc_sync`).
pub(crate) fn plan(
    md: &MainDevice<'_>,
    group: &mut SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, ethercrab::subdevice_group::PreOp>,
) -> Vec<Planned> {
    let mut out = Vec::new();
    for (position, mut sd) in group.iter_mut(md).enumerate() {
        let mode = terminals::dc_mode(sd.identity().product_id);
        sd.set_dc_sync(match mode {
            None => DcSync::Disabled,
            Some(DcMode { sync1_after_ns: None, .. }) => DcSync::Sync0,
            Some(DcMode { sync1_after_ns: Some(ns), .. }) => {
                DcSync::Sync01 { sync1_period: Duration::from_nanos(u64::from(ns)) }
            }
        });
        out.push(Planned { position, address: sd.configured_address(), name: sd.name().to_string(), mode });
    }
    out
}

/// The low byte of each AssignActivate (which latch units the terminal's
/// own controller drives), which ethercrab does not write; before SYNC0 is
/// configured.
pub(crate) fn assign_units(link: &mut Link, md: &MainDevice<'_>, planned: &[Planned]) -> Result<(), String> {
    for p in planned {
        let Some(units) = p.mode.map(|m| (m.assign_activate & 0xff) as u8).filter(|&u| u != 0) else { continue };
        let write = ethercrab::Command::fpwr(p.address, CYCLIC_UNIT_CONTROL).send(md, units);
        link.run(write, BRING_UP)
            .map_err(|_| format!("DC: subdevice {} ({}) did not answer the write of 0x0980", p.position, p.name))?
            .map_err(|e| format!("DC: subdevice {} ({}): 0x0980: {e}", p.position, p.name))?;
    }
    Ok(())
}

/// Once SYNC0 is configured: each terminal's 0x0980/0x0981 and, with
/// SYNC1, 0x09A4 read back against its mode; a difference refuses the
/// bring-up naming the terminal and both values.
pub(crate) fn check(link: &mut Link, md: &MainDevice<'_>, planned: &[Planned]) -> Result<(), String> {
    for p in planned {
        let Some(mode) = p.mode else { continue };
        let who = format!("DC: subdevice {} ({})", p.position, p.name);
        let read = |link: &mut Link, register, bytes| {
            let value = if bytes == 2 {
                link.run(ethercrab::Command::fprd(p.address, register).receive::<u16>(md), BRING_UP)
                    .map(|r| r.map(u32::from))
            } else {
                link.run(ethercrab::Command::fprd(p.address, register).receive::<u32>(md), BRING_UP)
            };
            value
                .map_err(|_| format!("{who} did not answer the read of {register:#06x}"))?
                .map_err(|e| format!("{who}: {register:#06x}: {e}"))
        };
        // ethercrab switches on cyclic operation and SYNC0, SYNC1 with it
        // where asked; the rest of the high byte is the mode's.
        let want = u32::from(mode.assign_activate | CYCLIC_SYNC0);
        let have = read(link, CYCLIC_UNIT_CONTROL, 2)?;
        if have != want {
            return Err(format!(
                "{who}: AssignActivate (0x0980) reads {have:#06x}, its DC op mode needs {:#06x}",
                mode.assign_activate
            ));
        }
        if let Some(ns) = mode.sync1_after_ns {
            let have = read(link, SYNC1_CYCLE_TIME, 4)?;
            if have != ns {
                return Err(format!("{who}: SYNC1 (0x09A4) reads {have} ns after SYNC0, its DC op mode needs {ns}"));
            }
        }
    }
    Ok(())
}

/// 0x092C as ns: bit 31 is the sign ("local copy smaller"), not two's
/// complement.
pub(crate) fn dc_difference(raw: u32) -> i64 {
    let magnitude = i64::from(raw & 0x7fff_ffff);
    if raw & 0x8000_0000 != 0 { -magnitude } else { magnitude }
}

/// How long the clocks may take to settle, and how many rounds in a row
/// they must stay within the bound.
const DC_SETTLE_S: u64 = 5;
const DC_SETTLED_ROUNDS: u32 = 100;

/// Before SYNC0 is switched on: the reference clock's time sent round each
/// millisecond (ethercrab's `tx_rx_sync_system_time`) until every
/// terminal's system-time difference (0x092C) has stayed below `bound_ns`
/// for [`DC_SETTLED_ROUNDS`] rounds, as ethercrab's DC example and SOEM
/// practice wait; after [`DC_SETTLE_S`] the bring-up is refused naming the
/// terminal furthest off.
pub(crate) fn settle(
    link: &mut Link,
    md: &MainDevice<'_>,
    group: &SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, PreOpPdi>,
    bound_ns: u32,
) -> Result<(), String> {
    let start = Instant::now();
    let mut settled = 0;
    loop {
        link.run(group.tx_rx_sync_system_time(md), BRING_UP)
            .map_err(|_| "DC: no reply while the clocks settle".to_string())?
            .map_err(|e| format!("DC: the clocks' settling frame: {e}"))?;
        let mut worst: Option<(usize, String, i64)> = None;
        for (i, sd) in group.iter(md).enumerate() {
            let Ok(Ok(raw)) = link.run(sd.register_read::<u32>(0x092Cu16), BRING_UP) else { continue };
            let d = dc_difference(raw);
            if worst.as_ref().is_none_or(|w| d.abs() > w.2.abs()) {
                worst = Some((i, sd.name().to_string(), d));
            }
        }
        let (i, name, d) = worst.unwrap_or((0, String::new(), 0));
        settled = if d.unsigned_abs() < u64::from(bound_ns) { settled + 1 } else { 0 };
        if settled >= DC_SETTLED_ROUNDS {
            return Ok(());
        }
        if start.elapsed() > Duration::from_secs(DC_SETTLE_S) {
            return Err(format!(
                "DC: subdevice {i} ({name}) is {d} ns off the reference clock (system-time difference 0x092C) after \
                 {DC_SETTLE_S} s, beyond ethercat.dc_settle_ns = {bound_ns}: its clock does not follow the reference"
            ));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}
