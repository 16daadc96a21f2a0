//! The emulator's datagram rules, frame by frame: addressing by position,
//! station address and broadcast, working counters, the AL state machine,
//! SII reads and the U/L bit of the returning frame. (Also makes `cargo
//! test --workspace` build the `ecat-emu` binary the veth test runs.)

use ecat_emu::esc::{Esc, code, state};
use ecat_emu::{Segment, terminals};

/// An EtherCAT frame with one datagram.
fn frame(cmd: u8, adp: u16, ado: u16, data: &[u8]) -> Vec<u8> {
    let mut f = vec![0xff; 6];
    f.extend_from_slice(&[0x10; 6]);
    f.extend_from_slice(&0x88a4u16.to_be_bytes());
    let len = 10 + data.len() + 2;
    f.extend_from_slice(&((len as u16) | 0x1000).to_le_bytes());
    f.extend_from_slice(&[cmd, 0]);
    f.extend_from_slice(&adp.to_le_bytes());
    f.extend_from_slice(&ado.to_le_bytes());
    f.extend_from_slice(&(data.len() as u16).to_le_bytes());
    f.extend_from_slice(&[0, 0]);
    f.extend_from_slice(data);
    f.extend_from_slice(&[0, 0]);
    f
}

fn wkc(f: &[u8]) -> u16 {
    u16::from_le_bytes([f[f.len() - 2], f[f.len() - 1]])
}

fn data(f: &[u8], len: usize) -> &[u8] {
    &f[26..26 + len]
}

fn line() -> Segment {
    Segment::new(vec![
        Esc::new(terminals::ek1100(), 0),
        Esc::new(terminals::el4134(), 0),
        Esc::new(terminals::el5101(), 0),
    ])
}

