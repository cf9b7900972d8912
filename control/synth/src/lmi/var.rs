//! Decision variables: typed, copyable handles and the table that maps them to columns of the
//! solver's vector `x`.
//!
//! A variable of shape `rows x cols` with `k` free parameters occupies `x[offset .. offset + k]`
//! and equals `sum_p x[offset + p] * E_p`, where the basis matrix `E_p` has ones at the entries
//! listed by [`VarInfo::entries`]: one entry for a general matrix (column-major), two mirrored
//! entries (or one diagonal entry) for a symmetric matrix (column-major upper triangle, the same
//! order as the PSD cone's vectorisation), one diagonal entry for a diagonal matrix.

use nalgebra::DMatrix;

use super::error::Shape;

/// A problem-unique reference to one variable. Carried inside expressions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) struct VarRef {
    pub(crate) problem: u64,
    pub(crate) index: usize,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    pub(crate) symmetric: bool,
}

impl VarRef {
    pub(crate) fn shape(&self) -> Shape {
        Shape::new(self.rows, self.cols)
    }
}

/// A scalar decision variable (e.g. gamma). Use it in expressions as a 1x1 matrix, or as a
/// scalar factor: `g * &M` and [`Scalar::eye`] give `g M` and `g I`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Scalar(pub(crate) VarRef);

/// A symmetric `n x n` decision variable (full, or diagonal from [`Problem::diag`](super::Problem::diag)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sym(pub(crate) VarRef);

/// A general `rows x cols` decision variable (full, or with fixed zeros from
/// [`Problem::mat_pattern`](super::Problem::mat_pattern)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Mat(pub(crate) VarRef);

impl Sym {
    /// The side length n.
    pub fn n(&self) -> usize {
        self.0.rows
    }
}

impl Mat {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.0.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.0.cols
    }

    /// Rows x columns.
    pub fn shape(&self) -> Shape {
        self.0.shape()
    }
}

/// How the entries of a variable are parametrised.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Structure {
    Full,
    Symmetric,
    Diagonal,
    /// Free entries of a general matrix (column-major mask); the others are fixed at zero.
    Pattern(DMatrix<bool>),
}

/// What the problem knows about one variable.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct VarInfo {
    pub(crate) name: String,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    /// First column of `x`.
    pub(crate) offset: usize,
    /// For each parameter: its entry `(i, j)`; symmetric variables also fill `(j, i)`.
    pub(crate) entries: Vec<(usize, usize)>,
    pub(crate) structure: Structure,
}

impl VarInfo {
    pub(crate) fn new(name: String, rows: usize, cols: usize, structure: Structure) -> Self {
        let entries = match &structure {
            Structure::Full => (0..cols)
                .flat_map(|j| (0..rows).map(move |i| (i, j)))
                .collect(),
            Structure::Symmetric => (0..cols)
                .flat_map(|j| (0..=j).map(move |i| (i, j)))
                .collect(),
            Structure::Diagonal => (0..rows).map(|i| (i, i)).collect(),
            Structure::Pattern(mask) => (0..cols)
                .flat_map(|j| (0..rows).map(move |i| (i, j)))
                .filter(|&(i, j)| mask[(i, j)])
                .collect(),
        };
        Self {
            name,
            rows,
            cols,
            offset: 0,
            entries,
            structure,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.entries.len()
    }

    pub(crate) fn mirrored(&self) -> bool {
        self.structure == Structure::Symmetric
    }

    /// The variable's value from the solver vector `x`.
    pub(crate) fn value(&self, x: &[f64]) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.rows, self.cols);
        for (p, &(i, j)) in self.entries.iter().enumerate() {
            let v = x[self.offset + p];
            m[(i, j)] = v;
            if self.mirrored() {
                m[(j, i)] = v;
            }
        }
        m
    }
}

/// The variables of one problem. Shared (cloned) into its solutions.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct VarTable {
    pub(crate) problem: u64,
    pub(crate) problem_name: String,
    pub(crate) vars: Vec<VarInfo>,
    pub(crate) n_params: usize,
}

impl VarTable {
    pub(crate) fn add(&mut self, mut info: VarInfo) -> VarRef {
        info.offset = self.n_params;
        self.n_params += info.len();
        let r = VarRef {
            problem: self.problem,
            index: self.vars.len(),
            rows: info.rows,
            cols: info.cols,
            symmetric: matches!(info.structure, Structure::Symmetric | Structure::Diagonal),
        };
        self.vars.push(info);
        r
    }

    /// The variable behind a handle, or `ForeignVariable` if the handle belongs elsewhere.
    pub(crate) fn get(&self, v: &VarRef) -> Result<&VarInfo, super::LmiError> {
        match self.vars.get(v.index) {
            Some(info) if v.problem == self.problem => Ok(info),
            _ => Err(super::LmiError::ForeignVariable {
                variable: format!("#{} ({}x{})", v.index, v.rows, v.cols),
                problem: self.problem_name.clone(),
            }),
        }
    }
}
