//! The process-data (SM) watchdog, set in PRE-OP, before SAFE-OP is
//! requested: slave-stack firmware reads 0x0420 once, at PRE-OP → SAFE-OP
//! (ETG's SSC, `StartInputHandler`), and refuses the transition with AL
//! status 0x001F when a watchdog time and the output SyncManager's
//! watchdog-trigger bit disagree — a time written later is never seen, and
//! a trigger bit the SII left out (some ESI editions write SM2's control
//! byte as 0x24) would leave the outputs unguarded. So every terminal with
//! outputs gets the profile's time and the trigger bit on each output
//! SyncManager, whatever its SII said, and both are read back.
//!
//! Registers (Beckhoff's ESC datasheet, section II): 0x0400 watchdog
//! divider (units of 40 ns, minus 2), 0x0420 process-data watchdog time (in
//! divider units), 0x0800 + 8n SyncManager n: start, length, control
//! (bits 0–1 mode, 00 buffered; bits 2–3 direction, 01 written by the
//! master; bit 6 watchdog trigger), status, activate (bit 0 enable). A
//! SyncManager's settings take writes only while it is disabled.

use std::time::Duration;

use ethercrab::SubDeviceRef;

use crate::link::{Link, Missed};

/// 0x0400: (2498 + 2) × 40 ns = 100 µs per watchdog unit.
pub(crate) const DIVIDER: u16 = 2498;
const REG_DIVIDER: u16 = 0x0400;
pub(crate) const REG_TIME: u16 = 0x0420;
const REG_SM_COUNT: u16 = 0x0005;
const REG_SM: u16 = 0x0800;
/// Control byte: mode and direction bits of a buffered SyncManager the
/// master writes.
const SM_MODE_DIRECTION: u8 = 0x0f;
const SM_BUFFERED_WRITTEN_BY_MASTER: u8 = 0x04;
const SM_WATCHDOG_TRIGGER: u8 = 0x40;

/// Watchdog units of `ms`.
pub(crate) fn units(ms: f64) -> u16 {
    (ms * 10.0).round() as u16
}

/// One register step of the setting, its failure said with `what`.
fn step<T>(r: Result<Result<T, ethercrab::error::Error>, Missed>, who: &str, what: &str) -> Result<T, String> {
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(format!("{who}: {what}: {e}")),
        Err(_) => Err(format!("{who}: {what}: no reply")),
    }
}

/// Sets `sd`'s watchdog to `time` units with the trigger bit on each of
/// its output SyncManagers, and reads both back. `who` names it.
pub(crate) fn arm<S>(
    link: &mut Link,
    sd: &SubDeviceRef<'_, S>,
    time: u16,
    who: &str,
    timeout: Duration,
) -> Result<(), String> {
    step(link.run(sd.register_write(REG_DIVIDER, DIVIDER), timeout), who, "writing the watchdog divider 0x0400")?;
    step(link.run(sd.register_write(REG_TIME, time), timeout), who, "writing the watchdog time 0x0420")?;
    let count: u8 = step(link.run(sd.register_read(REG_SM_COUNT), timeout), who, "reading the SyncManager count")?;
    let mut outputs = 0;
    for n in 0..u16::from(count.min(16)) {
        let at = REG_SM + 8 * n;
        let sm: [u8; 8] = step(link.run(sd.register_read(at), timeout), who, "reading a SyncManager")?;
        let (control, enabled) = (sm[4], sm[6] & 1 != 0);
        if !enabled || control & SM_MODE_DIRECTION != SM_BUFFERED_WRITTEN_BY_MASTER {
            continue;
        }
        outputs += 1;
        if control & SM_WATCHDOG_TRIGGER == 0 {
            let what = "setting the output SyncManager's watchdog trigger";
            step(link.run(sd.register_write(at + 6, 0u8), timeout), who, what)?;
            step(link.run(sd.register_write(at + 4, control | SM_WATCHDOG_TRIGGER), timeout), who, what)?;
            step(link.run(sd.register_write(at + 6, 1u8), timeout), who, what)?;
        }
        let now: u8 = step(link.run(sd.register_read(at + 4), timeout), who, "reading back SyncManager control")?;
        if now & SM_WATCHDOG_TRIGGER == 0 {
            return Err(format!(
                "{who}: SyncManager {n} keeps its watchdog-trigger bit off (control {now:#04x}): its outputs would be unguarded"
            ));
        }
    }
    if outputs == 0 {
        return Err(format!("{who}: has outputs but no enabled output SyncManager to guard"));
    }
    let (divider, read): (u16, u16) = (
        step(link.run(sd.register_read(REG_DIVIDER), timeout), who, "reading back 0x0400")?,
        step(link.run(sd.register_read(REG_TIME), timeout), who, "reading back 0x0420")?,
    );
    if (divider, read) != (DIVIDER, time) {
        return Err(format!(
            "{who}: the watchdog reads divider {divider} and time {read} after {DIVIDER} and {time} were written"
        ));
    }
    Ok(())
}
