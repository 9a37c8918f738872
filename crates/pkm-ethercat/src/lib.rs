//! pkm over EtherCAT: real drives behind [`pkm_rt::RobotInterface`].
//!
//! - [`cia402`]: the CiA 402 drive profile's state machine (controlword / statusword), pure
//!   code.
//! - [`hw`]: the hardware description (`HW.toml`): which SubDevice drives which joint, its
//!   expected identity, encoder and torque units.
//! - [`dc`]: distributed clocks (SYNC0 at the loop's period) and the way to OP.
//! - [`master`]: the bus brought up with ethercrab and [`master::EthercatRobot`], the
//!   robot interface (one process-data exchange per cycle).
//! - [`sdo`]: the object dictionary entries pkm configures (cyclic synchronous torque, the
//!   process data mapping).
//! - [`socket`], [`txrx`], [`clock`]: the raw socket, the frame transport and the clock of
//!   the timeouts the master runs on (allocation-free once started).
//! - `vdrive` (feature `virtual`, on by default): virtual drives for tests without hardware.

pub mod cia402;
pub mod clock;
pub mod dc;
pub mod hw;
pub mod master;
pub mod sdo;
pub mod socket;
pub mod txrx;
#[cfg(feature = "virtual")]
pub mod vdrive;

pub use hw::{Axis, DcMode, Hardware, HwError, SubDeviceAddr};
pub use master::{parse_plant, BusError, EthercatRobot};

/// Why [`open_robot`] failed: bad input (a hardware file that cannot be read or is invalid,
/// a wrong plant name: exit 2) or a bus that does not match (exit 1).
#[derive(Debug)]
pub enum OpenError {
    /// Bad input.
    Input(String),
    /// The bus could not be brought up, or does not match the hardware file.
    Failed(String),
}

/// The robot interface for `pkm rt --plant ethercat://IFACE --hw HW.toml`: the hardware file
/// read and checked, the bus up to OP with every drive configured, SYNC0 at `period` (the
/// loop's) unless the file says `bus.dc = "off"` (nothing enabled yet; the interface's `start`
/// enables the drives).
pub fn open_robot<const N: usize>(
    plant: &str,
    hw: Option<&std::path::Path>,
    period: std::time::Duration,
) -> Result<Box<dyn pkm_rt::RobotInterface<N>>, OpenError> {
    let iface = parse_plant(plant).map_err(OpenError::Input)?;
    let path =
        hw.ok_or_else(|| OpenError::Input(format!("--plant {plant} needs --hw HW.toml (the hardware description)")))?;
    let hw = Hardware::load(path).map_err(|e| OpenError::Input(e.to_string()))?;
    hw.check_joints(N).map_err(|e| OpenError::Input(e.to_string()))?;
    match EthercatRobot::<N>::open(iface, &hw, period) {
        Ok(r) => Ok(Box::new(r)),
        Err(e @ master::BusError::Period(_)) => Err(OpenError::Input(format!("{plant}: {e}"))),
        Err(e) => Err(OpenError::Failed(format!("{plant}: {e}"))),
    }
}
