//! The backend against the emulator in process: the real ethercrab stack
//! (init, SII, PDO map, watchdog, DC, SAFE-OP, OP in step with SYNC0, LRW
//! with working counters) — protocol and logic, not hardware timing. Each
//! fault is injected between two cycles and must fail the very next
//! exchange, naming the subdevice.
//!
//! The terminals' firmware counts SYNC0s without a frame on the host's
//! clock. These tests' threads are ordinary ones sharing two cores with
//! each other, off the CPU for milliseconds at a time, so the rigs here run
//! with that check off (limit 0: OP still waits for SYNC0 and 200 ms); the
//! test of the check sets the firmware's own limit just before it drives the
//! clock itself, and the daemon's tests, whose RT thread runs at SCHED_FIFO,
//! hold the check (`emulator.sync_error_limit`).

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::sync::{Arc, Mutex};

use common::{Shared, cycle, driven, ethercrab_now, open, opened, opened_with, params, rig, walk};
use ecat_emu::{ForeignFrames, Rig, RigParams, esc, rig as at};
use hal::{CapacitiveSensor, CycleIo, Encoder, Error as _, ErrorKind, PiezoDac};
use hal_ethercat::{EthercatConfig, EthercatStage, Transport, Wire};

#[test]
fn the_encoder_counts_follow_the_stage_across_16_bit_wraps() {
    // Preset near the top of the 16-bit counter: the first counts wrap it.
    let (mut stage, rig) = open(RigParams { encoder_preset_counts: 65530, ..params() }, |_| {});
    assert_eq!(stage.limits_v(), (0.0, 48.0));
    let sim_counts = |rig: &Shared| rig.0.lock().unwrap().sim().clone().counts().unwrap();
    let (c0, s0) = (stage.counts().unwrap(), sim_counts(&rig));
    let mut wraps = 0;
    let mut last_raw = 65530i64;
    for k in 0..40_000 {
        cycle(&mut stage, walk(k)).unwrap();
        stage.begin_cycle().unwrap();
        // The stage's counts lag the emulated encoder by one fieldbus cycle;
        // after this begin they are the counts the last frame brought.
        let c = stage.counts().unwrap() - c0;
        let raw = (c + 65530).rem_euclid(65536);
        wraps += i32::from((raw - last_raw).abs() > 30_000);
        last_raw = raw;
        let s = sim_counts(&rig) - s0;
        assert!((c - s).abs() <= 20, "cycle {k}: stage {c} counts, simulator {s}");
        stage.end_cycle().unwrap();
        assert!(stage.displacement_nm().unwrap().is_finite());
    }
    assert!(wraps >= 1, "the counter never wrapped");
}

