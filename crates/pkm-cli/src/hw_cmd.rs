//! `pkm hw`: the EtherCAT hardware description (`check`) and the bus as found (`status`).

use std::path::PathBuf;

use clap::Subcommand;

use crate::CliError;

/// `pkm hw …`.
#[derive(Subcommand, Debug)]
pub enum HwCmd {
    /// Check a hardware description (HW.toml): every axis' SubDevice, identity and units.
    Check {
        /// The hardware file.
        hw: PathBuf,
    },
    /// List the SubDevices on an EtherCAT bus, their identity, CiA 402 state and joint angles,
    /// without enabling anything.
    Status {
        /// The bus: `ethercat://IFACE`.
        #[arg(long)]
        plant: String,
        /// The hardware file.
        #[arg(long)]
        hw: PathBuf,
        /// Frame timeout (s).
        #[arg(long, default_value_t = 0.1)]
        timeout: f64,
    },
}

/// Runs `pkm hw …`.
pub fn run(cmd: &HwCmd) -> Result<(), CliError> {
    match cmd {
        HwCmd::Check { hw } => {
            let hw = pkm_ethercat::Hardware::load(hw).map_err(|e| CliError::Input(e.to_string()))?;
            out!(
                "{}: {} axes; at most {} lost frames in a row; the drives' sync-manager watchdog {} ms",
                hw.origin,
                hw.axes.len(),
                hw.lost_frames,
                hw.watchdog_ms
            );
            for a in &hw.axes {
                out!("  {}", a.summary());
            }
            Ok(())
        }
        HwCmd::Status { plant, hw, timeout } => {
            let iface = pkm_ethercat::parse_plant(plant).map_err(CliError::Input)?;
            let timeout = pkm_ethercat::master::timeout_from_s("--timeout", *timeout).map_err(CliError::Input)?;
            let hw = pkm_ethercat::Hardware::load(hw).map_err(|e| CliError::Input(e.to_string()))?;
            let lines = pkm_ethercat::master::status(iface, &hw, timeout)
                .map_err(|e| CliError::Failed(format!("{plant}: {e}")))?;
            for l in lines {
                out!("{l}");
            }
            Ok(())
        }
    }
}
