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
}

/// Runs `pkm hw …`.
pub fn run(cmd: &HwCmd) -> Result<(), CliError> {
    match cmd {
        HwCmd::Check { hw } => {
            let hw = pkm_ethercat::Hardware::load(hw).map_err(|e| CliError::Input(e.to_string()))?;
            out!(
                "{}: {} axes; at most {} lost frames in a row",
                hw.origin,
                hw.axes.len(),
                hw.lost_frames
            );
            for a in &hw.axes {
                out!("  {}", a.summary());
            }
            Ok(())
        }
    }
}
