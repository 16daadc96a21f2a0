//! The cycle records as a NumPy `.npy` file (format 1.0): one structured
//! row per cycle, little-endian, packed, so `numpy.load` (and pandas over
//! it) reads a dump without our code. [`COLUMNS`] is the one description
//! of the row; `encode` and `decode` walk it in the same order.

use hal::{DAC_CHANNELS, MAX_SENSOR_CHANNELS};

use crate::rt::{CycleRecord, IO_CALLS, IoRecord};

/// (name, NumPy type, elements) of each column, in row order.
pub const COLUMNS: &[(&str, &str, usize)] = &[
    ("k", "<u8", 1),
    ("wake_ns", "<i8", 1),
    ("deadline_ns", "<i8", 1),
    ("exec_ns", "<i8", 1),
    ("late_periods", "<u4", 1),
    ("state", "u1", 1),
    ("fault", "u1", 1),
    ("flags", "u1", 1),
    ("changes", "u1", 1),
    ("counts", "<i8", 1),
    ("counts_status", "u1", 1),
    ("sensor_nm", "<f8", MAX_SENSOR_CHANNELS),
    ("sensor_status", "u1", MAX_SENSOR_CHANNELS),
    ("calls", "u1", IO_CALLS),
    ("n_calls", "u1", 1),
    ("volts", "<f8", DAC_CHANNELS),
    ("writes_hash", "<u8", 1),
];

/// Bytes of one row.
pub fn row_bytes() -> usize {
    COLUMNS.iter().map(|(_, t, n)| n * type_bytes(t)).sum()
}

fn type_bytes(t: &str) -> usize {
    t[t.len() - 1..].parse().unwrap_or(1)
}

/// The `descr` of the structured dtype, in NumPy's own notation.
fn descr() -> String {
    let fields: Vec<String> = COLUMNS
        .iter()
        .map(|(name, t, n)| if *n == 1 { format!("('{name}', '{t}')") } else { format!("('{name}', '{t}', ({n},))") })
        .collect();
    format!("[{}]", fields.join(", "))
}

const MAGIC: &[u8] = b"\x93NUMPY\x01\x00";

/// The file's header for `rows` rows.
fn header(rows: usize) -> Vec<u8> {
    padded(format!("{{'descr': {}, 'fortran_order': False, 'shape': ({rows},), }}", descr()))
}

/// The whole file.
pub fn encode(records: impl ExactSizeIterator<Item = CycleRecord>) -> Vec<u8> {
    let mut out = header(records.len());
    out.reserve(records.len() * row_bytes());
    for r in records {
        let io = &r.io;
        out.extend(r.k.to_le_bytes());
        out.extend(r.wake_ns.to_le_bytes());
        out.extend(r.deadline_ns.to_le_bytes());
        out.extend(r.exec_ns.to_le_bytes());
        out.extend(r.late_periods.to_le_bytes());
        out.extend([r.state, r.fault, r.flags, r.changes]);
        out.extend(io.counts.to_le_bytes());
        out.push(io.counts_status);
        io.sensor_nm.iter().for_each(|v| out.extend(v.to_bits().to_le_bytes()));
        out.extend(io.sensor_status);
        out.extend(io.calls);
        out.push(io.n_calls);
        io.volts.iter().for_each(|v| out.extend(v.to_bits().to_le_bytes()));
        out.extend(io.writes_hash.to_le_bytes());
    }
    out
}

/// Reads a file [`encode`] wrote: the same columns, or an error naming what differs.
pub fn decode(bytes: &[u8]) -> Result<Vec<CycleRecord>, String> {
    let rest = bytes.strip_prefix(MAGIC).ok_or("not a NumPy 1.0 file")?;
    let (len, rest) = rest.split_at_checked(2).ok_or("truncated header")?;
    let len = usize::from(u16::from_le_bytes([len[0], len[1]]));
    let (dict, body) = rest.split_at_checked(len).ok_or("truncated header")?;
    let dict = std::str::from_utf8(dict).map_err(|_| "header is not text")?;
    if !dict.contains(&descr()) {
        return Err("the columns differ from this piezod's (another format version?)".into());
    }
    if body.len() % row_bytes() != 0 {
        return Err(format!("{} bytes of rows are no whole number of {}-byte rows", body.len(), row_bytes()));
    }
    body.chunks_exact(row_bytes()).map(|row| Reader(row).record()).collect()
}

