//! piezod: the real-time control daemon for piezo motion stages.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use daemon::alloc_counter::CountingAllocator;
use daemon::config::Config;
use daemon::design_report::DesignSummary;
use daemon::runtime::{self, PreparedStage, RunOptions};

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

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Hal {
    /// The simulated stage of the config's [sim] section, paced in real time.
    Sim,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the control loop. Exit 0 after a clean stop, 3 after a fault, 1 on error.
    Run {
        #[arg(long)]
        config: PathBuf,
        #[arg(long, value_enum, default_value_t = Hal::Sim)]
        hal: Hal,
        /// Stop after this many seconds.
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
    /// print what would run. Exit 0 if it would run, 1 if not.
    CheckConfig { file: PathBuf },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("piezod: {e}");
            ExitCode::from(1)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode, String> {
    match cli.command {
        Command::CheckConfig { file } => {
            let cfg = Config::load(&file).map_err(|e| e.to_string())?;
            let p = runtime::prepare(&cfg, false)?;
            let what = match &p.stage {
                PreparedStage::Walking { plan, design, .. } => {
                    print!("{}", DesignSummary::new(&cfg.dvrc_design_params(), design));
                    let range =
                        plan.delay_range.map_or("—".into(), |r| format!("[{}, {}]", r.min_samples, r.max_samples));
                    format!(
                        "{} at {} µm/s, nominal N = {}, delay range {range}",
                        p.controller, cfg.reference.velocity_um_s, plan.nominal_delay_samples
                    )
                }
                PreparedStage::Nanopositioner { .. } => format!(
                    "{}: identification ({} trials of PRBS), then learning on a {} nm, {} Hz triangle, {} periods per trial",
                    p.controller,
                    cfg.iic.identification_trials,
                    cfg.iic.amplitude_nm,
                    cfg.iic.reference_frequency_hz,
                    cfg.iic.periods_per_trial
                ),
            };
            println!(
                "would run: {what}, {} Hz, SCHED_FIFO {} on CPU {}, overruns: {:?}",
                cfg.rt_loop.sample_rate_hz,
                cfg.daemon.rt_priority,
                cfg.daemon.rt_cpu.map_or("any".into(), |c| c.to_string()),
                cfg.daemon.overrun_policy,
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Run { config, hal: Hal::Sim, duration, require_rt, json } => {
            if let Some(d) = duration
                && !(d.is_finite() && d > 0.0)
            {
                return Err(format!("--duration {d} must be > 0"));
            }
            let cfg = Config::load(&config).map_err(|e| e.to_string())?;
            let report = runtime::run(&cfg, &RunOptions { duration_s: duration, require_rt })?;
            if json {
                println!("{}", serde_json::to_string(&report).map_err(|e| e.to_string())?);
            } else {
                print!("{}", runtime::summary_text(&report));
            }
            Ok(if report.fault.is_some() { ExitCode::from(3) } else { ExitCode::SUCCESS })
        }
    }
}
