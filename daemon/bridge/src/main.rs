//! `piezod-bridge`: piezod beyond its host. For each daemon instance it
//! serves (those named, or every instance it finds in piezod's runtime
//! directory, as they come and go), it relays the iceoryx2 telemetry and
//! status to Zenoh unchanged, the data recorder's rows while a recording
//! started through it is listened to ([`recording`]), answers Zenoh queries
//! on the command key through the instance's request-response service and
//! on the run key with the run's description (`protocol::remote` has the
//! keys). A process of its own: never inside piezod, never on its RT CPU
//! (deploy/piezod-bridge@.service).

mod counters;
mod payload;
mod recording;
mod relay;
mod sessions;
mod steering;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;
use protocol::notify::Notifier;

use crate::sessions::Bridge;
use crate::steering::Steering;

/// Relays piezod instances' telemetry, status and commands over Zenoh.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    /// An instance to serve (repeat for more); none: every instance found
    /// in piezod's runtime directory, picked up and dropped as they start and stop.
    #[arg(long = "instance")]
    instances: Vec<String>,
    /// This host's name in the keys (`piezod/<host>/<instance>/…`); default: the hostname.
    #[arg(long)]
    host: Option<String>,
    /// A Zenoh configuration file (JSON5); the flags below override it.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// A Zenoh endpoint to connect to (e.g. `tcp/10.0.0.2:7447`; repeat for more).
    #[arg(long)]
    connect: Vec<String>,
    /// A Zenoh endpoint to listen on (e.g. `tcp/0.0.0.0:7447`; repeat for more).
    #[arg(long)]
    listen: Vec<String>,
    /// Multicast scouting (finding peers on the LAN without an endpoint).
    #[arg(long, value_parser = on_off)]
    multicast: Option<bool>,
    /// Stop after this many seconds (default: on SIGINT/SIGTERM).
    #[arg(long, value_parser = seconds)]
    duration: Option<f64>,
    /// Forward commands: `authenticated` those of the Zenoh users named in
    /// `--operators` (the Zenoh configuration must authenticate every peer
    /// and control access: deploy/zenoh/); `unauthenticated` every peer's
    /// that reaches the endpoint (a network that is itself the boundary:
    /// loopback, a dedicated link). Without it the bridge is read-only and
    /// refuses every command with code `denied` (deploy/SECURITY.md).
    #[arg(long, value_parser = ["authenticated", "unauthenticated"])]
    steer: Option<String>,
    /// With `--steer authenticated`: the file naming the Zenoh users who may
    /// steer, one per line; every other authenticated user may watch.
    #[arg(long, requires = "steer")]
    operators: Option<PathBuf>,
}

fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("'{s}': a finite number of seconds ≥ 0")),
    }
}

fn on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("'{s}': expected on or off")),
    }
}

fn main() -> ExitCode {
    use std::io::IsTerminal as _;
    let ansi = std::io::stderr().is_terminal();
    tracing_subscriber::fmt().with_env_filter(env_filter()).with_writer(std::io::stderr).with_ansi(ansi).init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            eprintln!("piezod-bridge: {e}");
            ExitCode::FAILURE
        }
    }
}

fn env_filter() -> tracing_subscriber::EnvFilter {
    tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,zenoh=warn".into())
}

fn run(cli: Cli) -> Result<(), String> {
    let host = match cli.host {
        Some(h) => h,
        None => hostname()?,
    };
    for name in std::iter::once(&host).chain(&cli.instances) {
        if !protocol::remote::is_key_segment(name) {
            return Err(format!("'{name}' cannot be part of a Zenoh key (no / * $ ? # @ or spaces)"));
        }
    }
    let config = sessions::zenoh_config(cli.zenoh_config.as_deref(), &cli.connect, &cli.listen, cli.multicast)?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| format!("signal handler: {e}"))?;
    }
    let steering = match (cli.steer.as_deref(), &cli.operators) {
        (None, _) => Steering::ReadOnly,
        (Some("unauthenticated"), None) => Steering::Unauthenticated,
        (Some("authenticated"), Some(file)) => Steering::authenticated(file, &config)?,
        (Some("authenticated"), None) => return Err("--steer authenticated needs --operators FILE".into()),
        (Some(_), _) => return Err("--operators goes with --steer authenticated only".into()),
    };
    let connects = config.get_json("connect/endpoints").is_ok_and(|e| e != "[]" && e != "null");
    let mut bridge = Bridge::open(config, host, cli.instances, steering, connects)?;
    let deadline = cli.duration.map(|s| Instant::now() + Duration::from_secs_f64(s));
    // `READY=1` once it serves (systemd's notify protocol; whoever started
    // it knows then that a Zenoh peer can reach the instances), and
    // `STATUS=` whenever what it serves changes.
    let (notifier, mut ready, mut said) = (Notifier::from_env(), false, None);
    while !stop.load(Ordering::Relaxed) && deadline.is_none_or(|d| Instant::now() < d) {
        bridge.pump();
        if !ready && bridge.serving() {
            notifier.send("READY=1");
            ready = true;
        }
        if said != Some(bridge.changes()) {
            notifier.send(&format!("STATUS={}", bridge.summary()));
            said = Some(bridge.changes());
        }
    }
    notifier.send("STOPPING=1");
    bridge.close();
    Ok(())
}

/// This machine's host name.
fn hostname() -> Result<String, String> {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is writable for its length; gethostname NUL-terminates within it or fails.
    if unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } != 0 {
        return Err(format!("gethostname: {}", std::io::Error::last_os_error()));
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8(buf[..end].to_vec()).map_err(|_| "the hostname is not UTF-8: set --host".into())
}