#[test]
fn each_fault_fails_the_next_exchange_naming_the_subdevice() {
    type Inject = fn(&mut Rig);
    // (fault, kind, reason, whether the safe outputs still reach the DAC)
    let cases: [(Inject, ErrorKind, &str, bool); 6] = [
        (
            |r| r.segment.escs[at::ENCODER].lose_mapping(),
            ErrorKind::Disconnected,
            "working counter of the process data (got 3, expected 6)",
            false,
        ),
        (
            |r| r.segment.escs[at::ENCODER].silent = true,
            ErrorKind::Disconnected,
            "subdevice 2 (encoder, EL5101): does not answer",
            true,
        ),
        (
            |r| r.segment.escs[at::DAC].leave_op(esc::code::FATAL_SYNC_ERROR),
            ErrorKind::Disconnected,
            "subdevice 1 (DAC, EL4134): left OP",
            false,
        ),
        (
            |r| r.faults.drop_frames = true,
            ErrorKind::Timeout,
            "frame lost, more in a row than ethercat.max_missed_frames (got 3, expected 2)",
            false,
        ),
        (
            |r| r.segment.escs[at::COUPLER].jump_clock(1_000_000),
            ErrorKind::Other,
            "subdevice 0 (DC reference, EK1100): distributed clock lost sync",
            true,
        ),
        (|r| r.faults.frozen[at::ADC] = true, ErrorKind::Timeout, "subdevice 3 (sensor, EL3102): stale inputs", true),
    ];
    for (inject, kind, says, deliverable) in cases {
        let (mut stage, rig) = open(params(), |_| {});
        for k in 0..100 {
            cycle(&mut stage, walk(k)).unwrap();
        }
        inject(&mut rig.0.lock().unwrap());
        // A fault of the outputs fails the first exchange after it; one of
        // the inputs is seen by that exchange and reported by the next
        // begin_cycle. Stale inputs take `stale_cycles` (3) frames more,
        // after the one that still brings the last fresh value.
        // Lost frames ride through `max_missed_frames` (2) before the fault.
        let defaults = EthercatConfig::default();
        let allowed = if says.contains("stale") {
            defaults.stale_cycles + 3
        } else if says.contains("frame lost") {
            defaults.max_missed_frames + 2
        } else {
            2
        };
        let e = (0..allowed).find_map(|k| cycle(&mut stage, walk(k as usize)).err()).expect(says);
        assert_eq!(e.kind(), kind, "{e}");
        assert!(e.to_string().contains(says), "{e}");
        // The safe write: 0 V reaches the legs, unless the fault is on the
        // outputs' path: a DAC out of OP holds 0 V itself; with the frames
        // gone, it leaves OP when the SYNC0s without them reach its limit
        // (here within 100 ms; on an RT host's limit, within a millisecond).
        stage.write_volts(&[0.0; 4]).unwrap();
        assert_eq!(stage.end_cycle().is_ok(), deliverable, "{says}");
        let mut r = rig.0.lock().unwrap();
        if says.contains("frame lost") {
            assert!(r.applied_v().iter().any(|&v| v > 1.0), "the legs hold until the watchdog");
            r.idle(ethercrab_now() + 101_000_000);
        }
        assert_eq!(r.applied_v(), [0.0; 4], "{says}: the legs at 0 V");
        drop(r);
        // A lasting fault stays until the inputs are good again (a clock
        // jump is one event: the next cycles are consistent again).
        if !says.contains("distributed clock") {
            assert!(stage.begin_cycle().is_err(), "{says}");
        }
    }
}

#[test]
fn a_wrong_product_id_is_refused_naming_the_position_and_both_ids() {
    let mut rig = rig(params());
    rig.replace_product(at::DAC, 0x1024_3052); // an EL4132 where the EL4134 belongs
    let e = EthercatStage::open(
        &EthercatConfig::default(),
        250e-6,
        Transport::InProcess(Box::new(Shared(Arc::new(Mutex::new(rig))))),
    )
    .unwrap_err();
    assert!(e.contains("position 1") && e.contains("0x10263052") && e.contains("0x10243052"), "{e}");
}

#[test]
fn the_dac_watchdog_drops_the_outputs_to_0_v_when_the_frames_stop() {
    // The sync check off (limit 0): the watchdog alone guards the outputs.
    let (mut stage, rig) = open(params(), |_| {});
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    let mut rig = rig.0.lock().unwrap();
    assert!(driven(&rig), "the legs are driven");
    // piezod gone: no frames for longer than watchdog_ms (100 ms).
    let now = ethercrab_now();
    rig.idle(now + 99_000_000);
    assert!(driven(&rig), "not before the watchdog time");
    rig.idle(now + 101_000_000);
    assert_eq!(rig.applied_v(), [0.0; 4]);
    assert_eq!(rig.segment.escs[at::DAC].al_status_code(), esc::code::SM_WATCHDOG);
}

