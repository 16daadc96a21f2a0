//! piezoctl: the user's tool for piezod — a running daemon's status,
//! scope, record and set; the design report; simulations in virtual time;
//! plots.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use control_core::design::{ControllerKind, DvrcDesign};
use control_core::rt::{DelayResolution, LearningPosition};
use piezoctl::client::deadline::Deadline;
use piezoctl::client::remote::Remote;
use piezoctl::client::{self, Link, set::SetWhat};
use piezoctl::error::Error;
use piezoctl::report::plot::{self, Panel, Series};
use piezoctl::report::sim as sim_report;
use piezoctl::sim::nanopositioner::{IicSpec, Mismatch, simulate_iic};
use piezoctl::sim::walking::{SimulationSpec, simulate};
use piezoctl::sim::wave::simulate_wave;
use piezod::config::{Config, NanopositionerProfile, Profile, WalkingProfile};
use piezod::design_report::DesignSummary;
use protocol::messages::Command as WireCommand;
use protocol::{Addressed, Axis};

#[derive(Debug, Parser)]
#[command(name = "piezoctl", version, about = "Design, simulate and steer piezod-controlled piezo stages")]
struct Cli {
    /// Reach the daemon through a piezod-bridge at this Zenoh endpoint
    /// (e.g. `tcp/10.0.0.2:7447`) instead of over iceoryx2 on this host:
    /// status, scope, record, set and fleet.
    #[arg(long, global = true, value_name = "ENDPOINT")]
    zenoh: Option<String>,
    /// A Zenoh client configuration (JSON5) to reach the bridge with: its
    /// endpoint, user and password (deploy/zenoh/make-credentials.sh
    /// writes one per user); --zenoh may then be left out. Commands are sent
    /// as its user, whom an authenticating bridge checks.
    #[arg(long, global = true, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// With --zenoh: the host the instance runs on (its bridge's --host); default: any.
    #[arg(long, global = true)]
    host: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The running daemon's state and statistics (one line).
    Status {
        /// `daemon.instance` of its profile.
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
        #[arg(long)]
        json: bool,
    },
    /// Live numbers of a running daemon, once a second.
    Scope {
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Characters of the error trace.
        #[arg(long, default_value_t = 60)]
        width: usize,
    },
    /// Every instance visible: on this host, or with --zenoh every instance
    /// a bridge serves (host, instance, state, rms, overruns, fault).
    Fleet {
        #[arg(long)]
        json: bool,
    },
    /// Plot a recording: a data-recorder file (F.mcap, or its CSV) as a
    /// panel per axis and the loop; a telemetry CSV as error, its PSD and N(α).
    Plot {
        csv: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Change a running daemon's parameters; prints its answer. Exit 0 when
    /// accepted, 2 when rejected (the loop then runs on unchanged).
    Set {
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
        /// The axis the request addresses (a three-axis nanopositioner: x, y or z).
        #[arg(long, default_value = "x", value_parser = parse_axis)]
        axis: Axis,
        #[command(subcommand)]
        what: SetWhat,
    },
    /// Record to a file. With --signals, the data recorder: the named
    /// signals, every cycle or every --divide-th, from --pre seconds before
    /// the trigger to --duration seconds after it (default: until Ctrl-C or
    /// record-stop), to F.mcap or F.csv on this host (over --zenoh too);
    /// every gap located in the file.
    /// Without --signals, every telemetry field to CSV
    /// plus a JSON sidecar with the sample count, gaps and latency. Exit 2
    /// when anything was lost or the file is partial.
    Record {
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
        /// Seconds (after the trigger, with --signals); without --signals 10 by default.
        #[arg(long)]
        duration: Option<f64>,
        #[arg(long)]
        out: Option<PathBuf>,
        /// Signals, comma-separated: `e_nm` (every axis), `y.e_nm` (one), `state` (the loop's); see docs/recorder.md.
        #[arg(long)]
        signals: Option<String>,
        /// immediate, command (then `piezoctl trigger`), fault, trial, or a
        /// threshold crossing: 'e_nm>50' (rising), 'y.y_nm<-10' (falling), 'e_nm<>0' (either).
        #[arg(long, default_value = "immediate")]
        trigger: String,
        /// Seconds kept before the trigger.
        #[arg(long, default_value_t = 0.0)]
        pre: f64,
        /// One row every N cycles of the loop.
        #[arg(long, default_value_t = 1)]
        divide: u32,
        /// MCAP chunks uncompressed (default: zstd).
        #[arg(long)]
        no_compression: bool,
    },
    /// Fire the running recording's `command` trigger.
    Trigger {
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
    },
    /// End the running recording (its tool then finishes the file).
    RecordStop {
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
    },
    /// Wave tables (nanopositioner; docs/waves.md): load a wave file into
    /// the daemon (checked there against the profile's travel, speed,
    /// acceleration and longest trial), start it (the IIC learns it), stop
    /// it (at the end of its period, holding where it starts), show what is
    /// loaded. Exit 2 when the daemon refuses, with its reason.
    Wave {
        #[arg(long, global = true, default_value = "nanopositioner")]
        instance: String,
        #[command(subcommand)]
        what: WaveWhat,
    },
    /// The running daemon's flight recorder.
    Blackbox {
        #[command(subcommand)]
        what: BlackboxVerb,
    },
    /// Re-run a flight-recorder dump (piezod's `NAME.blackbox` directory, or
    /// its `blackbox export` MCAP) in virtual time and check every output bit for bit. Exit 0 when
    /// identical, 2 at the first divergence (printed), 1 on error.
    Replay {
        dump: PathBuf,
        /// Run the recorded inputs through this profile instead, open loop,
        /// and compare its outputs with the recorded ones.
        #[arg(long)]
        profile: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Print the DVRC design (T, L, Q and stability criterion (8)) of a config.
    ///
    /// Exits 0 when criterion (8) holds with Q, 2 when it does not, 1 on error.
    Design {
        #[arg(long)]
        config: PathBuf,
        /// Print one JSON object instead of the text report.
        #[arg(long)]
        json: bool,
        /// Draw criterion (8) with and without Q against the bound (PNG).
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
        /// Write the ZPETC L in the format of `set learning-filter`.
        #[arg(long, value_name = "FILE.toml")]
        export_learning: Option<PathBuf>,
        /// Write the Q taps in the format of `set q-filter --taps-file`.
        #[arg(long, value_name = "FILE.txt")]
        export_q: Option<PathBuf>,
    },
    /// Run the closed loop against the simulated stage in virtual time.
    ///
    /// Exits 0 when the run stayed stable, 2 when the supervisor had to
    /// intervene or samples were rejected, 1 on error.
    #[command(allow_negative_numbers = true)]
    Simulate {
        #[arg(long)]
        config: PathBuf,
        /// none, rc, horc or dvrc (default: `repetitive.controller` of the config).
        #[arg(long)]
        controller: Option<ControllerKind>,
        /// Ramp velocity of the reference (default: `reference.velocity_um_s`).
        #[arg(long, allow_negative_numbers = true)]
        velocity_um_s: Option<f64>,
        /// Walking piezo: simulated seconds (default 120, at most 600).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Start of the steady-state window (default: half the duration).
        #[arg(long)]
        settle_s: Option<f64>,
        #[arg(long)]
        json: bool,
        /// Error, its PSD and N(α) as the paper's Figs. 5 and 7 (PNG).
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
        /// Every sample as CSV.
        #[arg(long, value_name = "FILE.csv")]
        record: Option<PathBuf>,
        /// Walking piezo: also run with the disturbance off and report that
        /// rms as `noise_floor_nm` (doubles the run time).
        #[arg(long)]
        noise_floor: bool,
        /// Walking piezo: before-memory (Fig. 1 as printed) or after-memory
        /// (default: `repetitive.learning_filter_position`).
        #[arg(long)]
        learning_filter_position: Option<LearningPosition>,
        /// Walking piezo: nearest-sample (eq. (7)) or interpolated
        /// (default: `repetitive.delay_resolution`).
        #[arg(long)]
        delay_resolution: Option<DelayResolution>,
        /// Walking piezo: bandwidth of the N tracker, 0 for the raw N
        /// (default: `repetitive.delay_smoothing_hz`).
        #[arg(long)]
        delay_smoothing_hz: Option<f64>,
        /// Nanopositioner profiles: learning iterations after identification
        /// (default 30, at most 1000).
        #[arg(long)]
        iterations: Option<usize>,
        /// Nanopositioner: the Fig. 6 experiment at this frequency.
        #[arg(long, requires = "mismatch")]
        mismatch_bin_hz: Option<f64>,
        /// rho-minus-one or model-sign (sim-hal/MODELLING.md's two readings).
        #[arg(long, requires = "mismatch_bin_hz")]
        mismatch: Option<Mismatch>,
        /// φ at the mismatch bin (default 1).
        #[arg(long, requires = "mismatch")]
        mismatch_phi: Option<f64>,
        /// Nanopositioner: keep ρ and φ as configured (no automated tuning).
        #[arg(long)]
        no_auto_tune: bool,
        /// Nanopositioner: learn this wave table (docs/waves.md) instead of
        /// the profile's reference; a raster reports its clocks and the
        /// error at its pixel pulses.
        #[arg(long, value_name = "WAVE.toml")]
        wave: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum BlackboxVerb {
    /// Write the last `blackbox.seconds` of cycles to a dump now; prints its path.
    Save {
        #[arg(long, default_value = "walking-piezo")]
        instance: String,
        /// Also copy the dump to this directory once written.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A dump as one MCAP file: its files as attachments (`piezoctl replay
    /// F.mcap` replays it), its cycles and changes as channels to plot.
    Export {
        dump: PathBuf,
        #[arg(long, value_name = "F.mcap")]
        out: PathBuf,
    },
}

/// Longest a verb may wait on a daemon beyond its own duration.
const IPC_DEADLINE: Duration = Duration::from_secs(10);

/// Exit code of a usage error (BSD's EX_USAGE): not 2, which means "rejected".
const EXIT_USAGE: u8 = 64;

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let usage = e.use_stderr();
            let _ = e.print();
            return if usage { ExitCode::from(EXIT_USAGE) } else { ExitCode::SUCCESS };
        }
    };
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            piezod::console::error(&format!("piezoctl: {e}"));
            ExitCode::from(e.exit_code())
        }
    }
}