/// A row read front to back.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, tail) = self.0.split_at(N);
        self.0 = tail;
        head.try_into().unwrap_or([0; N])
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }

    fn record(&mut self) -> Result<CycleRecord, String> {
        let (k, wake_ns, deadline_ns, exec_ns) = (self.u64(), self.i64(), self.i64(), self.i64());
        let late_periods = u32::from_le_bytes(self.take());
        let [state, fault, flags, changes] = self.take();
        let mut io = IoRecord { counts: self.i64(), counts_status: self.u8(), ..IoRecord::default() };
        io.sensor_nm = std::array::from_fn(|_| self.f64());
        io.sensor_status = self.take();
        io.calls = self.take();
        io.n_calls = self.u8();
        if usize::from(io.n_calls) > io.calls.len() {
            return Err(format!("cycle {k}: n_calls = {}, more than the {} a row holds", io.n_calls, io.calls.len()));
        }
        io.volts = std::array::from_fn(|_| self.f64());
        io.writes_hash = self.u64();
        Ok(CycleRecord { k, wake_ns, deadline_ns, exec_ns, late_periods, state, fault, flags, changes, io })
    }
}

/// A one-dimensional float64 array (a change's buffer).
pub fn encode_f64(values: &[f64]) -> Vec<u8> {
    let dict = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({},), }}", values.len());
    let mut out = padded(dict);
    values.iter().for_each(|v| out.extend(v.to_bits().to_le_bytes()));
    out
}

/// Reads [`encode_f64`]'s file.
pub fn decode_f64(bytes: &[u8]) -> Result<Vec<f64>, String> {
    let rest = bytes.strip_prefix(MAGIC).ok_or("not a NumPy 1.0 file")?;
    let len = usize::from(u16::from_le_bytes([rest.first().copied().unwrap_or(0), rest.get(1).copied().unwrap_or(0)]));
    let body = rest.get(2 + len..).ok_or("truncated header")?;
    if body.len() % 8 != 0 {
        return Err("float64 data of a length no multiple of 8".into());
    }
    Ok(body.chunks_exact(8).map(|c| f64::from_bits(u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))).collect())
}

/// Magic, version, length and the header dictionary, padded to a multiple of 64 bytes.
fn padded(mut dict: String) -> Vec<u8> {
    let unpadded = MAGIC.len() + 2 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = MAGIC.to_vec();
    out.extend(u16::try_from(dict.len()).unwrap_or(u16::MAX).to_le_bytes());
    out.extend(dict.as_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_bit_for_bit_nan_included() {
        let mut r = CycleRecord { k: 7, wake_ns: -3, late_periods: 2, state: 3, fault: 5, ..CycleRecord::default() };
        r.io.sensor_nm = [f64::from_bits(0x7ff8_0000_dead_beef), -0.0, 1e-310];
        r.io.calls[8] = 0x31;
        r.io.volts = [1.0, 2.0, 3.0, f64::NEG_INFINITY];
        r.io.writes_hash = u64::MAX;
        let file = encode([r, CycleRecord::default()].into_iter());
        assert_eq!(file.len() % 64, (2 * row_bytes()) % 64, "the header pads to 64 bytes");
        let back = decode(&file).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].io.sensor_nm[0].to_bits(), 0x7ff8_0000_dead_beef);
        assert_eq!(back[0].io.sensor_nm[1].to_bits(), (-0.0f64).to_bits());
        assert_eq!((back[0].k, back[0].io.calls[8], back[0].io.writes_hash), (7, 0x31, u64::MAX));
        assert_eq!(row_bytes(), 129);
        assert!(decode(&file[..file.len() - 1]).is_err(), "a cut row is refused");
        assert_eq!(decode_f64(&encode_f64(&[0.5, -2.0])).unwrap(), vec![0.5, -2.0]);
    }
}
