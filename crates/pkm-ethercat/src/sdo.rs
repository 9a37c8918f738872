//! The object dictionary entries pkm uses and the PRE-OP configuration it writes: cyclic
//! synchronous torque (0x6060 = 10), the torque limit and rated torque, and the process data
//! mapping (RxPDO 0x1600 = {0x6040 controlword, 0x6071 target torque}, TxPDO 0x1A00 =
//! {0x6041 statusword, 0x6064 position, 0x606C velocity, 0x6077 torque}).

use crate::hw::Axis;

/// Controlword.
pub const CONTROLWORD: u16 = 0x6040;
/// Statusword.
pub const STATUSWORD: u16 = 0x6041;
/// Modes of operation.
pub const MODES_OF_OPERATION: u16 = 0x6060;
/// Modes of operation display.
pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
/// Error code (the drive's last fault).
pub const ERROR_CODE: u16 = 0x603F;
/// Position actual value (counts).
pub const POSITION_ACTUAL: u16 = 0x6064;
/// Velocity actual value (counts/s).
pub const VELOCITY_ACTUAL: u16 = 0x606C;
/// Target torque (per mille of rated torque).
pub const TARGET_TORQUE: u16 = 0x6071;
/// Max torque (per mille of rated torque).
pub const MAX_TORQUE: u16 = 0x6072;
/// Motor rated torque (mN·m).
pub const RATED_TORQUE: u16 = 0x6076;
/// Torque actual value (per mille of rated torque).
pub const TORQUE_ACTUAL: u16 = 0x6077;
/// Identity object (vendor 1, product 2, revision 3, serial 4).
pub const IDENTITY: u16 = 0x1018;
/// First receive PDO mapping.
pub const RXPDO_MAPPING: u16 = 0x1600;
/// First transmit PDO mapping.
pub const TXPDO_MAPPING: u16 = 0x1A00;
/// Sync manager 2 (outputs) PDO assignment.
pub const SM2_ASSIGN: u16 = 0x1C12;
/// Sync manager 3 (inputs) PDO assignment.
pub const SM3_ASSIGN: u16 = 0x1C13;

/// Cyclic synchronous torque mode (0x6060).
pub const MODE_CST: i8 = 10;

/// A PDO mapping entry: index, subindex, bit length as the PDO mapping objects (0x1600, 0x1A00) pack them.
pub const fn mapping(index: u16, sub: u8, bits: u8) -> u32 {
    ((index as u32) << 16) | ((sub as u32) << 8) | bits as u32
}

/// The receive PDO (master → drive).
pub const RXPDO: [u32; 2] = [mapping(CONTROLWORD, 0, 16), mapping(TARGET_TORQUE, 0, 16)];
/// The transmit PDO (drive → master).
pub const TXPDO: [u32; 4] = [
    mapping(STATUSWORD, 0, 16),
    mapping(POSITION_ACTUAL, 0, 32),
    mapping(VELOCITY_ACTUAL, 0, 32),
    mapping(TORQUE_ACTUAL, 0, 16),
];
/// Bytes of outputs per axis.
pub const RX_BYTES: usize = 4;
/// Bytes of inputs per axis.
pub const TX_BYTES: usize = 12;

/// A value written by SDO.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Value {
    /// 8-bit.
    U8(u8),
    /// 16-bit.
    U16(u16),
    /// 32-bit.
    U32(u32),
}

impl Value {
    /// Little-endian bytes and their count.
    pub fn bytes(self) -> ([u8; 4], usize) {
        match self {
            Value::U8(v) => ([v, 0, 0, 0], 1),
            Value::U16(v) => {
                let b = v.to_le_bytes();
                ([b[0], b[1], 0, 0], 2)
            }
            Value::U32(v) => (v.to_le_bytes(), 4),
        }
    }
}