/// Longest walking-piezo simulation: its trace is kept in memory
/// (≈ 100 bytes a sample: 240 MB at 4 kHz).
const MAX_SIMULATED_S: f64 = 600.0;

/// Most IIC iterations one simulation runs.
const MAX_ITERATIONS: f64 = 1000.0;

/// `v` if it lies in `[lo, hi]` (NaN does not), else an error naming `flag`.
fn bounded(flag: &str, v: f64, lo: f64, hi: f64) -> Result<f64, Error> {
    if (lo..=hi).contains(&v) { Ok(v) } else { Err(Error::Invalid(format!("{flag} {v} must lie in [{lo}, {hi}]"))) }
}

/// Refuses the flags that were given (`true`) but belong to `other`.
#[derive(Debug, Subcommand)]
enum WaveWhat {
    /// Load a wave file (TOML: segments per axis, or a raster; docs/waves.md).
    Load {
        #[arg(long)]
        file: PathBuf,
    },
    /// Play the loaded wave from the next trial boundary.
    Start,
    /// Stop it at the end of its period.
    Stop,
    /// What is loaded, and whether it plays.
    Show,
}

fn refuse_flags(flags: &[(&str, bool)], other: &str) -> Result<(), Error> {
    let given: Vec<&str> = flags.iter().filter(|(_, on)| *on).map(|(f, _)| *f).collect();
    if given.is_empty() { Ok(()) } else { Err(Error::Invalid(format!("{} applies to {other} only", given.join(", ")))) }
}

