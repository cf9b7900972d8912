#![doc = include_str!("../README.md")]

pub mod assemble;
pub mod control_loop;
pub mod plot;
pub mod report;
pub mod rt;
pub mod run;
pub mod sim_process;
pub mod telemetry;
