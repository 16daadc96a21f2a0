//! The bring-up's CoE against the emulator's terminals: the start-up list
//! written and read back, the mappings read into the cycle's layout, and
//! what a terminal that does not fit is told — protocol and logic, not
//! hardware timing.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::{cycle, driven, ethercrab_now, open, opened_with, params, walk};
use ecat_emu::coe::{Access, TX_ASSIGN};
use ecat_emu::{RigParams, rig as at, terminals};
use hal::{CapacitiveSensor, Encoder};
use hal_ethercat::EthercatConfig;

#[test]
fn an_el5101_with_only_the_legacy_maps_is_refused_naming_it_and_the_object() {
    let (stage, _) = opened_with(&EthercatConfig::default(), params(), |r| {
        r.install(at::ENCODER, terminals::el5101_legacy());
    });
    let e = stage.unwrap_err();
    assert!(e.contains("subdevice 2 (encoder, EL5101), revision 0x03fd0000: its start-up list"), "{e}");
    assert!(e.contains("writing 0x1c12:01 = 0x1602 over CoE was refused"), "{e}");
}

#[test]
fn settings_another_master_left_are_put_back_and_the_watchdog_then_drops_every_leg() {
    // Beckhoff terminals keep CoE settings across power cycles: this rig's
    // last master left the EL4134's channel 1 at "hold the last value" and
    // channel 2's default output at 1000 counts, the EL3102 at magnitude +
    // sign presentation with its filter on, the EL5101 resetting on C.
    let (mut stage, rig) = open(params(), |r| {
        r.replace_terminal(at::DAC, |t| {
            t.dictionary.set(0x8000, 0x05, &[2], Access::ReadWrite);
            t.dictionary.set(0x8010, 0x13, &1000u16.to_le_bytes(), Access::ReadWrite);
        });
        r.replace_terminal(at::ADC, |t| {
            t.dictionary.set(0x8000, 0x02, &[2], Access::ReadWrite);
            t.dictionary.set(0x8000, 0x06, &[1], Access::ReadWrite);
        });
        r.replace_terminal(at::ENCODER, |t| t.dictionary.set(0x8010, 0x01, &[1], Access::ReadWrite));
    });
    {
        let r = rig.0.lock().unwrap();
        let read = |pos: usize, index: u16, sub: u8| r.terminal(pos).dictionary().number(index, sub);
        assert_eq!(read(at::DAC, 0x8000, 0x05), Some(0), "watchdog reaction: default output");
        assert_eq!(read(at::DAC, 0x8010, 0x13), Some(0), "default output 0 V");
        assert_eq!(read(at::ADC, 0x8000, 0x02), Some(0), "signed");
        assert_eq!(read(at::ADC, 0x8000, 0x06), Some(0), "filter off");
        assert_eq!(read(at::ENCODER, 0x8010, 0x01), Some(0), "no reset on C");
    }
    for k in 0..100 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    let mut r = rig.0.lock().unwrap();
    assert!(driven(&r));
    // What the start-up list prevents: "hold the last value" keeps a leg
    // live when the watchdog drops the terminal out of OP.
    r.segment.escs[at::DAC].dictionary_mut().set(0x8020, 0x05, &[2], Access::ReadWrite);
    r.idle(ethercrab_now() + 101_000_000);
    let legs = r.applied_v();
    assert_eq!((legs[0], legs[1], legs[3]), (0.0, 0.0, 0.0), "{legs:?}");
    assert!(legs[2] > 1.0, "channel 3, left at hold, still drives its leg: {legs:?}");
}

#[test]
fn a_setting_that_does_not_take_is_refused_naming_the_object_and_both_values() {
    // A terminal whose watchdog reaction cannot be changed (read-only at
    // "hold the last value").
    let (stage, _) = opened_with(&EthercatConfig::default(), params(), |r| {
        r.replace_terminal(at::DAC, |t| t.dictionary.set(0x8000, 0x05, &[2], Access::ReadOnly));
    });
    let e = stage.unwrap_err();
    assert!(e.contains("subdevice 1 (DAC, EL4134)") && e.contains("writing 0x8000:05 = 0x0"), "{e}");
    assert!(e.contains("watchdog reaction: the default output") && e.contains("it reads 0x2"), "{e}");
}

#[test]
fn a_32_bit_counter_assigns_the_32_bit_maps_and_counts_past_16_bits_without_a_wrap() {
    let mut cfg = EthercatConfig::default();
    cfg.encoder.counter_bits = 32;
    let (stage, rig) = opened_with(&cfg, RigParams { encoder_preset_counts: 65_530, ..params() }, |_| {});
    let mut stage = stage.unwrap();
    hal::CycleIo::start(&mut stage).unwrap();
    let assigned = rig.0.lock().unwrap().terminal(at::ENCODER).dictionary().assigned(TX_ASSIGN);
    assert_eq!(assigned, [0x1a04]);
    let sim_counts = |rig: &common::Shared| rig.0.lock().unwrap().sim().clone().counts().unwrap();
    let raw = |rig: &common::Shared| rig.0.lock().unwrap().terminal(at::ENCODER).input(0x6010, 0x11).unwrap();
    let (c0, s0) = (stage.counts().unwrap(), sim_counts(&rig));
    for k in 0..40_000 {
        cycle(&mut stage, walk(k)).unwrap();
    }
    hal::CycleIo::begin_cycle(&mut stage).unwrap();
    let (c, s) = (stage.counts().unwrap() - c0, sim_counts(&rig) - s0);
    assert!((c - s).abs() <= 20, "stage {c} counts, simulator {s}");
    assert!(raw(&rig) > 65_535, "the counter went past 16 bits without wrapping: {}", raw(&rig));
}

#[test]
fn a_sensor_over_range_is_an_error_naming_the_status_bit() {
    // The sensor's 0 V lies 20 µm below the stage: 20 V, beyond ±10 V.
    let (mut stage, _) = open(RigParams { sensor_offset_nm: -20_000.0, ..params() }, |_| {});
    cycle(&mut stage, walk(0)).unwrap();
    hal::CycleIo::begin_cycle(&mut stage).unwrap();
    let e = stage.displacement_nm().unwrap_err();
    assert!(e.to_string().contains("subdevice 3 (sensor, EL3102): input over range (status bit)"), "{e}");
}

#[test]
fn an_el4134_with_firmware_01_is_refused_at_a_period_below_400_us_naming_the_version() {
    let (stage, _) = opened_with(&EthercatConfig::default(), params(), |r| {
        r.replace_terminal(at::DAC, |t| t.dictionary.set(0x100a, 0, b"01", Access::ReadOnly));
    });
    let e = stage.unwrap_err();
    assert!(e.contains("subdevice 1 (DAC, EL4134): firmware 01 (0x100A) cannot run DC below 400 µs"), "{e}");
    assert!(e.contains("period is 250 µs"), "{e}");
}
