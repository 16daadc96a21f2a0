//! 10⁶ commands, random and structured, through decoding and the walking
//! piezo's validation: nothing panics,
//! every refusal carries a documented code and a reason that fits its 127
//! bytes (128 with the NUL), and a refused request leaves the validator's baseline — what the
//! next validation builds on, and what the loop runs — exactly as it was.
//! The nanopositioner's requests share the decoding; its learner is tested
//! with its own requests in `iic_daemon`.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use piezod::assemble::{Simulator, WalkingParts, prepare_walking, walking_validator};
use piezod::config::Config;
use protocol::messages::{COMMAND_DATA, Command, TEXT_BYTES, VERSION};
use protocol::{CommandKind, Reject, Rejection, Request, Routed, StageRequest, WalkingRequest};

/// xorshift64*: reproducible, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn pick<T: Copy>(&mut self, from: &[T]) -> T {
        from[(self.next() % from.len() as u64) as usize]
    }
}

/// Values a hostile client would try, and some a careful one would send.
const VALUES: &[f64] = &[
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    2.8e-3,
    2.85e-3,
    5.0,
    10.0,
    -10.0,
    12.0,
    7869.0,
    1e12,
    -1e15,
    1e308,
    -1e308,
    1e-300,
    50.0,
    101.0,
    3050.0,
    3100.0,
    3238.0,
    4000.5,
    4_294_967_296.0,
    f64::MIN_POSITIVE,
];

const LENGTHS: &[u32] = &[0, 1, 2, 3, 50, 100, 101, 102, COMMAND_DATA as u32, COMMAND_DATA as u32 + 1, u32::MAX];

fn structured(rng: &mut Rng, q: &[f64]) -> Command {
    let kind = rng.pick(CommandKind::ALL) as u32;
    let args = [rng.pick(VALUES), rng.pick(VALUES), rng.pick(VALUES), rng.pick(VALUES)];
    let mut c = Command::new(kind, args);
    c.len = rng.pick(LENGTHS);
    let n = (c.len as usize).min(COMMAND_DATA);
    match rng.next() % 4 {
        // The running Q, perhaps with one tap changed: close to acceptable.
        0 if n >= q.len() => {
            c.data[..q.len()].copy_from_slice(q);
            c.len = q.len() as u32;
            if rng.next().is_multiple_of(2) {
                c.data[(rng.next() % q.len() as u64) as usize] = rng.pick(VALUES);
            }
        }
        _ => c.data[..n].iter_mut().for_each(|v| *v = rng.pick(VALUES)),
    }
    if rng.next().is_multiple_of(16) {
        // Anywhere beyond `len` too.
        c.data[(rng.next() % COMMAND_DATA as u64) as usize] = rng.pick(VALUES);
    }
    c
}

fn random(rng: &mut Rng) -> Command {
    let mut c = Command::new(rng.next() as u32 % 20, [0.0; 4]);
    if rng.next().is_multiple_of(4) {
        c.version = rng.next() as u32;
    }
    // Each field either garbage or left plausible, so that every check is reached.
    if rng.next().is_multiple_of(2) {
        c.len = rng.next() as u32;
    }
    if rng.next().is_multiple_of(2) {
        c.args.iter_mut().for_each(|a| *a = f64::from_bits(rng.next()));
    }
    if rng.next().is_multiple_of(2) {
        let n = (rng.next() % COMMAND_DATA as u64) as usize;
        c.data[..n].iter_mut().for_each(|v| *v = f64::from_bits(rng.next()));
    }
    c
}

#[test]
fn a_million_commands_never_panic_and_every_refused_one_changes_nothing() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-dvrc.toml");
    let mut cfg = Config::load(std::path::Path::new(path)).unwrap();
    // The design's own minimum grid: the same checks, quicker.
    cfg.design.criterion_grid_points = 2;
    let profile = cfg.check().unwrap().walking().unwrap();
    let WalkingParts { plan, design, .. } = prepare_walking(&profile, &Simulator, false).unwrap().parts;
    let q = design.q_taps.clone();
    let mut validator = walking_validator(&profile, *design, &plan).unwrap();
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let (mut decoded, mut accepted, mut codes) = (0u64, 0u64, [0u64; 11]);
    for i in 0..1_000_000u32 {
        let c = if i.is_multiple_of(5) { random(&mut rng) } else { structured(&mut rng, &q) };
        let outcome = Request::try_from(&c).and_then(|r| {
            decoded += 1;
            assert!(r.is_finite(), "decoded with a non-finite value: {r:?}");
            let before = validator.baseline();
            // Sorted as piezod's IPC thread sorts it: the loop's own
            // requests never reach the validator.
            let outcome = WalkingRequest::route(r.clone()).and_then(|routed| match routed {
                Routed::Stage(w) => validator.validate(&w),
                Routed::Loop(_) => {
                    Err(Rejection::new(Reject::NotApplicable, format!("{}: the loop's", r.kind().name())))
                }
            });
            if outcome.is_err() {
                assert_eq!(validator.baseline(), before, "a refused {r:?} changed the baseline");
            }
            outcome.map(|_| ())
        });
        match outcome {
            Ok(()) => accepted += 1,
            Err(e) => {
                assert!(Reject::ALL.contains(&e.code));
                // The reply keeps TEXT_BYTES - 1 bytes and a NUL.
                assert!(!e.reason.is_empty() && e.reason.len() < TEXT_BYTES, "{}: {}", e.reason.len(), e.reason);
                codes[e.code as usize] += 1;
                if c.version != VERSION {
                    assert_eq!(e.code, Reject::Version);
                }
            }
        }
    }
    println!("1e6 commands: {decoded} decoded, {accepted} accepted; refusals by code {codes:?}");
    assert!(decoded > 100_000 && accepted > 100, "the generator must reach validation: {decoded}, {accepted}");
    // Every code but Busy (no queue here: the Steering's, tested end to end)
    // and Denied (a read-only bridge's, tests/bridge.rs).
    for &code in Reject::ALL.iter().filter(|&&c| c != Reject::Busy && c != Reject::Denied) {
        assert!(codes[code as usize] > 0, "{code} never refused: {codes:?}");
    }
}

#[test]
fn a_speed_the_memory_cannot_hold_is_refused_with_a_reason_that_fits_at_20_khz() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-dvrc.toml");
    let mut cfg = Config::load(std::path::Path::new(path)).unwrap();
    cfg.design.criterion_grid_points = 2;
    cfg.rt_loop.sample_rate_hz = 20_000.0;
    let profile = cfg.check().unwrap().walking().unwrap();
    let WalkingParts { plan, design, .. } = prepare_walking(&profile, &Simulator, false).unwrap().parts;
    let mut validator = walking_validator(&profile, *design, &plan).unwrap();
    for um_s in [0.013_579, -0.024_681, 1.234_567] {
        let Err(e) = validator.validate(&WalkingRequest::Velocity { um_s }) else { continue };
        assert!(e.reason.len() < TEXT_BYTES, "{} bytes: {}", e.reason.len(), e.reason);
        println!("{um_s} µm/s: {}", e.reason);
    }
    let e = validator.validate(&WalkingRequest::Velocity { um_s: 0.013_579 }).unwrap_err();
    assert_eq!(e.code, Reject::OutOfRange, "{}", e.reason);
    assert!(e.reason.contains("the memory holds") && e.reason.ends_with("a new profile"), "{}", e.reason);
}
