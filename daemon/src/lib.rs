#![doc = include_str!("../README.md")]

pub mod assemble;
pub mod backend;
pub mod control_loop;
pub mod control_plane;
pub mod logging;
pub mod notify;
pub mod plot;
pub mod recording;
pub mod report;
pub mod rt;
pub mod run;
pub mod service;
pub mod sim_process;
pub mod telemetry;
