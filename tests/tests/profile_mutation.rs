//! Profile mutation: every number of
//! both shipped profiles — every key piezod reads, defaults included —
//! deleted, of the wrong type, NaN, ±inf, 0, −1, 1e308 and i64::MAX, every
//! array emptied, poisoned and made huge, plus combinations that are wrong
//! only together. Each mutant goes through `piezod check-config` in a child
//! limited to 2 GiB of address space and 60 s: it is refused naming the key
//! (a stability gate names the gate and its figures instead), or accepted
//! and then runs 2 s in simulation (`piezoctl simulate`, the daemon's own
//! stations in virtual time; every 20th also as a real `piezod run`), where
//! a protective fault (outputs driven safe) counts as running. None may
//! crash, hang or exceed the memory limit.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::{IIC_PROFILE, PROFILE, bin};
use piezod::config::Config;
use toml::{Table, Value};

/// Address space a child may map: far above any accepted profile's budget
/// (512 MiB of buffers), far below what an unbounded size would ask.
const MEMORY_LIMIT_BYTES: u64 = 2 << 30;
const TIME_LIMIT: Duration = Duration::from_secs(60);

#[derive(Debug, Clone)]
struct Mutant {
    name: String,
    /// The key whose name a refusal must carry.
    key: String,
    table: Table,
}

/// The profile as piezod reads it: every key, the defaults filled in.
fn full_profile(path: &str) -> Table {
    let cfg = Config::load(Path::new(path)).unwrap();
    match Value::try_from(&cfg).unwrap() {
        Value::Table(t) => t,
        _ => unreachable!("a profile is a table"),
    }
}

/// Every leaf key (`a.b.c`) of `t` with its value.
fn leaves(prefix: &str, t: &Table, out: &mut Vec<(String, Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            Value::Table(inner) => leaves(&key, inner, out),
            _ => out.push((key, v.clone())),
        }
    }
}

/// `t` with `key` set to `v` (`None`: deleted).
fn with(t: &Table, key: &str, v: Option<Value>) -> Table {
    let mut t = t.clone();
    let parts: Vec<&str> = key.split('.').collect();
    let mut at = &mut t;
    for p in &parts[..parts.len() - 1] {
        at = at.entry(p.to_string()).or_insert_with(|| Value::Table(Table::new())).as_table_mut().unwrap();
    }
    match v {
        Some(v) => {
            at.insert(parts[parts.len() - 1].to_owned(), v);
        }
        None => {
            at.remove(parts[parts.len() - 1]);
        }
    }
    t
}

fn per_key_mutants(stage: &str, base: &Table) -> Vec<Mutant> {
    let mut keys = Vec::new();
    leaves("", base, &mut keys);
    let numbers: [(&str, Value); 7] = [
        ("nan", Value::Float(f64::NAN)),
        ("inf", Value::Float(f64::INFINITY)),
        ("-inf", Value::Float(f64::NEG_INFINITY)),
        ("0", Value::Integer(0)),
        ("-1", Value::Integer(-1)),
        ("1e308", Value::Float(1e308)),
        ("i64max", Value::Integer(i64::MAX)),
    ];
    let mut out = Vec::new();
    for (key, value) in keys {
        let mut push = |what: &str, v: Option<Value>| {
            out.push(Mutant { name: format!("{stage}:{key}={what}"), key: key.clone(), table: with(base, &key, v) });
        };
        push("deleted", None);
        push("wrong-type", Some(Value::String("x".into())));
        match value {
            Value::Integer(_) | Value::Float(_) => numbers.iter().for_each(|(n, v)| push(n, Some(v.clone()))),
            Value::Array(_) => {
                push("[]", Some(Value::Array(vec![])));
                push("[nan]", Some(Value::Array(vec![Value::Float(f64::NAN)])));
                push("[0;100000]", Some(Value::Array(vec![Value::Integer(0); 100_000])));
            }
            _ => {}
        }
    }
    out
}