/// `piezoctl trigger` and `record-stop`: prints the daemon's answer.
fn recorder_request(link: &Link, instance: &str, r: protocol::Request) -> Result<ExitCode, Error> {
    rejected_is_2(client::recording::control(link, instance, r).map(|session| piezoctl::say!("recording {session}")))
}

/// A request the daemon refused exits 2 (its reason printed), as `set` does.
fn rejected_is_2(r: Result<(), Error>) -> Result<ExitCode, Error> {
    match r {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(Error::Request(rejection)) => {
            piezod::console::error(&format!("piezoctl: {rejection}"));
            Ok(ExitCode::from(2))
        }
        Err(e) => Err(e),
    }
}

/// `--duration` and its kin: finite and positive.
fn positive_s(flag: &str, v: f64) -> Result<Duration, Error> {
    if v.is_finite() && v > 0.0 {
        Ok(Duration::from_secs_f64(v))
    } else {
        Err(Error::Invalid(format!("{flag} {v} must be > 0")))
    }
}

fn run(cli: Cli) -> Result<ExitCode, Error> {
    let link = || -> Result<Link, Error> {
        match (&cli.zenoh, &cli.zenoh_config) {
            (None, None) if cli.host.is_some() => Err(Error::Invalid("--host needs --zenoh".into())),
            (None, None) => Ok(Link::Local),
            (endpoint, file) => {
                Ok(Link::Remote(Remote::connect(endpoint.as_deref(), file.as_deref(), cli.host.as_deref())?))
            }
        }
    };
    let remote = cli.zenoh.is_some() || cli.zenoh_config.is_some();
    match cli.command {
        Command::Status { instance, json } => {
            let _deadline = Deadline::arm(IPC_DEADLINE, &instance, remote);
            let s = client::status(&link()?, &instance, Duration::from_secs(3))?;
            if json {
                let view = client::StatusView::new(&instance, &s);
                piezoctl::say!("{}", serde_json::to_string(&view).map_err(|e| Error::Invalid(e.to_string()))?);
            } else {
                piezoctl::say!("{instance}: {}", client::status_line(&s));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Scope { instance, duration, width } => {
            let duration = duration.map(|d| positive_s("--duration", d)).transpose()?;
            client::scope::run(link()?, &instance, duration, width)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Fleet { json } => fleet(link()?, json),
        Command::Plot { csv, out } => {
            let panels = if piezoctl::report::recording::is_recording(&csv) {
                piezoctl::report::recording::panels(&csv)?
            } else {
                sim_report::record_panels(&csv)?
            };
            plot::render_png(&out, &panels, 1000, 380)?;
            piezoctl::say!("plot written to {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Set { instance, axis, what } => {
            let command = WireCommand::try_from(&Addressed { axis, request: what.request()? })?;
            let (reply, waited) = match what {
                SetWhat::Setpoint { nm, wait_on_target: true, timeout, .. } => {
                    let timeout = positive_s("--timeout", timeout)?;
                    let _deadline = Deadline::arm(IPC_DEADLINE + timeout, &instance, remote);
                    client::on_target::set_and_wait(&link()?, &instance, axis, command, nm, timeout)?
                }
                _ => {
                    let _deadline = Deadline::arm(IPC_DEADLINE, &instance, remote);
                    (client::send_command(&link()?, &instance, command, Duration::from_secs(5))?, None)
                }
            };
            let mut answer =
                serde_json::json!({"accepted": reply.accepted == 1, "code": reply.code, "reason": reply.text()});
            if let Some(w) = &waited {
                answer["on_target"] = w.on_target.into();
                answer["waited_s"] = w.waited_s.into();
                answer["e_nm"] = w.e_nm.into();
            }
            piezoctl::say!("{answer}");
            Ok(match (reply.accepted == 1, waited) {
                (false, _) => ExitCode::from(2),
                (true, Some(w)) if !w.on_target => ExitCode::from(3),
                _ => ExitCode::SUCCESS,
            })
        }
        Command::Record { instance, duration, out, signals: Some(signals), trigger, pre, divide, no_compression } => {
            let out =
                out.ok_or_else(|| Error::Invalid("--signals records to a file: give --out F.mcap or F.csv".into()))?;
            if !(pre.is_finite() && pre >= 0.0) {
                return Err(Error::Invalid(format!("--pre {pre}: seconds ≥ 0")));
            }
            let duration_s = duration.map(|d| positive_s("--duration", d).map(|d| d.as_secs_f64())).transpose()?;
            let divider = divide.max(1);
            let o = client::recording::RecordOptions {
                signals,
                trigger,
                pre_s: pre,
                duration_s,
                divider,
                out,
                compress: !no_compression,
            };
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(signal, std::sync::Arc::clone(&stop))
                    .map_err(|e| Error::Invalid(e.to_string()))?;
            }
            let r = match client::recording::record(&link()?, &instance, &o, &stop) {
                Ok(r) => r,
                Err(e) => return rejected_is_2(Err(e)),
            };
            piezoctl::say!("{}", serde_json::to_string(&r).map_err(|e| Error::Invalid(e.to_string()))?);
            let clean = r.lost == 0 && r.partial.is_none() && r.rows > 0;
            Ok(if clean { ExitCode::SUCCESS } else { ExitCode::from(2) })
        }
        Command::Wave { instance, what } => {
            let _deadline = Deadline::arm(IPC_DEADLINE, &instance, remote);
            let link = link()?;
            let answer = match what {
                WaveWhat::Load { file } => client::wave::load(&link, &instance, &file),
                WaveWhat::Start => client::wave::order(&link, &instance, protocol::Request::WaveStart),
                WaveWhat::Stop => client::wave::order(&link, &instance, protocol::Request::WaveStop),
                WaveWhat::Show => client::wave::order(&link, &instance, protocol::Request::WaveShow),
            };
            rejected_is_2(answer.map(|text| piezoctl::say!("{text}")))
        }
        Command::Trigger { instance } => recorder_request(&link()?, &instance, protocol::Request::RecordTrigger),
        Command::RecordStop { instance } => recorder_request(&link()?, &instance, protocol::Request::RecordStop),
        Command::Record { instance, duration, out, .. } => {
            let duration = duration.unwrap_or(10.0);
            let length = positive_s("--duration", duration)?;
            let _deadline = Deadline::arm(length + IPC_DEADLINE, &instance, remote);
            let r = client::record(&link()?, &instance, length, out.as_deref())?;
            piezoctl::say!("{}", serde_json::to_string(&r).map_err(|e| Error::Invalid(e.to_string()))?);
            if let Some(why) = &r.partial {
                return Err(Error::Invalid(format!("the record is partial: {why}")));
            }
            if r.samples == 0 {
                return Err(Error::Invalid(format!("no samples from '{instance}' in {duration} s")));
            }
            let clean = r.sequence_gaps == 0 && r.lost_samples == 0;
            Ok(if clean { ExitCode::SUCCESS } else { ExitCode::from(2) })
        }
        Command::Blackbox { what: BlackboxVerb::Save { instance, out } } => {
            let _deadline = Deadline::arm(IPC_DEADLINE + Duration::from_secs(30), &instance, remote);
            let path = client::blackbox::save(&link()?, &instance, out.as_deref())?;
            piezoctl::say!("{}", path.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Blackbox { what: BlackboxVerb::Export { dump, out } } => {
            let bytes = piezoctl::blackbox_mcap::export(&dump, &out)?;
            piezoctl::say!("{} ({bytes} bytes)", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay { dump, profile, json } => piezoctl::replay::run(&dump, profile.as_deref(), json),
        Command::Design { config, json, plot, export_learning, export_q } => {
            design(&config, json, plot.as_deref(), export_learning.as_deref(), export_q.as_deref())
        }
        Command::Simulate {
            config,
            controller,
            velocity_um_s,
            duration_s,
            settle_s,
            json,
            plot,
            record,
            noise_floor,
            learning_filter_position,
            delay_resolution,
            delay_smoothing_hz,
            iterations,
            mismatch_bin_hz,
            mismatch,
            mismatch_phi,
            no_auto_tune,
            wave,
        } => {
            let mut cfg = Config::load(&config).map_err(piezod::error::Error::from)?;
            if let Profile::Nanopositioner(p) = cfg.check()? {
                let fs = p.common.rate.hz();
                let walking_only = [
                    ("--controller", controller.is_some()),
                    ("--velocity-um-s", velocity_um_s.is_some()),
                    ("--duration-s", duration_s.is_some()),
                    ("--settle-s", settle_s.is_some()),
                    ("--record", record.is_some()),
                    ("--noise-floor", noise_floor),
                    ("--learning-filter-position", learning_filter_position.is_some()),
                    ("--delay-resolution", delay_resolution.is_some()),
                    ("--delay-smoothing-hz", delay_smoothing_hz.is_some()),
                ];
                refuse_flags(&walking_only, "a walking-piezo profile")?;
                let iterations = bounded("--iterations", iterations.unwrap_or(30) as f64, 1.0, MAX_ITERATIONS)?;
                let mismatch = match mismatch_bin_hz.zip(mismatch) {
                    Some((f, m)) => {
                        let f = bounded("--mismatch-bin-hz", f, f64::MIN_POSITIVE, fs / 2.0)?;
                        Some((f, m, bounded("--mismatch-phi", mismatch_phi.unwrap_or(1.0), 0.0, 1.0)?))
                    }
                    None => None,
                };
                let spec = IicSpec {
                    iterations: iterations as usize,
                    mismatch,
                    auto_tune: p.iic.trial.auto_tune && !no_auto_tune,
                };
                if let Some(path) = wave {
                    refuse_flags(&[("--plot", plot.is_some()), ("--mismatch", spec.mismatch.is_some())], "--wave")?;
                    return wave_cmd(&p, &path, &spec, json);
                }
                return iic_cmd(&p, &spec, json, plot.as_deref());
            }
            let nanopositioner_only = [
                ("--iterations", iterations.is_some()),
                ("--mismatch-bin-hz", mismatch_bin_hz.is_some()),
                ("--no-auto-tune", no_auto_tune),
                ("--wave", wave.is_some()),
            ];
            refuse_flags(&nanopositioner_only, "a nanopositioner profile")?;
            // The overrides are checked with the profile they change.
            cfg.repetitive.controller = controller.unwrap_or(cfg.repetitive.controller);
            cfg.reference.velocity_um_s = velocity_um_s.unwrap_or(cfg.reference.velocity_um_s);
            let rep = &mut cfg.repetitive;
            rep.learning_filter_position = learning_filter_position.unwrap_or(rep.learning_filter_position);
            rep.delay_resolution = delay_resolution.unwrap_or(rep.delay_resolution);
            rep.delay_smoothing_hz = delay_smoothing_hz.unwrap_or(rep.delay_smoothing_hz);
            let p = cfg.check()?.walking()?;
            let fs = p.common.rate.hz();
            let duration_s = bounded("--duration-s", duration_s.unwrap_or(120.0), 1.0 / fs, MAX_SIMULATED_S)?;
            let settle_s = bounded("--settle-s", settle_s.unwrap_or(duration_s / 2.0), 0.0, duration_s)?;
            let spec = SimulationSpec {
                kind: p.design.repetitive.controller,
                velocity_um_s: p.reference.velocity_um_s,
                duration_s,
                settle_s,
                noise_floor,
            };
            simulate_cmd(&p, &spec, json, plot.as_deref(), record.as_deref())
        }
    }
}

fn design(
    config: &Path,
    json: bool,
    plot_path: Option<&Path>,
    export_learning: Option<&Path>,
    export_q: Option<&Path>,
) -> Result<ExitCode, Error> {
    let cfg = Config::load(config).map_err(piezod::error::Error::from)?;
    let Profile::WalkingPiezo(p) = cfg.check()? else {
        return Err(Error::Invalid(
            "the design report is for DVRC profiles; for a nanopositioner profile, \
             `piezoctl simulate` reports the feedback margins, the identification and the learning"
                .into(),
        ));
    };
    let params = &p.design;
    let d = DvrcDesign::new(params).map_err(|e| piezod::error::Error::design("design failed", e))?;
    let summary = DesignSummary::new(params, &d);
    print_report(json, &summary, |s| s.to_string())?;
    if let Some(path) = plot_path {
        plot::render_png(path, &[criterion_panel(&d)], 1000, 600)?;
        if !json {
            piezoctl::say!("plot written to {}", path.display());
        }
    }
    let write = |path: &Path, text: String| std::fs::write(path, text).map_err(|e| Error::file(path, e));
    if let Some(path) = export_learning {
        let l = client::set::LearningFile {
            num: d.learning.filter.num().coeffs().to_vec(),
            den: d.learning.filter.den().coeffs().to_vec(),
            preview_samples: d.learning.preview_samples,
        };
        write(path, toml::to_string(&l).map_err(|e| Error::file(path, e))?)?;
    }
    if let Some(path) = export_q {
        write(path, d.q_taps.iter().map(|h| format!("{h}\n")).collect())?;
    }
    Ok(if summary.criterion_holds { ExitCode::SUCCESS } else { ExitCode::from(2) })
}

/// Criterion (8) with and without Q against the bound, as the paper's Fig. 6.
fn criterion_panel(d: &DvrcDesign) -> Panel {
    // From 1 Hz (DC cannot sit on a log axis; the curve is −∞ dB there), with
    // a floor so the exact nulls of Q stay drawable.
    const FROM_HZ: f64 = 1.0;
    const FLOOR_DB: f64 = -140.0;
    let curve = |db: &[f64]| -> Vec<(f64, f64)> {
        let freqs = d.criterion.freqs_hz().iter();
        freqs.zip(db).filter(|(f, _)| **f >= FROM_HZ).map(|(&f, &v)| (f, v.max(FLOOR_DB))).collect()
    };
    let nyquist = d.criterion.freqs_hz().last().copied().unwrap_or(FROM_HZ);
    let bound = vec![(FROM_HZ, d.with_q.bound_db), (nyquist, d.with_q.bound_db)];
    Panel {
        title: "Criterion (8): |Q(1 − T L z^ld)| against 1/√(M − m + 1)".into(),
        x_label: "frequency (Hz)".into(),
        y_label: "magnitude (dB)".into(),
        log_x: true,
        series: vec![
            Series::new("without Q", curve(&d.without_q.curve_db), plot::BLACK_LINE),
            Series::new("with Q", curve(&d.with_q.curve_db), plot::BLUE_LINE),
            Series::new(format!("bound {:.1} dB", d.with_q.bound_db), bound, plot::GREY_LINE).dashed(),
        ],
    }
}

fn simulate_cmd(
    p: &WalkingProfile,
    spec: &SimulationSpec,
    json: bool,
    plot_path: Option<&Path>,
    record: Option<&Path>,
) -> Result<ExitCode, Error> {
    let (report, trace) = simulate(p, spec)?;
    print_report(json, &report, sim_report::text)?;
    if let Some(path) = record {
        sim_report::write_csv(path, &trace).map_err(|e| Error::file(path, e))?;
    }
    if let Some(path) = plot_path {
        let fs = p.common.rate.hz();
        plot::render_png(path, &sim_report::panels(&report, &trace, fs)?, 1000, 380)?;
    }
    Ok(if report.stable { ExitCode::SUCCESS } else { ExitCode::from(2) })
}

fn iic_cmd(p: &NanopositionerProfile, spec: &IicSpec, json: bool, plot_path: Option<&Path>) -> Result<ExitCode, Error> {
    let (report, traces) = simulate_iic(p, spec)?;
    print_report(json, &report, sim_report::iic_text)?;
    if let Some(path) = plot_path {
        plot::render_png(path, &sim_report::iic_panels(&report, &traces)?, 1000, 380)?;
    }
    Ok(if report.rolled_back_at.is_none() { ExitCode::SUCCESS } else { ExitCode::from(2) })
}

/// `simulate --wave`: the wave compiled and checked as piezod would, then learned.
fn wave_cmd(p: &NanopositionerProfile, path: &Path, spec: &IicSpec, json: bool) -> Result<ExitCode, Error> {
    let file = piezoctl::wave_file::read(path)?;
    let wave = p.iic.wave(&file, p.common.rate.hz()).map_err(|e| Error::file(path, e))?;
    let report = simulate_wave(p, &wave, spec)?;
    print_report(json, &report, sim_report::wave_text)?;
    Ok(ExitCode::SUCCESS)
}

/// `piezoctl fleet`: a line per instance (or one JSON array).
fn fleet(link: Link, json: bool) -> Result<ExitCode, Error> {
    let rows = match &link {
        Link::Remote(r) => r.fleet(Duration::from_secs(3))?,
        Link::Local => client::local_fleet(Duration::from_secs(2)),
    };
    if json {
        piezoctl::say!("{}", serde_json::to_string(&rows).map_err(|e| Error::Invalid(e.to_string()))?);
    } else if rows.is_empty() {
        piezoctl::say!("no piezod instance visible");
    }
    for r in rows.iter().filter(|_| !json) {
        let num = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.2} nm"));
        piezoctl::say!(
            "{:<16} {:<24} {:<8} rms {:>10}  overruns {:>6}  {}",
            r.host,
            r.instance,
            r.state.unwrap_or("no status"),
            num(r.rms_error_nm),
            r.overruns.map_or("—".into(), |o| o.to_string()),
            r.fault.as_deref().map_or(String::new(), |f| format!("FAULT: {f}"))
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `x`, `y` or `z`.
fn parse_axis(s: &str) -> Result<Axis, String> {
    Axis::ALL.iter().copied().find(|a| a.name() == s).ok_or_else(|| format!("unknown axis '{s}': expected x, y or z"))
}

/// A report as one pretty JSON object (`--json`) or as its text.
fn print_report<T: serde::Serialize>(json: bool, report: &T, text: impl FnOnce(&T) -> String) -> Result<(), Error> {
    if json {
        piezoctl::say!("{}", serde_json::to_string_pretty(report).map_err(|e| Error::Invalid(e.to_string()))?);
    } else {
        piezod::console::text(&text(report));
    }
    Ok(())
}
