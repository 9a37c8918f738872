//! # pkm-plant
//!
//! The simulated robot of `pkm-sim` behind the real-time runner's hardware boundary
//! ([`pkm_rt::RobotInterface`]), kept out of `pkm-rt` so that a runner driving real drives
//! compiles neither the simulator nor its plotting dependencies:
//!
//! * [`SimPlant`]: the simulated robot in-process (`pkm rt --plant sim`);
//! * [`PlantServer`]: the simulated robot as a UDP server speaking [`pkm_rt::protocol`], in
//!   real time or lockstep (`pkm plant serve`);
//! * [`Session`]: a real-time session, from a prepared scenario, a controller, a robot and
//!   the [`SessionOptions`] (defaults beside their fields) to the report (`pkm rt`);
//! * [`replay`]: a real-time run's records as the motion of the 3D replay page.
//!
//! Both plants advance the simulated robot with the one control period of the simulator
//! ([`pkm_sim::robot::SimRobot::period`]), built by [`pkm_sim::run::Prepared::sim_robot`]: a
//! lockstep run against either reproduces `pkm simulate` bit for bit.
#![deny(missing_docs)]

pub mod replay;
pub mod server;
pub mod server_config;
mod server_init;
pub mod server_observer;
mod server_state;
mod server_timing;
pub mod session;
pub mod session_options;
pub mod sim_plant;

pub use server::{
    BindError, BrakeMode, PlantServer, PlantTick, ServerConfig, ServerSummary, SessionReport, TickObserver,
};
pub use session::{Session, SessionError, SessionOption, SessionOptions, SessionRun, SetupRecord};
pub use sim_plant::SimPlant;