/// The SDO writes at PRE-OP for one axis, in order: the mode, the torque limit and rated
/// torque, then the mapping (count to 0, entries, count) and the assignment likewise.
pub fn pre_op_writes(axis: &Axis) -> Vec<(u16, u8, Value)> {
    let mut w = vec![
        (MODES_OF_OPERATION, 0, Value::U8(MODE_CST as u8)),
        (MAX_TORQUE, 0, Value::U16(axis.torque_limit_permille())),
        (RATED_TORQUE, 0, Value::U32(axis.rated_torque_mnm())),
        (SM2_ASSIGN, 0, Value::U8(0)),
        (SM3_ASSIGN, 0, Value::U8(0)),
        (RXPDO_MAPPING, 0, Value::U8(0)),
    ];
    for (i, m) in RXPDO.iter().enumerate() {
        w.push((RXPDO_MAPPING, i as u8 + 1, Value::U32(*m)));
    }
    w.push((RXPDO_MAPPING, 0, Value::U8(RXPDO.len() as u8)));
    w.push((TXPDO_MAPPING, 0, Value::U8(0)));
    for (i, m) in TXPDO.iter().enumerate() {
        w.push((TXPDO_MAPPING, i as u8 + 1, Value::U32(*m)));
    }
    w.push((TXPDO_MAPPING, 0, Value::U8(TXPDO.len() as u8)));
    w.push((SM2_ASSIGN, 1, Value::U16(RXPDO_MAPPING)));
    w.push((SM2_ASSIGN, 0, Value::U8(1)));
    w.push((SM3_ASSIGN, 1, Value::U16(TXPDO_MAPPING)));
    w.push((SM3_ASSIGN, 0, Value::U8(1)));
    w
}

/// Outputs of one axis: controlword, target torque.
#[inline]
pub fn pack_outputs(out: &mut [u8], controlword: u16, torque_permille: i16) {
    out[0..2].copy_from_slice(&controlword.to_le_bytes());
    out[2..4].copy_from_slice(&torque_permille.to_le_bytes());
}

/// Inputs of one axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Inputs {
    /// 0x6041.
    pub statusword: u16,
    /// 0x6064 (counts).
    pub position: i32,
    /// 0x606C (counts/s).
    pub velocity: i32,
    /// 0x6077 (per mille).
    pub torque: i16,
}

impl Inputs {
    /// Reads the inputs from the process image (`TX_BYTES` bytes).
    #[inline]
    pub fn unpack(b: &[u8]) -> Inputs {
        Inputs {
            statusword: u16::from_le_bytes([b[0], b[1]]),
            position: i32::from_le_bytes([b[2], b[3], b[4], b[5]]),
            velocity: i32::from_le_bytes([b[6], b[7], b[8], b[9]]),
            torque: i16::from_le_bytes([b[10], b[11]]),
        }
    }

    /// Writes the inputs into the process image.
    #[inline]
    pub fn pack(&self, b: &mut [u8]) {
        b[0..2].copy_from_slice(&self.statusword.to_le_bytes());
        b[2..6].copy_from_slice(&self.position.to_le_bytes());
        b[6..10].copy_from_slice(&self.velocity.to_le_bytes());
        b[10..12].copy_from_slice(&self.torque.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapping_sizes_match_the_images() {
        let bits = |m: &[u32]| m.iter().map(|e| (e & 0xFF) as usize).sum::<usize>();
        assert_eq!(bits(&RXPDO), RX_BYTES * 8);
        assert_eq!(bits(&TXPDO), TX_BYTES * 8);
        assert_eq!(mapping(0x6071, 0, 16), 0x6071_0010);
    }

    #[test]
    fn inputs_round_trip() {
        let i = Inputs {
            statusword: 0x1237,
            position: -123_456,
            velocity: 98_765,
            torque: -321,
        };
        let mut b = [0u8; TX_BYTES];
        i.pack(&mut b);
        assert_eq!(Inputs::unpack(&b), i);
        let mut o = [0u8; RX_BYTES];
        pack_outputs(&mut o, 0x000F, -5);
        assert_eq!(o, [0x0F, 0, 0xFB, 0xFF]);
    }
}
