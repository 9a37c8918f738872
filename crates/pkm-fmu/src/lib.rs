//! # pkm-fmu
//!
//! pkm's controller and simulated robot as FMI 3.0 co-simulation FMUs, for Simulink (FMU
//! Import block), OpenModelica, Dymola, FMPy and every other FMI importer.
//!
//! - [`spec`]: what an FMU is — its kind ([`FmuKind`]: one controller of a scenario, or the
//!   scenario's simulated robot), the self-contained scenario it carries, and its table of
//!   variables (value references, names, units, causality);
//! - [`xml`]: `modelDescription.xml`, written from that table;
//! - [`model`]: the running instance ([`model::Instance`]): one control period per
//!   communication step, in the order of `pkm simulate`'s loop;
//! - [`fmi`]: the `fmi3*` C functions, thin skins over [`model::Instance`]; every call checks
//!   its instance pointer against the live instances and its arguments, and a failure is an
//!   FMI error status with a message to the importer's logger, never a crash;
//! - [`package`]: the `.fmu` archive (`pkm export fmu`).
//!
//! The binary of an FMU is this crate's `libpkm_fmu.so` (built by `cargo build --release`),
//! renamed to the FMU's model identifier; it reads the scenario from the FMU's `resources/`
//! at instantiation, so one binary serves every scenario and controller. It links pkm
//! statically: the FMU loads on a machine without pkm. docs/fmi.md is the user's guide.
#![deny(missing_docs)]

pub mod fmi;
pub mod model;
pub mod package;
pub mod spec;
pub mod xml;

pub use spec::{FmuKind, FmuSpec};

/// What can go wrong with an FMU, in words.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FmuError {
    /// The scenario does not load, prepare or name the controller.
    #[error("{0}")]
    Scenario(String),
    /// The FMU's resources are missing or do not belong to its model description.
    #[error("{0}")]
    Resources(String),
    /// A parameter's value is refused (by the law's or the scenario's checks).
    #[error("parameter: {0}")]
    Parameter(String),
    /// A call out of order or with wrong arguments.
    #[error("{0}")]
    Usage(String),
    /// The controller or the plant failed numerically (time and cause).
    #[error("{0}")]
    Run(String),
    /// Writing the archive failed.
    #[error("{0}")]
    Write(String),
}
