//! The LMI layer: decision variables, affine matrix expressions, symmetric block matrices,
//! named matrix inequalities, and their solution by clarabel's semidefinite cone with an
//! independent eigenvalue check of the returned point.
//!
//! Map of the layer:
//! - [`Problem`] creates variables ([`Scalar`], [`Sym`], [`Mat`]; copyable handles), takes
//!   constraints ([`Problem::lt0`], [`gt0`](Problem::gt0), [`le0`](Problem::le0),
//!   [`ge0`](Problem::ge0), [`equal`](Problem::equal), [`nonneg`](Problem::nonneg)) and an
//!   [`Objective`], and [`solve`](Problem::solve)s;
//! - [`Expr`] is an affine matrix expression, built with `+ - *`, [`Expr::t`], [`Expr::he`];
//! - [`SymBlocks`] assembles a symmetric block matrix from its upper blocks;
//! - [`Solution`] returns values, solver statistics and one [`ConstraintCheck`] per
//!   constraint; [`LmiError`] is every failure, typed.
//!
//! The solver vector `x` holds the variables' parameters in creation order: a scalar takes one
//! column, a symmetric n x n matrix n (n + 1) / 2 (upper triangle, column-major), a general
//! matrix one per free entry (column-major), a diagonal matrix n.

mod blas;
mod blocks;
mod error;
mod expr;
mod problem;
mod settings;
mod solution;
mod solve;
pub mod svec;
mod var;

pub use blocks::SymBlocks;
pub use error::{LmiError, Shape};
pub use expr::{ConstMatrix, Expr};
pub use problem::{ConstraintId, ConstraintKind, IntoLmi, LmiMatrix, Objective, Problem, Sense};
pub use settings::SolverSettings;
pub use solution::{ConstraintCheck, Solution, SolveStatus};
pub use var::{Mat, Scalar, Sym};
