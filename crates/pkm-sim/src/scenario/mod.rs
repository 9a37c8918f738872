//! Scenarios: the whole experiment as one TOML file (robot, plant deviations, sensors,
//! actuators, trajectory, duration, rate, controllers with their gains, metrics, outputs,
//! seed). Built-ins are embedded from `scenarios/*.toml` and printable with
//! `pkm scenario show NAME`.
//!
//! Every table rejects unknown keys; after parsing, [`Scenario::validate`] checks values and
//! reports the key path, which [`load_str`] turns into a line number of the file.

mod load;
mod locate;
mod types;
mod validate;

pub use crate::scenario::load::*;
pub use crate::scenario::locate::{locate, locate_path};
pub use crate::scenario::types::*;
