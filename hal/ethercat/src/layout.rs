//! Where each cycle finds its values: the entries piezod needs
//! (`terminals.rs`), found in the mappings read over CoE at bring-up
//! (`objects.rs`), as byte + bit positions in each terminal's process
//! data. Resolved once, off the RT path; a missing entry refuses the
//! bring-up, naming the terminal, the entry and what the terminal maps.

use crate::objects::{Object, Pdo, Placed, find, listing, place};
use crate::terminals::{self, COUNTER, ENCODER_INVALID, ENCODER_TOGGLE};

/// A value's place in a terminal's inputs or outputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Field {
    pub(crate) byte: usize,
    shift: u8,
    pub(crate) bits: u8,
}

impl Field {
    fn of(p: Placed) -> Field {
        Field { byte: p.bit / 8, shift: (p.bit % 8) as u8, bits: p.bits }
    }

    /// Its value in `image` (0 where the image is short).
    pub(crate) fn read(&self, image: &[u8]) -> u64 {
        let n = (usize::from(self.shift) + usize::from(self.bits)).div_ceil(8).min(8);
        let mut b = [0u8; 8];
        if let Some(src) = image.get(self.byte..self.byte + n) {
            b[..n].copy_from_slice(src);
        }
        let mask = if self.bits >= 64 { u64::MAX } else { (1u64 << self.bits) - 1 };
        (u64::from_le_bytes(b) >> self.shift) & mask
    }
}

/// The fields of the rig's three terminals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Layout {
    /// The EL4134's four INT16 outputs, byte-aligned.
    pub(crate) dac: [Field; 4],
    pub(crate) counter: Field,
    pub(crate) encoder_toggle: Field,
    pub(crate) encoder_invalid: [Option<(&'static str, Field)>; 1],
    pub(crate) value: Field,
    pub(crate) sensor_toggle: Field,
    pub(crate) sensor_invalid: [Option<(&'static str, Field)>; 4],
}

/// Who a message is about and what it maps.
struct Terminal<'a> {
    who: &'a str,
    pdos: &'a [Pdo],
    placed: Vec<Placed>,
}

impl Terminal<'_> {
    /// The entry `what` among `candidates`, `bits` wide.
    fn field(&self, what: &str, candidates: &[Object], bits: u8) -> Result<Field, String> {
        match find(&self.placed, candidates) {
            Some(p) if p.bits == bits => Ok(Field::of(p)),
            found => {
                let names: Vec<String> = candidates.iter().map(Object::to_string).collect();
                let width = found.map_or(String::new(), |p| format!(" (it is {} bit there)", p.bits));
                Err(format!(
                    "{}: its PDO mapping, read over CoE, has no {what} ({}) of {bits} bit{width}; it maps {}",
                    self.who,
                    names.join(" or "),
                    listing(self.pdos)
                ))
            }
        }
    }

    fn flag(&self, name: &'static str, candidates: &[Object]) -> Option<(&'static str, Field)> {
        find(&self.placed, candidates).filter(|p| p.bits == 1).map(|p| (name, Field::of(p)))
    }
}

impl Layout {
    /// The layout from the three terminals' mappings (`who` names them),
    /// for a counter of `counter_bits` and sensor channel `channel`.
    pub(crate) fn resolve(mappings: [(&str, &[Pdo]); 3], counter_bits: u32, channel: u16) -> Result<Layout, String> {
        let [dac, encoder, sensor] = mappings.map(|(who, pdos)| Terminal { who, pdos, placed: place(pdos) });
        let mut out = [Field::default(); 4];
        for (ch, f) in out.iter_mut().enumerate() {
            *f = dac.field(&format!("output of channel {}", ch + 1), &[terminals::dac_output(ch as u16)], 16)?;
            if f.shift != 0 {
                return Err(format!("{}: channel {}'s output is not byte-aligned", dac.who, ch + 1));
            }
        }
        let ai = terminals::ai_channel(channel);
        let mut sensor_invalid = [None; 4];
        for (slot, (name, o)) in sensor_invalid.iter_mut().zip(ai.invalid) {
            *slot = sensor.flag(name, &[o]);
        }
        Ok(Layout {
            dac: out,
            counter: encoder.field("counter", &COUNTER, counter_bits as u8)?,
            encoder_toggle: encoder.field("TxPDO toggle", &ENCODER_TOGGLE, 1)?,
            encoder_invalid: ENCODER_INVALID.map(|(name, c)| encoder.flag(name, &c)),
            value: sensor.field(&format!("value of channel {channel}"), &[ai.value], 16)?,
            sensor_toggle: sensor.field(&format!("TxPDO toggle of channel {channel}"), &[ai.toggle], 1)?,
            sensor_invalid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pdo(index: u16, entries: &[(u16, u8, u8)]) -> Pdo {
        Pdo { index, entries: entries.iter().map(|&(i, s, b)| (Object(i, s), b)).collect() }
    }

    #[test]
    fn a_field_reads_its_bits_across_bytes() {
        let f = Field { byte: 1, shift: 7, bits: 1 };
        assert_eq!(f.read(&[0, 0x80, 0]), 1);
        assert_eq!(Field { byte: 2, shift: 0, bits: 16 }.read(&[0, 0, 0x34, 0x12]), 0x1234);
        assert_eq!(Field { byte: 9, shift: 0, bits: 16 }.read(&[0; 4]), 0, "past the image: 0");
    }

    #[test]
    fn the_legacy_el5101_map_is_refused_naming_the_missing_counter_and_what_it_maps() {
        let dac: Vec<Pdo> = (0..4).map(|ch| pdo(0x1600 + ch, &[(0x7000 + 0x10 * ch, 1, 16)])).collect();
        let legacy = [pdo(0x1a00, &[(0x6000, 1, 8), (0x6000, 2, 16), (0x6000, 3, 16)])];
        let sensor = [pdo(0x1a00, &[(0x6000, 0x11, 16)])];
        let e = Layout::resolve([("dac", &dac), ("encoder", &legacy), ("sensor", &sensor)], 16, 1).unwrap_err();
        assert!(e.contains("encoder: ") && e.contains("no counter (0x6010:11) of 16 bit"), "{e}");
        assert!(e.contains("0x1a00: 0x6000:01 8 bit, 0x6000:02 16 bit"), "{e}");
    }
}