#[test]
fn broadcast_read_counts_every_terminal_and_the_reply_is_marked() {
    let mut s = line();
    let mut f = frame(7, 0, 0x0000, &[0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(wkc(&f), 3);
    assert_eq!(f[6] & 0x02, 0x02, "the first terminal sets the U/L bit");
}

#[test]
fn position_addressing_reaches_one_terminal_and_sets_its_station_address() {
    let mut s = line();
    // APWR to position 1 (ADP = −1 as the master sends it: 0xffff).
    let mut f = frame(2, 0xffff, 0x0010, &0x1001u16.to_le_bytes());
    s.pass(&mut f, 0).unwrap();
    assert_eq!(wkc(&f), 1);
    assert_eq!(s.escs[1].station_address(), 0x1001);
    assert_eq!(s.escs[0].station_address(), 0);
    // FPRD by that address reads it back; another address reads nothing.
    let mut f = frame(4, 0x1001, 0x0010, &[0, 0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!((wkc(&f), data(&f, 2)), (1, &[0x01, 0x10][..]));
    let mut f = frame(4, 0x2000, 0x0010, &[0, 0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(wkc(&f), 0);
}

#[test]
fn the_al_state_machine_refuses_a_jump_and_reads_the_sii() {
    let mut s = line();
    let mut f = frame(2, 0xffff, 0x0010, &0x1001u16.to_le_bytes());
    s.pass(&mut f, 0).unwrap();
    // INIT → OP is not a transition: error flag and code 0x0011.
    let mut f = frame(5, 0x1001, 0x0120, &[state::OP, 0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(s.escs[1].al_state(), state::INIT);
    assert_eq!(s.escs[1].al_status_code(), code::INVALID_STATE_CHANGE);
    // Acknowledged and PRE-OP requested: accepted.
    let mut f = frame(5, 0x1001, 0x0120, &[state::PRE_OP | 0x10, 0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(s.escs[1].al_state(), state::PRE_OP);
    // PRE-OP → SAFE-OP without the output SyncManager configured: refused.
    let mut f = frame(5, 0x1001, 0x0120, &[state::SAFE_OP, 0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(s.escs[1].al_status_code(), code::INVALID_OUTPUT_CONFIG);
    // SII word 0x0a (product code) through the EEPROM interface.
    let mut f = frame(5, 0x1001, 0x0502, &[0x00, 0x01, 0x0a, 0x00, 0, 0]);
    s.pass(&mut f, 0).unwrap();
    let mut f = frame(4, 0x1001, 0x0508, &[0; 4]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(u32::from_le_bytes(data(&f, 4).try_into().unwrap()), terminals::EL4134);
}

/// The EL4134 of `line()` at station 0x1001 in PRE-OP, its output
/// SyncManager (SM2) configured as its SII says (control 0x64: watchdog
/// trigger), 8 bytes as its default PDO assignment gives.
fn el4134_in_pre_op() -> Segment {
    let mut s = line();
    // APWR of its station address, then FPWRs to it.
    let mut f = frame(2, 0xffff, 0x0010, &0x1001u16.to_le_bytes());
    assert!(s.pass(&mut f, 0).is_ok());
    write(&mut s, 0x0120, &[state::PRE_OP, 0]);
    write(&mut s, 0x0810, &[0x00, 0x11, 0x08, 0x00, 0x64, 0x00, 0x01, 0x00]);
    s
}

fn write(s: &mut Segment, ado: u16, data: &[u8]) {
    let mut f = frame(5, 0x1001, ado, data);
    assert!(s.pass(&mut f, 0).is_ok());
    assert_eq!(wkc(&f), 1);
}

#[test]
fn the_firmware_refuses_safe_op_when_the_watchdog_time_and_its_trigger_bit_disagree() {
    // Time 0 with the trigger bit (what zeroing 0x0420 before SAFE-OP did):
    // refused with 0x001F, the terminal stays in PRE-OP.
    let mut s = el4134_in_pre_op();
    write(&mut s, 0x0420, &0u16.to_le_bytes());
    write(&mut s, 0x0120, &[state::SAFE_OP, 0]);
    assert_eq!((s.escs[1].al_state(), s.escs[1].al_status_code()), (state::PRE_OP, code::INVALID_WATCHDOG_CONFIG));
    // A time with the trigger bit: SAFE-OP, the watchdog latched active.
    let mut s = el4134_in_pre_op();
    write(&mut s, 0x0420, &1000u16.to_le_bytes());
    write(&mut s, 0x0120, &[state::SAFE_OP, 0]);
    assert_eq!(s.escs[1].al_state(), state::SAFE_OP);
    assert!(s.escs[1].firmware.latched().watchdog_active);
}

#[test]
fn a_syncmanager_takes_new_settings_only_while_disabled() {
    let mut s = el4134_in_pre_op();
    // Enabled: the control byte keeps 0x64.
    write(&mut s, 0x0814, &[0x24]);
    let mut f = frame(4, 0x1001, 0x0814, &[0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(data(&f, 1), &[0x64]);
    // Disabled, written, enabled again: it takes it.
    write(&mut s, 0x0816, &[0]);
    write(&mut s, 0x0814, &[0x24]);
    write(&mut s, 0x0816, &[1]);
    let mut f = frame(4, 0x1001, 0x0814, &[0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(data(&f, 1), &[0x24]);
}

#[test]
fn a_coe_upload_goes_through_the_mailbox_syncmanagers_and_reading_the_reply_empties_it() {
    let mut s = line();
    let mut f = frame(2, 0xffff, 0x0010, &0x1001u16.to_le_bytes());
    assert!(s.pass(&mut f, 0).is_ok());
    // SM0 (out) and SM1 (in) as the SII says, then PRE-OP.
    write(&mut s, 0x0800, &[0x00, 0x10, 0x80, 0x00, 0x26, 0x00, 0x01, 0x00]);
    write(&mut s, 0x0808, &[0x80, 0x10, 0x80, 0x00, 0x22, 0x00, 0x01, 0x00]);
    write(&mut s, 0x0120, &[state::PRE_OP, 0]);
    // Upload 0x1C12:01 (ETG.1000.6: mailbox header, CoE header service 2,
    // command 0x40, index, sub-index), padded to the mailbox's 128 bytes.
    let mut request = vec![0x0a, 0, 0, 0, 0, 0x13, 0x00, 0x20, 0x40, 0x12, 0x1c, 0x01, 0, 0, 0, 0];
    request.resize(128, 0);
    write(&mut s, 0x1000, &request);
    let mut f = frame(4, 0x1001, 0x080d, &[0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(data(&f, 1)[0] & 0x08, 0x08, "SM1 full: a reply waits");
    let mut f = frame(4, 0x1001, 0x1080, &[0; 128]);
    s.pass(&mut f, 0).unwrap();
    let reply = data(&f, 16).to_vec();
    assert_eq!(reply[7] >> 4, 3, "an SDO response");
    assert_eq!((reply[8], &reply[9..12], &reply[12..14]), (0x4b, &[0x12, 0x1c, 0x01][..], &[0x00, 0x16][..]));
    let mut f = frame(4, 0x1001, 0x080d, &[0]);
    s.pass(&mut f, 0).unwrap();
    assert_eq!(data(&f, 1)[0] & 0x08, 0, "read out: empty again");
}
