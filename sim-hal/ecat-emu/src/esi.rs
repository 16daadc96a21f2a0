//! Terminal descriptions from ESI files (ETG.2000, "EtherCAT Slave
//! Information"), the XML Beckhoff publishes per terminal family: where a
//! file given at test time describes an emulated terminal's exact product
//! and revision, what it says replaces our own data for the SyncManagers
//! (start address, control byte, default size), the PDOs (their entries,
//! and which are assigned by default: those with an `Sm` attribute) and the
//! DC mode (the high byte of the first non-zero `<Dc><OpMode>`
//! AssignActivate). The object dictionary's other objects stay ours: ESI
//! files carry them as typed records this emulator does not read.

use std::path::Path;

use roxmltree::Node;

use crate::coe::{Access, Mapped, RX_ASSIGN, TX_ASSIGN};
use crate::sii::SmSpec;
use crate::terminals::{self, Description};

/// One `<Device>` of an ESI file, as far as it is read here.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EsiDevice {
    pub product_id: u32,
    pub revision: u32,
    pub name: String,
    pub sync_managers: Vec<SmSpec>,
    pub rx_pdos: Vec<EsiPdo>,
    pub tx_pdos: Vec<EsiPdo>,
    /// 0x0981 in DC operation (0: no DC op mode).
    pub dc_mode: u8,
}

/// A PDO: its index, its entries (index, sub-index, bits; index 0 is a
/// gap), and whether it is assigned by default.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EsiPdo {
    pub index: u16,
    pub entries: Vec<Mapped>,
    pub default: bool,
}

/// ESI numbers: `#x1A00` (hex) or decimal.
fn number(text: &str) -> Option<u64> {
    let t = text.trim();
    match t.strip_prefix("#x").or_else(|| t.strip_prefix("#X")) {
        Some(hex) => u64::from_str_radix(hex, 16).ok(),
        None => t.parse().ok(),
    }
}

fn child<'a>(node: Node<'a, 'a>, name: &str) -> Option<Node<'a, 'a>> {
    node.children().find(|c| c.has_tag_name(name))
}

fn child_number(node: Node<'_, '_>, name: &str) -> Option<u64> {
    child(node, name).and_then(|c| c.text()).and_then(number)
}

fn attr_number(node: Node<'_, '_>, name: &str) -> Option<u64> {
    node.attribute(name).and_then(number)
}

fn pdo(node: Node<'_, '_>, what: &str) -> Result<EsiPdo, String> {
    let index = child_number(node, "Index").ok_or_else(|| format!("{what}: a PDO without an Index"))? as u16;
    let mut entries = Vec::new();
    for e in node.children().filter(|c| c.has_tag_name("Entry")) {
        let object = child_number(e, "Index").unwrap_or(0) as u16;
        let sub = if object == 0 { 0 } else { child_number(e, "SubIndex").unwrap_or(0) as u8 };
        let bits =
            child_number(e, "BitLen").ok_or_else(|| format!("{what}: PDO {index:#06x} has an entry without BitLen"))?;
        entries.push((object, sub, bits as u8));
    }
    Ok(EsiPdo { index, entries, default: node.attribute("Sm").is_some() })
}

fn sync_manager(node: Node<'_, '_>, what: &str) -> Result<SmSpec, String> {
    let start = attr_number(node, "StartAddress").ok_or_else(|| format!("{what}: an Sm without StartAddress"))? as u16;
    let control = attr_number(node, "ControlByte").ok_or_else(|| format!("{what}: an Sm without ControlByte"))? as u8;
    let length = attr_number(node, "DefaultSize").unwrap_or(0) as u16;
    let kind = match node.text().map(str::trim) {
        Some("MbxOut") => 1,
        Some("MbxIn") => 2,
        Some("Outputs") => 3,
        Some("Inputs") => 4,
        other => return Err(format!("{what}: an Sm of unknown kind {other:?}")),
    };
    Ok(SmSpec { start, length, control, kind })
}

fn device(node: Node<'_, '_>) -> Result<EsiDevice, String> {
    let ty = child(node, "Type").ok_or("a Device without Type")?;
    let product_id = attr_number(ty, "ProductCode").ok_or("a Device Type without ProductCode")? as u32;
    let revision = attr_number(ty, "RevisionNo").unwrap_or(0) as u32;
    let name = ty.text().unwrap_or("").trim().to_string();
    let what = format!("{name} (product {product_id:#010x}, revision {revision:#010x})");
    let mut d =
        EsiDevice { product_id, revision, name, sync_managers: vec![], rx_pdos: vec![], tx_pdos: vec![], dc_mode: 0 };
    for c in node.children().filter(Node::is_element) {
        match c.tag_name().name() {
            "Sm" => d.sync_managers.push(sync_manager(c, &what)?),
            "RxPdo" => d.rx_pdos.push(pdo(c, &what)?),
            "TxPdo" => d.tx_pdos.push(pdo(c, &what)?),
            "Dc" => {
                let modes = c.children().filter(|m| m.has_tag_name("OpMode"));
                let activate = modes.filter_map(|m| child_number(m, "AssignActivate")).find(|&a| a != 0);
                d.dc_mode = (activate.unwrap_or(0) >> 8) as u8;
            }
            _ => {}
        }
    }
    Ok(d)
}