#[test]
fn the_watchdog_guards_the_outputs_even_where_the_sii_leaves_its_trigger_bit_out() {
    // An EL4134 description whose output SyncManager's control byte lacks
    // the watchdog trigger (0x24 instead of 0x64): the master sets the
    // bit before SAFE-OP (else the firmware refuses an armed watchdog with
    // 0x001F), and the watchdog drops the legs when the frames stop.
    let (mut stage, rig) = open(params(), |r| {
        r.replace_terminal(at::DAC, |t| t.sii.sync_managers[2].control = 0x24);
    });
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    let mut rig = rig.0.lock().unwrap();
    assert!(driven(&rig));
    rig.idle(ethercrab_now() + 101_000_000);
    assert_eq!(rig.applied_v(), [0.0; 4]);
    assert_eq!(rig.segment.escs[at::DAC].al_status_code(), esc::code::SM_WATCHDOG);
}

#[test]
fn frames_that_pause_in_op_lose_it_and_a_pause_before_start_does_not() {
    // Start-up work between bring-up and the loop (design, IPC, recorder:
    // 0.29 s once measured) happens before `start`, in SAFE-OP with OP
    // pending: the terminals wait (the EL4134's watchdog, 100 ms, runs out
    // there unpunished), and OP then comes with the frames.
    let (mut stage, rig) = opened(params(), |_| {});
    std::thread::sleep(std::time::Duration::from_millis(300));
    stage.start().unwrap();
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    assert!(driven(&rig.0.lock().unwrap()));
    // The same pause once in OP — what the bring-up did before it left OP
    // to `start` — and the firmware's own limit (4): the DAC terminal
    // leaves OP with a sync error and drops the legs.
    {
        let mut r = rig.0.lock().unwrap();
        r.segment.escs.iter_mut().for_each(|e| e.firmware.sync_error_limit = 4);
        r.idle(ethercrab_now() + 2_000_000);
        assert_eq!(r.applied_v(), [0.0; 4], "2 ms without frames: the legs at 0 V");
        assert_eq!(r.segment.escs[at::DAC].al_status_code(), esc::code::SYNC_ERROR);
    }
    let e = cycle(&mut stage, walk(0)).unwrap_err();
    assert!(e.to_string().contains("subdevice 1 (DAC, EL4134): left OP with AL status code 0x001a"), "{e}");
}

#[test]
fn out_of_range_leg_volts_are_an_error_never_clipped() {
    let (mut stage, _rig) = open(params(), |_| {});
    let e = stage.write_volts(&[24.0, 24.0, 24.0, 48.5]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);
    assert!(stage.write_volts(&[f64::NAN, 0.0, 0.0, 0.0]).is_err(), "a NaN is refused");
}

#[test]
fn a_loop_that_follows_the_phase_correction_locks_onto_the_dc_shift() {
    // The RT loop's pacing, in small: absolute deadlines one period apart
    // plus the stage's correction (spun to, so the sleep's granularity does
    // not blur it). Whatever the start phase, the frames settle at the
    // profile's shift after SYNC0 (125 µs).
    let (mut stage, _rig) = open(params(), |_| {});
    let period = std::time::Duration::from_micros(250);
    let mut deadline = std::time::Instant::now() + period;
    let mut errors = vec![];
    for k in 0..2000 {
        while std::time::Instant::now() < deadline {
            std::hint::spin_loop();
        }
        cycle(&mut stage, walk(k)).unwrap();
        errors.push(stage.phase_error_ns());
        let c = stage.phase_correction_ns();
        deadline += period;
        deadline = if c >= 0 {
            deadline + std::time::Duration::from_nanos(c as u64)
        } else {
            deadline - std::time::Duration::from_nanos((-c) as u64)
        };
    }
    let tail = &errors[1500..];
    let median = {
        let mut t = tail.to_vec();
        t.sort_unstable();
        t[t.len() / 2]
    };
    println!("phase error: first {} ns, median of the last 500 {median} ns", errors[0]);
    assert!(median.abs() < 10_000, "the frames stay {median} ns off the shift");
}

/// The rig's wire with ecat-emu's four foreign frames after each reply.
struct Junk {
    rig: Shared,
    foreign: ForeignFrames,
}

impl Wire for Junk {
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        let ok = self.rig.pass(frame, now_ns);
        self.foreign.after_reply(frame);
        ok
    }

    fn foreign(&mut self, buf: &mut [u8]) -> Option<usize> {
        self.foreign.next(buf)
    }
}