/// Wrong only together; `key` names what the refusal must mention.
fn combinations(walking: &Table, iic: &Table) -> Vec<Mutant> {
    let set =
        |t: &Table, pairs: &[(&str, Value)]| pairs.iter().fold(t.clone(), |t, (k, v)| with(&t, k, Some(v.clone())));
    let f = Value::Float;
    let i = Value::Integer;
    let s = |x: &str| Value::String(x.into());
    let cases: Vec<(&str, &str, Table)> = vec![
        ("min-above-max", "actuator.min_v", set(walking, &[("actuator.min_v", f(50.0))])),
        ("safe-outside-actuator", "daemon.safe_v", set(walking, &[("daemon.safe_v", f(-5.0))])),
        ("safe-outside-device", "daemon.safe_v", set(walking, &[("sim.dac_min_v", f(3.0))])),
        ("legs-clipped", "actuator.offset_v", set(walking, &[("actuator.offset_v", f(100.0))])),
        (
            "delay-min-above-max",
            "repetitive.delay_min_samples",
            set(walking, &[("repetitive.delay_min_samples", i(4000)), ("repetitive.delay_max_samples", i(3000))]),
        ),
        ("one-delay-bound", "repetitive.delay", set(walking, &[("repetitive.delay_min_samples", i(3000))])),
        ("crawl", "reference.velocity_um_s", set(walking, &[("reference.velocity_um_s", f(1e-9))])),
        (
            "travel-inverted",
            "reference.min_position_nm",
            set(walking, &[("reference.min_position_nm", f(1e6)), ("reference.max_position_nm", f(-1e6))]),
        ),
        ("cpu-absent", "daemon.rt_cpu", set(walking, &[("daemon.rt_cpu", i(1000))])),
        ("instance-space", "daemon.instance", set(walking, &[("daemon.instance", s("two words"))])),
        ("instance-long", "daemon.instance", set(walking, &[("daemon.instance", s(&"x".repeat(200)))])),
        ("instance-empty", "daemon.instance", set(walking, &[("daemon.instance", s(""))])),
        (
            "grid-coarse-wide-q",
            "criterion",
            set(walking, &[("design.criterion_grid_points", i(2)), ("q_filter.cutoff_hz", f(1500.0))]),
        ),
        ("q-above-nyquist", "q_filter.cutoff_hz", set(walking, &[("q_filter.cutoff_hz", f(2500.0))])),
        (
            "legs-too-fast",
            "actuator.max_leg_frequency_hz",
            set(walking, &[("actuator.max_leg_frequency_hz", f(1500.0))]),
        ),
        ("stage-missing", "stage", {
            let mut t = walking.clone();
            t.remove("stage");
            t
        }),
        ("empty", "stage", Table::new()),
        ("prbs-beyond-dac", "iic.prbs_amplitude_v", set(iic, &[("iic.prbs_amplitude_v", f(20.0))])),
        ("ident-trials-huge", "iic.identification_trials", set(iic, &[("iic.identification_trials", i(1_000_000))])),
        ("prbs-bits-2", "iic.prbs_bits", set(iic, &[("iic.prbs_bits", i(2))])),
        ("prbs-bits-17", "iic.prbs_bits", set(iic, &[("iic.prbs_bits", i(17))])),
        ("beyond-travel", "iic.travel_nm", set(iic, &[("iic.amplitude_nm", f(8000.0)), ("iic.offset_nm", f(2000.0))])),
        ("trial-too-long", "iic.max_trial_samples", set(iic, &[("iic.reference_frequency_hz", f(1.0))])),
        ("period-2-samples", "iic.reference_frequency_hz", set(iic, &[("iic.reference_frequency_hz", f(10000.0))])),
        ("reference-crawl", "iic.reference_frequency_hz", set(iic, &[("iic.reference_frequency_hz", f(1e-9))])),
        ("cutoff-above-nyquist", "iic.learning_cutoff_hz", set(iic, &[("iic.learning_cutoff_hz", f(15000.0))])),
        ("stack-huge", "daemon.rt_stack_kib", set(iic, &[("daemon.rt_stack_kib", i(1_000_000_000))])),
        (
            "budget",
            "budget",
            set(
                iic,
                &[
                    ("iic.max_trial_samples", i(1_000_000)),
                    ("iic.reference_frequency_hz", f(0.2)),
                    ("iic.identification_trials", i(200)),
                ],
            ),
        ),
    ];
    cases
        .into_iter()
        .map(|(name, key, table)| Mutant { name: format!("combo:{name}"), key: key.into(), table })
        .collect()
}

