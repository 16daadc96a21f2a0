//! The mailbox protocol a terminal's firmware speaks on SyncManagers 0
//! (master → terminal) and 1 (terminal → master): the mailbox header
//! (ETG.1000.4 §5.6: length, address, channel/priority, type and counter),
//! and CoE's SDO service (ETG.1000.6 §5.6.2: initiate upload, expedited or
//! normal, initiate download expedited, abort). Segmented transfers and
//! complete access are answered with an abort, as a terminal without them
//! does; the SII says so (no complete-access bit in its CoE details).

use crate::coe::{Dictionary, abort};

const HEADER: usize = 6;
/// Mailbox type of CoE, and of a mailbox error reply.
const TYPE_COE: u8 = 0x03;
const TYPE_ERROR: u8 = 0x00;
/// CoE services (the CoE header's top nibble).
const SDO_REQUEST: u16 = 2;
const SDO_RESPONSE: u16 = 3;
/// Command specifiers (bits 5–7 of the SDO's first byte).
const CCS_DOWNLOAD: u8 = 1;
const CCS_UPLOAD: u8 = 2;
const SCS_UPLOAD: u8 = 2;
const SCS_DOWNLOAD: u8 = 3;
const ABORT: u8 = 4;

/// One request, as written into the master → terminal mailbox, served
/// against `dict` in AL state PRE-OP (`pre_op`) or later: the reply for
/// the terminal → master mailbox, at most `reply_room` bytes.
pub fn serve(dict: &mut Dictionary, request: &[u8], pre_op: bool, reply_room: usize) -> Vec<u8> {
    if request.len() < HEADER + 2 {
        return error_reply(0x0003); // invalid header
    }
    let counter = (request[5] >> 4) & 0x07;
    if request[5] & 0x0f != TYPE_COE {
        return error_reply(0x0002); // unsupported protocol
    }
    let length = usize::from(u16::from_le_bytes([request[0], request[1]]));
    let body = &request[HEADER..(HEADER + length).min(request.len())];
    let service = u16::from_le_bytes([body[0], body[1]]) >> 12;
    if service != SDO_REQUEST || body.len() < 10 {
        return coe_abort(counter, 0, 0, abort::COMMAND_UNKNOWN);
    }
    let (command, index, sub) = (body[2], u16::from_le_bytes([body[3], body[4]]), body[5]);
    let data = &body[6..];
    if command & 0x10 != 0 {
        return coe_abort(counter, index, sub, abort::UNSUPPORTED_ACCESS);
    }
    match command >> 5 {
        CCS_UPLOAD => match dict.upload(index, sub) {
            Ok(value) if value.len() <= 4 => {
                let size_code = (4 - value.len() as u8) << 2;
                let mut payload = [0u8; 4];
                payload[..value.len()].copy_from_slice(value);
                sdo_reply(counter, SCS_UPLOAD << 5 | size_code | 0x03, index, sub, &payload)
            }
            Ok(value) if value.len() + HEADER + 10 <= reply_room => {
                let mut payload = (value.len() as u32).to_le_bytes().to_vec();
                payload.extend_from_slice(value);
                sdo_reply(counter, SCS_UPLOAD << 5 | 0x01, index, sub, &payload)
            }
            Ok(_) => coe_abort(counter, index, sub, abort::UNSUPPORTED_ACCESS),
            Err(code) => coe_abort(counter, index, sub, code),
        },
        CCS_DOWNLOAD if command & 0x03 == 0x03 => {
            let n = 4 - usize::from((command >> 2) & 0x03);
            match dict.download(index, sub, &data[..n.min(data.len())], pre_op) {
                Ok(()) => sdo_reply(counter, SCS_DOWNLOAD << 5, index, sub, &[0; 4]),
                Err(code) => coe_abort(counter, index, sub, code),
            }
        }
        _ => coe_abort(counter, index, sub, abort::COMMAND_UNKNOWN),
    }
}

