//! piezod: the real-time control daemon for piezo motion stages.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::{Parser, Subcommand};
use hal_ethercat::{EthercatStage, Transport};
use piezod::backends::{self, Nic};
use piezod::config::{Config, HalBackend, WalkingProfile};
use piezod::error::{Error, ensure};
use piezod::ethercat::EmulatedWire;
use piezod::rt::alloc_counter::CountingAllocator;
use piezod::supervisor::claim::Claim;
use piezod::supervisor::{self, RunOptions};
use piezod::{check_report, console};

/// Counts allocations per thread, so the final summary can show that the RT
/// thread made none (a check that costs one thread-local flag test).
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[derive(Debug, Parser)]
#[command(name = "piezod", version, about = "Hard real-time control daemon for piezo motion stages")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the control loop. Exit 0 after a clean stop, 3 after a fault, 2
    /// when the design is not stable, 1 on another error.
    Run {
        #[arg(long)]
        config: PathBuf,
        /// The backend (default: the profile's `daemon.hal`).
        #[arg(long, value_enum)]
        hal: Option<HalBackend>,
        /// Stop after the loop has run this many seconds (from its first
        /// cycle: a fieldbus's last bring-up step is not counted).
        #[arg(long)]
        duration: Option<f64>,
        /// Refuse to run without SCHED_FIFO, locked memory and CPU pinning.
        #[arg(long)]
        require_rt: bool,
        /// Final summary as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Validate a config: parse it, run the design and criterion (8), and
    /// print what would run. Exit 0 if it would run, 2 if a stability gate
    /// fails, 1 on another error.
    CheckConfig { file: PathBuf },
    /// A new rig's first step: bring the EtherCAT segment to PRE-OP and
    /// list every subdevice — position, address, identity, state, process
    /// data. `--emulated` probes the in-process emulator of `--config`.
    Probe {
        /// The NIC the segment hangs on (needs CAP_NET_RAW).
        #[arg(long, required_unless_present = "emulated")]
        interface: Option<String>,
        #[arg(long, requires = "config")]
        emulated: bool,
        #[arg(long)]
        config: Option<PathBuf>,
        /// Then bring the segment to OP (needs `--config` for the terminal
        /// map) and time this many process-data exchanges, one per period.
        #[arg(long, requires = "config")]
        exchange: Option<usize>,
    },
}

fn main() -> ExitCode {
    // First: a stop signal from here on ends piezod through the safe stop.
    let term = match supervisor::signals::install() {
        Ok(term) => term,
        Err(e) => {
            console::error(&format!("piezod: {e}"));
            return ExitCode::from(e.exit_code());
        }
    };
    piezod::logging::init();
    match run(Cli::parse(), term) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if !matches!(e, Error::Faulted(_)) {
                console::error(&format!("piezod: {e}"));
            }
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(cli: Cli, term: Arc<AtomicBool>) -> Result<(), Error> {
    match cli.command {
        Command::CheckConfig { file } => check_report::check_config(&Config::load(&file)?),
        Command::Probe { interface, emulated, config, exchange } => {
            // The profile, read once: the emulated rig and the terminal map.
            let profile = config
                .map(|path| {
                    let mut cfg = Config::load(&path)?;
                    if let Some(i) = &interface {
                        cfg.ethercat.interface = i.clone();
                    }
                    cfg.check()?.walking()
                })
                .transpose()?;
            let interface =
                interface.or_else(|| profile.as_ref().map(|p| p.ethercat.interface.clone())).unwrap_or_default();
            probe(&interface, emulated, profile.as_ref())?;
            match (exchange, &profile) {
                (Some(n), Some(p)) => round_trips(emulated, p, n),
                _ => Ok(()),
            }
        }
        Command::Run { config, hal, duration, require_rt, json } => {
            if let Some(d) = duration {
                ensure(d.is_finite() && d > 0.0, || format!("--duration {d} must be > 0"))?;
            }
            let mut cfg = Config::load(&config)?;
            if let Some(hal) = hal {
                cfg.daemon.hal = hal;
            }
            // The instance name becomes a path: checked before it is used.
            let profile = cfg.check()?;
            // Before the stage is opened: one daemon per instance.
            let claim = Arc::new(Claim::take(&profile.common().daemon().instance)?);
            let opts = RunOptions { term, claim, duration_s: duration, require_rt };
            let report = backends::with_backend(&profile, Nic::Open, supervisor::Runs(&opts))?;
            if json {
                console::line(&serde_json::to_string(&report).map_err(|e| Error::Setup(e.to_string()))?);
            } else {
                console::text(&supervisor::summary_text(&report));
            }
            match report.fault {
                Some(f) => Err(Error::Faulted(f)),
                None => Ok(()),
            }
        }
    }
}

/// The frames' way for `probe`: the emulated rig of the profile, or the NIC.
fn probe_transport(emulated: bool, profile: Option<&WalkingProfile>) -> Result<Transport, Error> {
    match (emulated, profile) {
        (true, Some(p)) => Ok(Transport::InProcess(Box::new(EmulatedWire::new(p)?))),
        _ => Ok(Transport::RawSocket),
    }
}

fn probe(interface: &str, emulated: bool, profile: Option<&WalkingProfile>) -> Result<(), Error> {
    let name = if emulated { "the emulated rig" } else { interface };
    let found = hal_ethercat::probe(probe_transport(emulated, profile)?, interface).map_err(Error::Setup)?;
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
fn round_trips(emulated: bool, p: &WalkingProfile, n: usize) -> Result<(), Error> {
    let transport = probe_transport(emulated, Some(p))?;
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
        console::line(&format!("first failure: {first}"));
    }
    if let Some(other) = rt.failed.iter().find(|f| !f.contains("frame late")) {
        console::line(&format!("first failure other than lateness: {other}"));
    }
    Ok(())
}
