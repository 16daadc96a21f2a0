//! `piezod probe`: a segment listed at PRE-OP — identity, state, link and
//! error registers, process data as read over CoE — then, with
//! `--exchange N`, brought to OP for N timed process-data exchanges. The
//! segment is the NIC's, the profile's emulated rig, or a capture replayed
//! ([`hal_ethercat::replay`]).

use hal_ethercat::replay::Replay;
use hal_ethercat::{EthercatStage, Transport};

use super::EmulatedWire;
use crate::config::WalkingProfile;
use crate::console;
use crate::error::Error;

/// Whose frames answer.
#[derive(Debug)]
pub enum Segment {
    /// The terminals on the NIC.
    Nic,
    /// The profile's emulated rig (needs the profile).
    Emulated,
    /// A capture's.
    Replay(Replay),
}

/// The listing, then `exchange` exchanges when asked (with a profile); a
/// replay that met a frame other than the captured one fails, naming it.
pub fn run(
    interface: &str,
    segment: &Segment,
    profile: Option<&WalkingProfile>,
    exchange: Option<usize>,
) -> Result<(), Error> {
    let result = probe(interface, segment, profile).and_then(|()| match (exchange, profile) {
        (Some(n), Some(p)) => round_trips(segment, p, n),
        _ => Ok(()),
    });
    // A replay says how far it followed the capture, failed or not: a
    // bring-up that stopped may have stopped because it left the capture.
    if let Segment::Replay(replay) = segment {
        let log = replay.log();
        console::line(&format!(
            "replay: {} frames sent, {} answered; the capture holds {} requests",
            log.sent, log.answered, log.captured
        ));
        if let Some(k) = log.first_marginal {
            console::line(&format!(
                "replay: from frame {k} on, the captured run's timing decided (a reply within {} µs of its deadline)",
                hal_ethercat::replay::MARGIN.as_micros()
            ));
        }
        if let Some(why) = log.divergence {
            return Err(Error::Invalid(format!("the run left the capture: {why}")));
        }
    }
    result
}

/// The frames' way: the emulated rig of the profile, the capture, or the NIC.
fn transport(segment: &Segment, profile: Option<&WalkingProfile>) -> Result<Transport, Error> {
    match (segment, profile) {
        (Segment::Emulated, Some(p)) => Ok(Transport::InProcess(Box::new(EmulatedWire::new(p)?))),
        (Segment::Emulated, None) => Err(Error::Invalid("--emulated needs --config".into())),
        (Segment::Replay(r), _) => Ok(Transport::InProcess(Box::new(r.clone()))),
        (Segment::Nic, _) => Ok(Transport::RawSocket),
    }
}

fn probe(interface: &str, segment: &Segment, profile: Option<&WalkingProfile>) -> Result<(), Error> {
    let name = match segment {
        Segment::Emulated => "the emulated rig",
        Segment::Replay(_) => "the replayed capture",
        Segment::Nic => interface,
    };
    let found = hal_ethercat::probe(transport(segment, profile)?, interface).map_err(Error::Setup)?;
    console::line(&format!("{} subdevice(s) on {name}:", found.len()));
    console::line(
        "pos  addr    vendor      product     revision    state                               in/out bytes  name",
    );
    for f in &found {
        console::line(&format!(
            "{:<4} {:#06x}  {:#010x}  {:#010x}  {:#010x}  {:<34}  {:>3}/{:<3}       {}",
            f.position,
            f.address,
            f.vendor_id,
            f.product_id,
            f.revision,
            f.state,
            f.inputs_bytes,
            f.outputs_bytes,
            f.name
        ));
        match &f.health {
            Some(h) => console::line(&format!(
                "       link on ports {:?} (DL status {:#06x}), RX errors {}, lost links {}, watchdog expiries SM {} PDI {}, DC system-time difference {} ns",
                h.ports_with_link(),
                h.dl_status,
                h.rx_errors,
                h.lost_links,
                h.sm_watchdog_expiries,
                h.pdi_watchdog_expiries,
                h.dc_difference_ns
            )),
            None => console::line("       link and error registers: no answer"),
        }
        console::line(&format!("       DC mode at bring-up: {}", f.dc_mode));
        match &f.coe {
            Some(coe) => {
                let lists = [("RxPDOs (0x1C12, outputs)", &coe.rx_pdos), ("TxPDOs (0x1C13, inputs)", &coe.tx_pdos)];
                for (what, pdos) in lists {
                    if pdos.is_empty() {
                        continue;
                    }
                    console::line(&format!("       {what}, read over CoE, byte.bit of each entry:"));
                    for pdo in pdos {
                        console::line(&format!("         {}", placed_listing(pdo, pdos)));
                    }
                }
                if let Some(fw) = &coe.firmware {
                    console::line(&format!("       firmware (0x100A): {fw}"));
                }
                let sync: Vec<String> = coe.sync.iter().map(|(o, v)| format!("{o} = {v}")).collect();
                if !sync.is_empty() {
                    console::line(&format!(
                        "       SM parameters (:01 sync mode, :05 minimum cycle ns): {}",
                        sync.join(", ")
                    ));
                }
            }
            None => {
                for pdo in &f.pdos {
                    console::line(&format!("       {pdo} (from the SII)"));
                }
            }
        }
    }
    Ok(())
}

/// One assigned PDO with each entry's place (byte.bit) in the process
/// data of the PDOs assigned with it.
fn placed_listing(pdo: &hal_ethercat::objects::Pdo, all: &[hal_ethercat::objects::Pdo]) -> String {
    let start: usize =
        all.iter().take_while(|p| p.index != pdo.index).flat_map(|p| &p.entries).map(|e| usize::from(e.1)).sum();
    let mut bit = start;
    let mut parts = vec![];
    for (o, bits) in &pdo.entries {
        if o.0 != 0 {
            parts.push(format!("{o} {bits} bit @{}.{}", bit / 8, bit % 8));
        }
        bit += usize::from(*bits);
    }
    format!("{:#06x}: {}", pdo.index, parts.join(", "))
}

/// `probe --exchange N`: the segment at OP, N exchanges timed.
fn round_trips(segment: &Segment, p: &WalkingProfile, n: usize) -> Result<(), Error> {
    let transport = transport(segment, Some(p))?;
    let mut stage = EthercatStage::open(&p.ethercat, p.common.rate.period_s(), transport).map_err(Error::Setup)?;
    stage.enter_op().map_err(|e| Error::Setup(e.to_string()))?;
    let rt = stage.measure_round_trips(n);
    console::line(&format!(
        "{n} exchanges: round trip p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs; {} beyond frame_timeout_us = {}; {} failed",
        rt.quantile_us(0.5),
        rt.quantile_us(0.99),
        rt.quantile_us(0.999),
        rt.quantile_us(1.0),
        rt.beyond_timeout,
        p.ethercat.frame_timeout_us,
        rt.failed.len()
    ));
    let bins: Vec<String> =
        rt.histogram_us.iter().enumerate().filter(|(_, c)| **c > 0).map(|(us, c)| format!("{us}:{c}")).collect();
    console::line(&format!("histogram (µs:count): {}", bins.join(" ")));
    if let Some(first) = rt.failed.first() {
        console::line(&format!("first failure: {}", first.why));
    }
    if let Some(other) = rt.failed.iter().find(|f| !f.late) {
        console::line(&format!("first failure other than lateness: {}", other.why));
    }
    Ok(())
}
