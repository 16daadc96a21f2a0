//! `piezoctl set setpoint NM --wait-on-target`: the move sent with the
//! telemetry already subscribed, then every sample of the axis watched
//! until it is on target at NM — its on-target flag set (the daemon's
//! window and settling time, `loop.on_target_*` or `set on-target`) with
//! the reference at the new setpoint, so the flag of where it stood before
//! does not count.

use std::time::{Duration, Instant};

use protocol::Axis;
use protocol::iox;
use protocol::messages::{Command, CommandReply, FLAG_ON_TARGET_X, TelemetryBatch};
use serde::Serialize;

use super::{Feed, Link, send_command};
use crate::error::Error;

/// How the wait ended.
#[derive(Debug, Clone, Serialize)]
pub struct Waited {
    pub on_target: bool,
    /// From the daemon's acceptance to the first on-target sample (or the timeout), s.
    pub waited_s: f64,
    /// The axis's reference and error in the last sample seen, nm.
    pub r_nm: f64,
    pub e_nm: f64,
}

/// Sends `command` (a setpoint for `axis` at `target_nm`) and, if it is
/// accepted, waits up to `timeout` for the axis to be on target there.
pub fn set_and_wait(
    link: &Link,
    instance: &str,
    axis: Axis,
    command: Command,
    target_nm: f64,
    timeout: Duration,
) -> Result<(CommandReply, Option<Waited>), Error> {
    let mut feed = Feed::<TelemetryBatch>::open(link, instance, iox::TELEMETRY)?;
    let reply = send_command(link, instance, command, Duration::from_secs(5))?;
    if reply.accepted != 1 {
        return Ok((reply, None));
    }
    let (start, flag) = (Instant::now(), FLAG_ON_TARGET_X << axis.index());
    let mut last = (f64::NAN, f64::NAN);
    // A setpoint is stored as given: the held reference is that number.
    let at_target = |r: f64| (r - target_nm).abs() <= 1e-9 * target_nm.abs().max(1.0);
    while start.elapsed() < timeout {
        let Some(b) = feed.next()? else { continue };
        for s in &b.samples[..(b.count as usize).min(b.samples.len())] {
            let a = s.axis(axis.index());
            last = (a.r_nm, a.e_nm);
            if s.flags & flag != 0 && at_target(last.0) {
                let waited_s = start.elapsed().as_secs_f64();
                return Ok((reply, Some(Waited { on_target: true, waited_s, r_nm: last.0, e_nm: last.1 })));
            }
        }
    }
    let waited_s = timeout.as_secs_f64();
    Ok((reply, Some(Waited { on_target: false, waited_s, r_nm: last.0, e_nm: last.1 })))
}