#[test]
fn foreign_frames_on_the_wire_are_counted_and_change_nothing() {
    let rig = Shared(Arc::new(Mutex::new(rig(params()))));
    let junk = Junk { rig: rig.clone(), foreign: ForeignFrames::new(4) };
    let mut stage =
        EthercatStage::open(&EthercatConfig::default(), 250e-6, Transport::InProcess(Box::new(junk))).unwrap();
    stage.start().unwrap();
    cycle(&mut stage, walk(0)).unwrap();
    let before = stage.foreign_frames();
    for k in 0..1000 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    assert_eq!(stage.foreign_frames() - before, 4000, "each of the four after each of the 1000 replies");
    let applied = rig.0.lock().unwrap().applied_v();
    // Within the EL4134's 16-bit step on the legs (0.3 mV × 4.8).
    assert!(applied.iter().zip(walk(999)).all(|(a, w)| (a - w).abs() < 0.01), "{applied:?}");
}

#[test]
fn each_terminal_runs_the_dc_mode_of_its_esi_and_the_coupler_none() {
    let (_stage, rig) = open(params(), |_| {});
    let mut r = rig.0.lock().unwrap();
    let read = |r: &mut Rig, pos: usize, at: usize, n: usize| {
        let mut b = [0u8; 4];
        assert!(r.segment.escs[pos].read(at, &mut b[..n], 0, false));
        u32::from_le_bytes(b)
    };
    assert_eq!(read(&mut r, at::COUPLER, 0x0980, 2), 0, "the EK1100: no SYNC");
    // AssignActivate, and SYNC1's time after SYNC0 (EtherLab's digests of
    // Beckhoff's ESI files, as the emulator's terminals note them).
    assert_eq!((read(&mut r, at::DAC, 0x0980, 2), read(&mut r, at::DAC, 0x09a4, 4)), (0x0700, 10_000), "EL4134");
    assert_eq!(read(&mut r, at::ENCODER, 0x0980, 2), 0x0320, "EL5101: SYNC0, latch unit 1 at the terminal");
    assert_eq!((read(&mut r, at::ADC, 0x0980, 2), read(&mut r, at::ADC, 0x09a4, 4)), (0x0700, 5_000), "EL3102");
    // The firmware took it: 0x1C32:01 says DC SYNC1 (3) or SYNC0 (2).
    let mode = |r: &Rig, pos: usize| r.terminal(pos).dictionary().number(0x1c32, 1);
    assert_eq!((mode(&r, at::DAC), mode(&r, at::ENCODER), mode(&r, at::ADC)), (Some(3), Some(2), Some(3)));
}

#[test]
fn a_terminal_whose_esi_gives_another_dc_mode_refuses_safe_op_and_is_named() {
    // An ESI file given at test time (the fixture: an EL4134 of the
    // emulated revision whose op mode is SYNC0 alone) replaces the
    // emulator's description; the master's SYNC0 + SYNC1 is refused at
    // PRE-OP -> SAFE-OP with 0x0030.
    let esi = std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../sim-hal/ecat-emu/tests/fixtures/el4134-sync0-only.xml"
    ));
    let (opened, _) = opened_with(&EthercatConfig::default(), params(), |r| {
        let notes = r.load_esi(&[esi]).unwrap();
        assert!(notes[1].starts_with("terminal 1 (EL4134, revision 0x03f90000): SyncManagers"), "{notes:?}");
        assert!(notes[2].contains("the emulator's own description"), "{notes:?}");
    });
    let e = opened.unwrap_err();
    assert!(e.contains("subdevice 1 (EL4134) refused it") && e.contains("0x0030"), "{e}");
}