/// Every `<Device>` of the ESI file at `path`.
pub fn load(path: &Path) -> Result<Vec<EsiDevice>, String> {
    let what = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| format!("ESI file {what}: {e}"))?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| format!("ESI file {what}: {e}"))?;
    doc.descendants()
        .filter(|n| n.has_tag_name("Device"))
        .map(|n| device(n).map_err(|e| format!("ESI file {what}: {e}")))
        .collect()
}

/// `terminal` as `device` describes it: its SyncManagers, PDOs with their
/// default assignment, and DC mode; the SII made again from them.
pub fn apply(terminal: &mut Description, device: &EsiDevice) {
    let d = &mut terminal.dictionary;
    // The file lists every PDO the device has: ours it does not are gone.
    let listed: Vec<u16> = device.rx_pdos.iter().chain(&device.tx_pdos).map(|p| p.index).collect();
    for index in d.pdo_objects() {
        if !listed.contains(&index) {
            d.remove(index);
        }
    }
    for p in device.rx_pdos.iter().chain(&device.tx_pdos) {
        d.set_pdo(p.index, &p.entries, Access::ReadOnly);
        // Objects it maps that our dictionary lacks, at zero.
        for &(index, sub, bits) in p.entries.iter().filter(|e| e.0 != 0) {
            if d.get(index, sub).is_none() {
                d.set(index, sub, &vec![0; usize::from(bits).div_ceil(8)], Access::ReadOnly);
            }
        }
    }
    let defaults = |pdos: &[EsiPdo]| pdos.iter().filter(|p| p.default).map(|p| p.index).collect::<Vec<_>>();
    terminals::assign(d, RX_ASSIGN, &defaults(&device.rx_pdos));
    terminals::assign(d, TX_ASSIGN, &defaults(&device.tx_pdos));
    terminal.sii = terminals::sii_from(&terminal.sii, d, device.sync_managers.clone());
    terminal.dc_mode = device.dc_mode;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixture: an ESI file's shape with the EL4134's four PDOs and a
    /// DC op mode of SYNC0 alone.
    const ESI: &str = include_str!("../tests/fixtures/el4134-sync0-only.xml");

    fn loaded(text: &str) -> Result<Vec<EsiDevice>, String> {
        let path = std::env::temp_dir().join(format!("ecat-emu-esi-{}-{}.xml", std::process::id(), text.len()));
        std::fs::write(&path, text).unwrap();
        let devices = load(&path);
        std::fs::remove_file(&path).unwrap();
        devices
    }

    #[test]
    fn a_device_is_read_and_replaces_what_it_describes() {
        // Channel 2 without an Sm attribute (not assigned by default), with
        // a gap after its value; the PDOs it does not list are gone.
        let text = ESI.replace(
            r#"<RxPdo Fixed="1" Sm="2"><Index>#x1601</Index>"#,
            r#"<RxPdo Fixed="1"><Index>#x1601</Index><Entry><Index>0</Index><BitLen>16</BitLen></Entry>"#,
        );
        let devices = loaded(&text.replace("#x1603", "#x1604").replace("#x7030", "#x7040")).unwrap();
        let d = &devices[0];
        assert_eq!((d.product_id, d.revision, d.name.as_str(), d.dc_mode), (0x1026_3052, 0x03f9_0000, "EL4134", 0x03));
        assert_eq!(d.sync_managers[2], SmSpec { start: 0x1100, length: 0, control: 0x24, kind: 3 });
        assert_eq!(d.rx_pdos[1].entries, vec![(0, 0, 16), (0x7010, 1, 16)]);
        let mut t = terminals::el4134();
        apply(&mut t, d);
        assert_eq!(t.dictionary.assigned(RX_ASSIGN), vec![0x1600, 0x1602, 0x1604], "the PDOs with an Sm attribute");
        assert_eq!(t.dictionary.mapping(0x1603), vec![], "not in the file: gone");
        assert_eq!(t.dictionary.number(0x7040, 1), Some(0), "mapped by the file: made");
        assert_eq!(t.dictionary.image(RX_ASSIGN).1, 6);
        assert_eq!((t.sii.sync_managers[2].control, t.sii.sync_managers[2].length, t.dc_mode), (0x24, 6, 0x03));
    }

    #[test]
    fn a_broken_file_is_refused_naming_it_and_the_device() {
        let e = loaded(&ESI.replacen("<BitLen>16</BitLen><Name>", "<Name>", 1)).unwrap_err();
        assert!(e.contains("EL4134") && e.contains("0x1600") && e.contains("BitLen"), "{e}");
    }
}
