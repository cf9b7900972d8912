#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod ccl;
pub mod h2;
pub mod hinf;
pub mod lmi;
pub mod smc;
pub mod tool;

pub use ccl::{CclPair, CclReport, CclSettings, CclStep, CclStop, ccl};
pub use lmi::{
    ConstraintCheck, Expr, LmiError, Mat, Objective, Problem, Scalar, Sense, Shape, Solution,
    SolveStatus, SolverSettings, Sym, SymBlocks,
};