fn with_header(kind: u8, counter: u8, body: &[u8]) -> Vec<u8> {
    let mut out = (body.len() as u16).to_le_bytes().to_vec();
    out.extend_from_slice(&[0, 0, 0, kind | counter << 4]);
    out.extend_from_slice(body);
    out
}

fn sdo_reply(counter: u8, command: u8, index: u16, sub: u8, payload: &[u8]) -> Vec<u8> {
    let mut body = (SDO_RESPONSE << 12).to_le_bytes().to_vec();
    body.push(command);
    body.extend_from_slice(&index.to_le_bytes());
    body.push(sub);
    body.extend_from_slice(payload);
    with_header(TYPE_COE, counter, &body)
}

fn coe_abort(counter: u8, index: u16, sub: u8, code: u32) -> Vec<u8> {
    let mut body = (SDO_REQUEST << 12).to_le_bytes().to_vec();
    body.push(ABORT << 5);
    body.extend_from_slice(&index.to_le_bytes());
    body.push(sub);
    body.extend_from_slice(&code.to_le_bytes());
    with_header(TYPE_COE, counter, &body)
}

/// ETG.1000.4's mailbox error reply: type 0, service 1, the detail code.
fn error_reply(detail: u16) -> Vec<u8> {
    let mut body = 1u16.to_le_bytes().to_vec();
    body.extend_from_slice(&detail.to_le_bytes());
    with_header(TYPE_ERROR, 0, &body)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coe::Access;

    fn request(command: u8, index: u16, sub: u8, data: [u8; 4]) -> Vec<u8> {
        let mut body = (SDO_REQUEST << 12).to_le_bytes().to_vec();
        body.push(command);
        body.extend_from_slice(&index.to_le_bytes());
        body.push(sub);
        body.extend_from_slice(&data);
        with_header(TYPE_COE, 5, &body)
    }

    #[test]
    fn uploads_are_expedited_up_to_4_bytes_and_normal_beyond_and_aborts_carry_the_code() {
        let mut d = Dictionary::default();
        d.set(0x1018, 1, &2u32.to_le_bytes(), Access::ReadOnly);
        d.set(0x1008, 0, b"EL3102", Access::ReadOnly);
        d.set(0x8000, 6, &[0], Access::ReadWrite);
        let r = serve(&mut d, &request(0x40, 0x1018, 1, [0; 4]), true, 128);
        assert_eq!((r[5], r[8], &r[12..16]), (0x53, 0x43, &[2, 0, 0, 0][..]), "expedited, 4 bytes, counter 5");
        let r = serve(&mut d, &request(0x40, 0x1008, 0, [0; 4]), true, 128);
        assert_eq!(
            (u16::from_le_bytes([r[0], r[1]]), r[8], &r[12..16], &r[16..]),
            (16, 0x41, &[6, 0, 0, 0][..], &b"EL3102"[..])
        );
        let r = serve(&mut d, &request(0x40, 0x1009, 0, [0; 4]), true, 128);
        assert_eq!((r[8], u32::from_le_bytes([r[12], r[13], r[14], r[15]])), (0x80, abort::NO_OBJECT));
        let code = |r: Vec<u8>| u32::from_le_bytes([r[12], r[13], r[14], r[15]]);
        assert_eq!(code(serve(&mut d, &request(0x2f, 0x1018, 1, [1, 0, 0, 0]), true, 128)), abort::READ_ONLY);
        assert_eq!(code(serve(&mut d, &request(0x2b, 0x8000, 6, [1, 0, 0, 0]), true, 128)), abort::LENGTH_MISMATCH);
        let r = serve(&mut d, &request(0x2f, 0x8000, 6, [1, 0, 0, 0]), true, 128);
        assert_eq!((r[8], d.number(0x8000, 6)), (0x60, Some(1)), "an expedited 1-byte download");
    }
}
