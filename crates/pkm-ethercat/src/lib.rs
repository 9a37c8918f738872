//! pkm over EtherCAT: real drives behind [`pkm_rt::RobotInterface`].
//!
//! - [`cia402`]: the CiA 402 drive profile's state machine (controlword / statusword), pure
//!   code.
//! - [`hw`]: the hardware description (`HW.toml`): which SubDevice drives which joint, its
//!   expected identity, encoder and torque units.
//! - [`sdo`]: the object dictionary entries pkm configures (cyclic synchronous torque, the
//!   process data mapping).
//! - `vdrive` (feature `virtual`, on by default): virtual drives for tests without hardware.

pub mod cia402;
pub mod hw;
pub mod sdo;
#[cfg(feature = "virtual")]
pub mod vdrive;

pub use hw::{Axis, Hardware, HwError, SubDeviceAddr};