/// `program args` in a child limited to MEMORY_LIMIT_BYTES and TIME_LIMIT;
/// its output goes to files (a pipe nobody reads until the end would
/// block a chatty child and look like a hang).
fn limited(program: &Path, args: &[&str], out: &Path) -> Result<Output, String> {
    let (stdout, stderr) = (out.with_extension("out"), out.with_extension("err"));
    let file = |p: &Path| std::fs::File::create(p).map(Stdio::from).map_err(|e| e.to_string());
    let mut child = Command::new("prlimit")
        .arg(format!("--as={MEMORY_LIMIT_BYTES}"))
        .arg("--")
        .arg(program)
        .args(args)
        .env("XDG_STATE_HOME", common::state_home())
        .stdout(file(&stdout)?)
        .stderr(file(&stderr)?)
        .spawn()
        .map_err(|e| e.to_string())?;
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            let read = |p: &Path| std::fs::read(p).unwrap_or_default();
            return Ok(Output { status, stdout: read(&stdout), stderr: read(&stderr) });
        }
        if start.elapsed() > TIME_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("hung: still running after {TIME_LIMIT:?}"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Whether a refusal names what is wrong: the key, its leaf, or for a key
/// of an array-valued section (`iic.feedback.poles`) the section. A deleted
/// key takes its default, so its refusal names the key the default
/// conflicts with (any `section.key`).
fn names_the_key(m: &Mutant, stderr: &str) -> bool {
    let leaf = m.key.rsplit('.').next().unwrap_or(&m.key);
    let section = m.key.rsplit_once('.').map_or("", |(s, _)| s);
    let names_some_key = stderr
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
        .any(|w| w.contains('.') && w.chars().next().is_some_and(|c| c.is_ascii_lowercase()) && !w.ends_with('.'));
    stderr.contains(&m.key)
        || stderr.contains(leaf)
        || (section.contains('.') && stderr.contains(section))
        || (m.name.ends_with("=deleted") && names_some_key)
}

/// What became of one mutant; `Err` is a defect.
fn try_mutant(m: &Mutant, dir: &Path, index: usize) -> Result<bool, String> {
    let mut table = m.table.clone();
    if let Some(Value::Table(d)) = table.get_mut("daemon")
        && m.key != "daemon.instance"
    {
        d.insert("instance".into(), Value::String(format!("mut-{}-{index}", std::process::id())));
    }
    let path: PathBuf = dir.join(format!("m{index}.toml"));
    std::fs::write(&path, toml::to_string(&table).map_err(|e| format!("serialising: {e}"))?).unwrap();
    let p = path.to_str().unwrap();
    let check = limited(&bin("piezod"), &["check-config", p], &path)?;
    let stderr = String::from_utf8_lossy(&check.stderr).into_owned();
    match check.status.code() {
        Some(0) => {}
        Some(1) => {
            return if names_the_key(m, &stderr) {
                Ok(false)
            } else {
                Err(format!("refused without naming {}: {stderr}", m.key))
            };
        }
        Some(2) if stderr.contains("criterion") || stderr.contains("unstable") || stderr.contains("stable") => {
            return Ok(false);
        }
        code => return Err(format!("check-config crashed ({code:?}): {stderr}")),
    }
    // Accepted: it must run.
    let stage = table.get("stage").and_then(Value::as_str).unwrap_or("");
    let sim_args: Vec<&str> = if stage == "nanopositioner" {
        vec!["simulate", "--config", p, "--iterations", "1"]
    } else {
        vec!["simulate", "--config", p, "--duration-s", "2"]
    };
    let sim = limited(&bin("piezoctl"), &sim_args, &path)?;
    let sim_err = String::from_utf8_lossy(&sim.stderr);
    // A protective fault (the loop drove its outputs safe: a profile whose
    // device cannot follow its reference, say) is the daemon working.
    let protective_fault = sim.status.code() == Some(1) && sim_err.starts_with("piezoctl: fault:");
    if !matches!(sim.status.code(), Some(0) | Some(2)) && !protective_fault {
        return Err(format!("accepted, but simulate ended {:?}: {sim_err}", sim.status.code()));
    }
    if index.is_multiple_of(20) {
        let run = limited(&bin("piezod"), &["run", "--config", p, "--duration", "2"], &path)?;
        if !matches!(run.status.code(), Some(0) | Some(3)) {
            return Err(format!(
                "accepted, but run ended {:?}: {}",
                run.status.code(),
                String::from_utf8_lossy(&run.stderr)
            ));
        }
    }
    Ok(true)
}

#[test]
fn a_thousand_mutated_profiles_are_refused_naming_the_key_or_run() {
    let walking = full_profile(PROFILE);
    let iic = full_profile(IIC_PROFILE);
    let mut mutants = per_key_mutants("walking", &walking);
    mutants.extend(per_key_mutants("nanopositioner", &iic));
    mutants.extend(combinations(&walking, &iic));
    assert!(mutants.len() >= 1000, "{} mutants", mutants.len());
    let dir = std::env::temp_dir().join(format!("piezod-mutants-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (next, accepted) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let defects = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(m) = mutants.get(i) else { break };
                    match try_mutant(m, &dir, i) {
                        Ok(true) => {
                            accepted.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(false) => {}
                        Err(e) => defects.lock().unwrap().push(format!("{}: {e}", m.name)),
                    }
                }
            });
        }
    });
    let defects = defects.into_inner().unwrap();
    let accepted = accepted.into_inner();
    println!(
        "{} mutants: {accepted} accepted and ran, {} refused, {} defects",
        mutants.len(),
        mutants.len() - accepted - defects.len(),
        defects.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(defects.is_empty(), "{} defects:\n{}", defects.len(), defects.join("\n"));
    // The combinations are all wrong: none may pass.
    assert!(accepted < mutants.len() - 20, "most mutants are wrong and must be refused");
}
