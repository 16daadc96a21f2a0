//! piezod: the real-time control daemon for piezo motion stages.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::{Parser, Subcommand};
use hal_ethercat::replay::Replay;
use piezod::backends::{self, Nic};
use piezod::config::{Config, HalBackend};
use piezod::error::{Error, ensure};
use piezod::ethercat::probe::{self, Segment};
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
    /// data. `--emulated` probes the in-process emulator of `--config`,
    /// `--replay` a recorded segment.
    Probe {
        /// The NIC the segment hangs on (needs CAP_NET_RAW).
        #[arg(long, required_unless_present_any = ["emulated", "replay"])]
        interface: Option<String>,
        #[arg(long, requires = "config")]
        emulated: bool,
        /// Answer from this capture of a segment instead (Wireshark's
        /// pcapng or tcpdump's pcap of a `probe` run, `--exchange` as
        /// then): each frame must be the captured one; the first that is
        /// not is named.
        #[arg(long, conflicts_with = "emulated")]
        replay: Option<PathBuf>,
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
        Command::Probe { interface, emulated, replay, config, exchange } => {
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
            let segment = match (emulated, replay) {
                (true, _) => Segment::Emulated,
                (false, Some(path)) => Segment::Replay(Replay::open(&path).map_err(Error::Invalid)?),
                (false, None) => Segment::Nic,
            };
            probe::run(&interface, &segment, profile.as_ref(), exchange)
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
