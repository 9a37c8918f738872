//! The virtual drive's memory layout (mailboxes, process data), its identity and its SII
//! EEPROM image.

use crate::sdo::{RX_BYTES, TX_BYTES};

/// Receive mailbox (master → SubDevice): SM0.
pub const MBX_OUT: u16 = 0x1000;
/// Send mailbox (SubDevice → master): SM1.
pub const MBX_IN: u16 = 0x1080;
/// Mailbox size.
pub const MBX_LEN: u16 = 128;
/// Outputs (SM2).
pub const PD_OUT: u16 = 0x1100;
/// Inputs (SM3).
pub const PD_IN: u16 = 0x1180;

/// The identity a virtual drive reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Identity {
    /// Vendor id.
    pub vendor: u32,
    /// Product code.
    pub product: u32,
    /// Revision.
    pub revision: u32,
    /// Serial number.
    pub serial: u32,
    /// Station alias (SII word 4).
    pub alias: u16,
}

/// The SII EEPROM image (ETG.2010 layout): identity, the standard mailbox, and the strings,
/// general, FMMU and sync manager categories.
pub fn sii_image(id: &Identity) -> Vec<u16> {
    let mut w = vec![0u16; 0x40];
    w[0x04] = id.alias;
    let put32 = |w: &mut Vec<u16>, at: usize, v: u32| {
        w[at] = v as u16;
        w[at + 1] = (v >> 16) as u16;
    };
    put32(&mut w, 0x08, id.vendor);
    put32(&mut w, 0x0A, id.product);
    put32(&mut w, 0x0C, id.revision);
    put32(&mut w, 0x0E, id.serial);
    for base in [0x14, 0x18] {
        w[base] = MBX_OUT;
        w[base + 1] = MBX_LEN;
        w[base + 2] = MBX_IN;
        w[base + 3] = MBX_LEN;
    }
    w[0x1C] = 0x0004; // CoE
    w[0x3E] = 0; // 1 KiB... (size in KiB - 1)
    w[0x3F] = 1;
    let cat = |w: &mut Vec<u16>, ty: u16, bytes: &[u8]| {
        let mut b = bytes.to_vec();
        if b.len() % 2 == 1 {
            b.push(0);
        }
        w.push(ty);
        w.push((b.len() / 2) as u16);
        for c in b.chunks(2) {
            w.push(u16::from_le_bytes([c[0], c[1]]));
        }
    };
    let mut strings = vec![2u8];
    for s in ["PKM-VDRIVE", "pkm virtual CiA 402 drive (test double)"] {
        strings.push(s.len() as u8);
        strings.extend_from_slice(s.as_bytes());
    }
    cat(&mut w, 10, &strings);
    let mut general = [0u8; 32];
    general[2] = 2; // order: the description
    general[3] = 1; // name
    general[5] = 0x01 | 0x04 | 0x08; // SDO, PDO assignment, PDO configuration
    cat(&mut w, 30, &general);
    cat(&mut w, 40, &[1, 2, 3, 0xFF]);
    let sm = |start: u16, len: u16, control: u8, ty: u8| {
        let s = start.to_le_bytes();
        let l = len.to_le_bytes();
        [s[0], s[1], l[0], l[1], control, 0, 1, ty]
    };
    let mut sms = Vec::new();
    sms.extend_from_slice(&sm(MBX_OUT, MBX_LEN, 0x26, 1));
    sms.extend_from_slice(&sm(MBX_IN, MBX_LEN, 0x22, 2));
    sms.extend_from_slice(&sm(PD_OUT, RX_BYTES as u16, 0x64, 3));
    sms.extend_from_slice(&sm(PD_IN, TX_BYTES as u16, 0x20, 4));
    cat(&mut w, 41, &sms);
    w.push(0xFFFF);
    w
}