#[test]
fn two_lost_frames_ride_through_with_the_inputs_held_and_a_third_in_a_row_faults() {
    let (mut stage, rig) = open(params(), |_| {});
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    rig.0.lock().unwrap().faults.drop_next = 2;
    // The two frames lost: no error, the inputs held and said to be.
    stage.begin_cycle().unwrap();
    let counts = stage.counts().unwrap();
    stage.write_volts(&walk(100)).unwrap();
    stage.end_cycle().unwrap();
    for k in 101..103 {
        stage.begin_cycle().unwrap();
        assert!(!stage.inputs_fresh(), "cycle {k}: the inputs of the last frame that came back");
        assert_eq!(stage.counts().unwrap(), counts);
        stage.write_volts(&walk(k)).unwrap();
        stage.end_cycle().unwrap();
    }
    stage.begin_cycle().unwrap();
    assert!(stage.inputs_fresh(), "the frame after them came back");
    // The terminals flag the missed SYNC0s with their sync error bit for a
    // cycle, as Beckhoff's do (here in the inputs the next frame reads);
    // the values stay good.
    let sync_error = rig.0.lock().unwrap().terminal(at::ENCODER).input(0x6010, 0x0e);
    assert_eq!(sync_error, Some(1), "the encoder's sync error bit after the lost frames");
    stage.end_cycle().unwrap();
    stage.begin_cycle().unwrap();
    assert!(stage.counts().is_ok() && stage.displacement_nm().is_ok(), "the values with the sync error bit");
    stage.end_cycle().unwrap();
    // Three in a row: the third is a fault naming the limit.
    rig.0.lock().unwrap().faults.drop_next = 3;
    let e = (0..3).find_map(|k| cycle(&mut stage, walk(200 + k)).err()).unwrap();
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(
        e.to_string().contains("frame lost, more in a row than ethercat.max_missed_frames (got 3, expected 2)"),
        "{e}"
    );
}

#[test]
fn recover_brings_a_terminal_back_from_safe_op_with_an_error_and_only_then_says_ready() {
    let (mut stage, rig) = open(params(), |_| {});
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    rig.0.lock().unwrap().segment.escs[at::DAC].leave_op(esc::code::SYNC_ERROR);
    let e = cycle(&mut stage, walk(100)).unwrap_err();
    assert!(e.to_string().contains("left OP with AL status code 0x001a"), "{e}");
    // Held cycles (0 V) with recover asked after each, as the loop does in
    // Fault after a clear-fault request: the terminal is acknowledged and
    // asked for OP, and granted it after 200 ms of frames in step.
    let start = std::time::Instant::now();
    let mut asked = 0;
    loop {
        let _ = stage.begin_cycle();
        stage.write_volts(&[0.0; 4]).unwrap();
        let _ = stage.end_cycle();
        if stage.recover().unwrap() {
            break;
        }
        asked += 1;
        assert!(start.elapsed().as_secs() < 3, "not back in OP after 3 s");
        std::thread::sleep(std::time::Duration::from_micros(250));
    }
    // The firmware counts the 200 ms in whole SYNC0 periods from the
    // request (the SSC in 1 ms ticks): the first may have begun before it.
    let waited = start.elapsed();
    let at_least = std::time::Duration::from_micros(200_000 - 250);
    assert!(asked > 0 && waited >= at_least, "ready only after the terminal's 200 ms: {waited:?}");
    assert_eq!(rig.0.lock().unwrap().segment.escs[at::DAC].al_state(), esc::state::OP);
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    assert!(driven(&rig.0.lock().unwrap()), "the legs are driven again");
}

#[test]
fn a_terminal_whose_clock_cannot_follow_the_reference_is_refused_before_sync0_naming_it() {
    // The rig's quartzes drift by tens of ppm, which a system-time write
    // each millisecond holds well within 1 µs; one running 5000 ppm fast
    // drifts 5 µs between two writes.
    let (stage, _) = opened_with(&EthercatConfig::default(), params(), |r| {
        r.segment.escs[at::ENCODER].drift_ppm = 5000;
    });
    let e = stage.unwrap_err();
    assert!(e.contains("DC: subdevice 2 (EL5101) is") && e.contains("beyond ethercat.dc_settle_ns = 1000"), "{e}");
}
