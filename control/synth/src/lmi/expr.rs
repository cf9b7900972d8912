//! Affine matrix expressions in the decision variables.
//!
//! An [`Expr`] is `C + sum_t term_t` with terms `c L op(X) R` (`op` = identity or transpose,
//! `L`, `R` constant, `X` a variable) and `x M` (`x` a scalar variable, `M` constant). Every
//! operation that keeps the expression affine is available: sums, differences, negation,
//! multiplication by a number, by a constant matrix on either side, transposition.
//!
//! Shapes are checked as the expression is built. A mismatch does not panic: the expression
//! remembers the first mismatch and the constraint that receives it reports
//! [`LmiError::Dimension`](super::LmiError::Dimension) naming the constraint, the block and the
//! operation. This keeps `&B * K * &C + A` as short as in the thesis.

use std::collections::BTreeMap;
use std::ops::{Add, Mul, Neg, Sub};

use nalgebra::{DMatrix, Dim, Matrix, Storage};

use super::error::{LmiError, Shape};
use super::var::{Mat, Scalar, Sym, VarRef, VarTable};

/// Anything nalgebra calls a matrix of `f64` (`DMatrix`, `SMatrix`, views): the constants of
/// an expression.
pub trait ConstMatrix {
    /// A column-major copy as a dynamically sized matrix.
    fn to_dmatrix(&self) -> DMatrix<f64>;
}

impl<R: Dim, C: Dim, S: Storage<f64, R, C>> ConstMatrix for Matrix<f64, R, C, S> {
    fn to_dmatrix(&self) -> DMatrix<f64> {
        DMatrix::from_iterator(self.nrows(), self.ncols(), self.iter().copied())
    }
}

/// The first shape mismatch met while building an expression.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ShapeMismatch {
    pub(crate) op: &'static str,
    pub(crate) expected: Shape,
    pub(crate) got: Shape,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Term {
    /// `coef * L op(X) R`; `None` stands for an identity of the fitting size.
    Product {
        coef: f64,
        left: Option<DMatrix<f64>>,
        var: VarRef,
        transposed: bool,
        right: Option<DMatrix<f64>>,
    },
    /// `x * M` for a scalar variable `x`.
    Scaled { var: VarRef, matrix: DMatrix<f64> },
}

impl Term {
    fn transpose(self) -> Self {
        match self {
            Term::Product {
                coef,
                left,
                var,
                transposed,
                right,
            } => Term::Product {
                coef,
                left: right.map(|r| r.transpose()),
                var,
                // X' = X for a symmetric variable: keep the flag canonical.
                transposed: !transposed && !var.symmetric,
                right: left.map(|l| l.transpose()),
            },
            Term::Scaled { var, matrix } => Term::Scaled {
                var,
                matrix: matrix.transpose(),
            },
        }
    }

    fn left_mul(self, m: &DMatrix<f64>) -> Self {
        match self {
            Term::Product {
                coef,
                left,
                var,
                transposed,
                right,
            } => Term::Product {
                coef,
                left: Some(left.map_or_else(|| m.clone(), |l| m * l)),
                var,
                transposed,
                right,
            },
            Term::Scaled { var, matrix } => Term::Scaled {
                var,
                matrix: m * matrix,
            },
        }
    }

    fn right_mul(self, m: &DMatrix<f64>) -> Self {
        match self {
            Term::Product {
                coef,
                left,
                var,
                transposed,
                right,
            } => Term::Product {
                coef,
                left,
                var,
                transposed,
                right: Some(right.map_or_else(|| m.clone(), |r| r * m)),
            },
            Term::Scaled { var, matrix } => Term::Scaled {
                var,
                matrix: matrix * m,
            },
        }
    }

    fn scale(self, s: f64) -> Self {
        match self {
            Term::Product {
                coef,
                left,
                var,
                transposed,
                right,
            } => Term::Product {
                coef: coef * s,
                left,
                var,
                transposed,
                right,
            },
            Term::Scaled { var, matrix } => Term::Scaled {
                var,
                matrix: matrix * s,
            },
        }
    }

    /// Places the term's matrix at `(row, col)` of a zero matrix of shape `total`.
    fn embed(self, own: Shape, total: Shape, row: usize, col: usize) -> Self {
        match self {
            Term::Product {
                coef,
                left,
                var,
                transposed,
                right,
            } => {
                let inner = if transposed {
                    Shape::new(var.cols, var.rows)
                } else {
                    var.shape()
                };
                let left = left.unwrap_or_else(|| DMatrix::identity(inner.rows, inner.rows));
                let right = right.unwrap_or_else(|| DMatrix::identity(inner.cols, inner.cols));
                let mut l = DMatrix::zeros(total.rows, left.ncols());
                l.view_mut((row, 0), (own.rows, left.ncols()))
                    .copy_from(&left);
                let mut r = DMatrix::zeros(right.nrows(), total.cols);
                r.view_mut((0, col), (right.nrows(), own.cols))
                    .copy_from(&right);
                Term::Product {
                    coef,
                    left: Some(l),
                    var,
                    transposed,
                    right: Some(r),
                }
            }
            Term::Scaled { var, matrix } => Term::Scaled {
                var,
                matrix: embed_matrix(&matrix, total, row, col),
            },
        }
    }

    fn var(&self) -> &VarRef {
        match self {
            Term::Product { var, .. } | Term::Scaled { var, .. } => var,
        }
    }
}

fn embed_matrix(m: &DMatrix<f64>, total: Shape, row: usize, col: usize) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(total.rows, total.cols);
    out.view_mut((row, col), m.shape()).copy_from(m);
    out
}

/// An affine matrix expression in the decision variables of one problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    shape: Shape,
    constant: Option<DMatrix<f64>>,
    terms: Vec<Term>,
    mismatch: Option<ShapeMismatch>,
}

impl Expr {
    /// The zero matrix of a shape.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            shape: Shape::new(rows, cols),
            constant: None,
            terms: Vec::new(),
            mismatch: None,
        }
    }

    /// A constant matrix.
    pub fn constant(m: &impl ConstMatrix) -> Self {
        let m = m.to_dmatrix();
        Self {
            shape: Shape::new(m.nrows(), m.ncols()),
            constant: Some(m),
            terms: Vec::new(),
            mismatch: None,
        }
    }

    /// The n x n identity.
    pub fn identity(n: usize) -> Self {
        Self::constant(&DMatrix::<f64>::identity(n, n))
    }

    /// A constant 1x1 expression (for scalar constraints such as `10 - gamma >= 0`).
    pub fn scalar(value: f64) -> Self {
        Self::constant(&DMatrix::from_element(1, 1, value))
    }

    /// Rows x columns of the expression (of its intended result if it carries a mismatch).
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.shape.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.shape.cols
    }

    /// True when no decision variable appears.
    pub fn is_constant(&self) -> bool {
        self.terms.is_empty()
    }

    /// The transpose.
    pub fn t(self) -> Self {
        Self {
            shape: Shape::new(self.shape.cols, self.shape.rows),
            constant: self.constant.map(|c| c.transpose()),
            terms: self.terms.into_iter().map(Term::transpose).collect(),
            mismatch: self.mismatch,
        }
    }

    /// `self + self'`, the "He" operator of LMI texts (e.g. `He(A P) = A P + P A'`).
    pub fn he(self) -> Self {
        let t = self.clone().t();
        self + t
    }

    /// `m * self`.
    pub fn lmul(self, m: &impl ConstMatrix) -> Self {
        let m = m.to_dmatrix();
        if self.mismatch.is_some() {
            return self;
        }
        if m.ncols() != self.shape.rows {
            let shape = self.shape;
            return self.fail(
                "left multiplication by a constant",
                Shape::new(m.ncols(), shape.cols),
                shape,
            );
        }
        Self {
            shape: Shape::new(m.nrows(), self.shape.cols),
            constant: self.constant.map(|c| &m * c),
            terms: self.terms.into_iter().map(|t| t.left_mul(&m)).collect(),
            mismatch: None,
        }
    }

    /// `self * m`.
    pub fn rmul(self, m: &impl ConstMatrix) -> Self {
        let m = m.to_dmatrix();
        if self.mismatch.is_some() {
            return self;
        }
        if m.nrows() != self.shape.cols {
            let shape = self.shape;
            return self.fail(
                "right multiplication by a constant",
                Shape::new(shape.rows, m.nrows()),
                shape,
            );
        }
        Self {
            shape: Shape::new(self.shape.rows, m.ncols()),
            constant: self.constant.map(|c| c * &m),
            terms: self.terms.into_iter().map(|t| t.right_mul(&m)).collect(),
            mismatch: None,
        }
    }

    /// `[E1 E2 ...]`: side by side (equal row counts).
    pub fn hstack(parts: impl IntoIterator<Item = Expr>) -> Self {
        Self::stack(parts.into_iter().collect(), false)
    }

    /// `[E1; E2; ...]`: one above the other (equal column counts).
    pub fn vstack(parts: impl IntoIterator<Item = Expr>) -> Self {
        Self::stack(parts.into_iter().collect(), true)
    }

    fn stack(parts: Vec<Expr>, vertical: bool) -> Self {
        if let Some(bad) = parts.iter().find(|p| p.mismatch.is_some()) {
            return bad.clone();
        }
        let Some(first) = parts.first() else {
            return Expr::zeros(0, 0);
        };
        let shared = |s: Shape| if vertical { s.cols } else { s.rows };
        let along = |s: Shape| if vertical { s.rows } else { s.cols };
        let width = shared(first.shape);
        if let Some(p) = parts.iter().find(|p| shared(p.shape) != width) {
            let expected = if vertical {
                Shape::new(p.rows(), width)
            } else {
                Shape::new(width, p.cols())
            };
            return p.clone().fail(
                if vertical { "vstack" } else { "hstack" },
                expected,
                p.shape,
            );
        }
        let length: usize = parts.iter().map(|p| along(p.shape)).sum();
        let total = if vertical {
            Shape::new(length, width)
        } else {
            Shape::new(width, length)
        };
        let mut offset = 0;
        let mut out = Expr::zeros(total.rows, total.cols);
        for p in parts {
            let step = along(p.shape);
            let (r, c) = if vertical { (offset, 0) } else { (0, offset) };
            out = out.plus(p.embed(total, r, c));
            offset += step;
        }
        out
    }

    /// Entry `(i, j)` as a 1x1 expression, `e_i' M e_j`.
    pub fn entry(self, i: usize, j: usize) -> Self {
        let (rows, cols) = (self.shape.rows, self.shape.cols);
        if self.mismatch.is_none() && (i >= rows || j >= cols) {
            let shape = self.shape;
            return self.fail(
                "entry (index outside the matrix)",
                Shape::new(i + 1, j + 1),
                shape,
            );
        }
        let ei = DMatrix::from_fn(1, rows, |_, c| f64::from(u8::from(c == i)));
        let ej = DMatrix::from_fn(cols, 1, |r, _| f64::from(u8::from(r == j)));
        self.lmul(&ei).rmul(&ej)
    }

    /// `trace(M)` of a square expression, as a 1x1 expression (e.g. for `trace(C X) = 1`).
    pub fn trace(self) -> Self {
        if self.mismatch.is_none() && !self.shape.is_square() {
            let shape = self.shape;
            return self.fail(
                "trace (of a non-square matrix)",
                Shape::square(shape.rows),
                shape,
            );
        }
        let n = self.shape.rows;
        (0..n)
            .fold(Expr::zeros(1, 1), |acc, i| {
                acc.plus(self.clone().entry(i, i))
            })
            .keep_mismatch(self.mismatch)
    }

    fn keep_mismatch(mut self, m: Option<ShapeMismatch>) -> Self {
        if m.is_some() {
            self.mismatch = m;
        }
        self
    }

    /// `s * self`.
    pub fn scale(self, s: f64) -> Self {
        Self {
            shape: self.shape,
            constant: self.constant.map(|c| c * s),
            terms: self.terms.into_iter().map(|t| t.scale(s)).collect(),
            mismatch: self.mismatch,
        }
    }

    /// `self + other` (shapes must agree).
    pub fn plus(mut self, other: impl Into<Expr>) -> Self {
        let other = other.into();
        if self.mismatch.is_some() {
            return self;
        }
        if other.mismatch.is_some() {
            return other;
        }
        if self.shape != other.shape {
            let shape = self.shape;
            return self.fail("addition", shape, other.shape);
        }
        self.constant = match (self.constant, other.constant) {
            (Some(a), Some(b)) => Some(a + b),
            (a, b) => a.or(b),
        };
        self.terms.extend(other.terms);
        self
    }

    /// `self - other` (shapes must agree).
    pub fn minus(self, other: impl Into<Expr>) -> Self {
        self.plus(other.into().scale(-1.0))
    }

    fn fail(mut self, op: &'static str, expected: Shape, got: Shape) -> Self {
        self.mismatch = Some(ShapeMismatch { op, expected, got });
        self
    }

    /// Places `self` at `(row, col)` of a zero matrix of shape `total` (for block matrices;
    /// the caller has checked that it fits).
    pub(crate) fn embed(self, total: Shape, row: usize, col: usize) -> Self {
        let own = self.shape;
        Self {
            shape: total,
            constant: self.constant.map(|c| embed_matrix(&c, total, row, col)),
            terms: self
                .terms
                .into_iter()
                .map(|t| t.embed(own, total, row, col))
                .collect(),
            mismatch: self.mismatch,
        }
    }

    #[cfg(test)]
    pub(crate) fn mismatch(&self) -> Option<&ShapeMismatch> {
        self.mismatch.as_ref()
    }

    /// The dimension error of the first mismatch, if any, attributed to `lmi` / `block`.
    pub(crate) fn check_shape(&self, lmi: &str, block: &str) -> Result<(), LmiError> {
        match &self.mismatch {
            None => Ok(()),
            Some(m) => Err(LmiError::Dimension {
                lmi: lmi.to_owned(),
                block: format!("{block}, in {}", m.op),
                expected: m.expected,
                got: m.got,
            }),
        }
    }

    /// The first non-finite number among the constants, if any, as a description.
    pub(crate) fn find_non_finite(&self) -> Option<&'static str> {
        let bad = |m: &DMatrix<f64>| m.iter().any(|v| !v.is_finite());
        if self.constant.as_ref().is_some_and(bad) {
            return Some("the constant term");
        }
        for t in &self.terms {
            let found = match t {
                Term::Product {
                    coef, left, right, ..
                } => {
                    !coef.is_finite()
                        || left.as_ref().is_some_and(bad)
                        || right.as_ref().is_some_and(bad)
                }
                Term::Scaled { matrix, .. } => bad(matrix),
            };
            if found {
                return Some("a coefficient of a variable");
            }
        }
        None
    }

    /// Checks that every variable belongs to `vars`.
    pub(crate) fn check_vars(&self, vars: &VarTable) -> Result<(), LmiError> {
        self.terms
            .iter()
            .try_for_each(|t| vars.get(t.var()).map(|_| ()))
    }

    /// Value of the expression when the variables take the values of `x`, computed from the
    /// terms directly (independent of [`Affine`], which feeds the solver).
    pub(crate) fn eval(&self, vars: &VarTable, x: &[f64]) -> Result<DMatrix<f64>, LmiError> {
        self.check_shape("expression", "evaluation")?;
        let mut out = self
            .constant
            .clone()
            .unwrap_or_else(|| DMatrix::zeros(self.shape.rows, self.shape.cols));
        for t in &self.terms {
            let info = vars.get(t.var())?;
            let value = info.value(x);
            match t {
                Term::Product {
                    coef,
                    left,
                    transposed,
                    right,
                    ..
                } => {
                    let mut m = if *transposed {
                        value.transpose()
                    } else {
                        value
                    };
                    if let Some(l) = left {
                        m = l * m;
                    }
                    if let Some(r) = right {
                        m *= r;
                    }
                    out += m * *coef;
                }
                Term::Scaled { matrix, .. } => out += matrix * value[(0, 0)],
            }
        }
        Ok(out)
    }

    /// The expression as `M0 + sum_p x_p M_p` over the problem's parameters.
    pub(crate) fn compile(&self, vars: &VarTable) -> Result<Affine, LmiError> {
        let (rows, cols) = (self.shape.rows, self.shape.cols);
        let mut coefs: BTreeMap<usize, DMatrix<f64>> = BTreeMap::new();
        for t in &self.terms {
            let info = vars.get(t.var())?;
            match t {
                Term::Product {
                    coef,
                    left,
                    transposed,
                    right,
                    ..
                } => {
                    for (p, &(i, j)) in info.entries.iter().enumerate() {
                        let acc = coefs
                            .entry(info.offset + p)
                            .or_insert_with(|| DMatrix::zeros(rows, cols));
                        // E = e_i e_j' (+ e_j e_i' when mirrored); op(E) swaps the pair.
                        let (a, b) = if *transposed { (j, i) } else { (i, j) };
                        add_outer(acc, *coef, left.as_ref(), a, right.as_ref(), b);
                        if info.mirrored() && i != j {
                            add_outer(acc, *coef, left.as_ref(), b, right.as_ref(), a);
                        }
                    }
                }
                Term::Scaled { matrix, .. } => {
                    let acc = coefs
                        .entry(info.offset)
                        .or_insert_with(|| DMatrix::zeros(rows, cols));
                    *acc += matrix;
                }
            }
        }
        Ok(Affine {
            shape: self.shape,
            constant: self
                .constant
                .clone()
                .unwrap_or_else(|| DMatrix::zeros(rows, cols)),
            coefs: coefs.into_iter().collect(),
        })
    }
}

/// `acc += coef * (L e_a) (e_b' R)`, with `None` meaning an identity.
fn add_outer(
    acc: &mut DMatrix<f64>,
    coef: f64,
    left: Option<&DMatrix<f64>>,
    a: usize,
    right: Option<&DMatrix<f64>>,
    b: usize,
) {
    let (rows, cols) = acc.shape();
    for r in 0..rows {
        let l = match left {
            Some(l) => l[(r, a)],
            None => f64::from(u8::from(r == a)),
        };
        if l == 0.0 {
            continue;
        }
        let lc = coef * l;
        match right {
            Some(rm) => {
                for c in 0..cols {
                    acc[(r, c)] += lc * rm[(b, c)];
                }
            }
            None => acc[(r, b)] += lc,
        }
    }
}

/// A compiled affine expression `M0 + sum_p x_p M_p` (sorted by parameter index).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Affine {
    pub(crate) shape: Shape,
    pub(crate) constant: DMatrix<f64>,
    pub(crate) coefs: Vec<(usize, DMatrix<f64>)>,
}

impl Affine {
    /// Largest absolute entry of the data (constant and coefficients).
    pub(crate) fn data_scale(&self) -> f64 {
        let max_abs = |m: &DMatrix<f64>| m.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        self.coefs
            .iter()
            .map(|(_, m)| max_abs(m))
            .fold(max_abs(&self.constant), f64::max)
    }

    /// Largest `|M - M'|` entry over the data and where it is, as (value, row, col).
    pub(crate) fn asymmetry(&self) -> (f64, usize, usize) {
        let mut worst = (0.0, 0, 0);
        let mut visit = |m: &DMatrix<f64>| {
            for j in 0..m.ncols() {
                for i in 0..j {
                    let d = (m[(i, j)] - m[(j, i)]).abs();
                    if d > worst.0 {
                        worst = (d, i, j);
                    }
                }
            }
        };
        visit(&self.constant);
        for (_, m) in &self.coefs {
            visit(m);
        }
        worst
    }
}

impl From<Scalar> for Expr {
    fn from(v: Scalar) -> Self {
        Expr::from(v.0)
    }
}

impl From<Sym> for Expr {
    fn from(v: Sym) -> Self {
        Expr::from(v.0)
    }
}

impl From<Mat> for Expr {
    fn from(v: Mat) -> Self {
        Expr::from(v.0)
    }
}

impl From<VarRef> for Expr {
    fn from(var: VarRef) -> Self {
        Self {
            shape: var.shape(),
            constant: None,
            terms: vec![Term::Product {
                coef: 1.0,
                left: None,
                var,
                transposed: false,
                right: None,
            }],
            mismatch: None,
        }
    }
}

impl<R: Dim, C: Dim, S: Storage<f64, R, C>> From<&Matrix<f64, R, C, S>> for Expr {
    fn from(m: &Matrix<f64, R, C, S>) -> Self {
        Expr::constant(m)
    }
}

impl From<DMatrix<f64>> for Expr {
    fn from(m: DMatrix<f64>) -> Self {
        Self {
            shape: Shape::new(m.nrows(), m.ncols()),
            constant: Some(m),
            terms: Vec::new(),
            mismatch: None,
        }
    }
}

impl Scalar {
    /// `x I_n`.
    pub fn eye(self, n: usize) -> Expr {
        self * &DMatrix::<f64>::identity(n, n)
    }

    /// `x M` for a constant M.
    pub fn times(self, m: &impl ConstMatrix) -> Expr {
        let matrix = m.to_dmatrix();
        Expr {
            shape: Shape::new(matrix.nrows(), matrix.ncols()),
            constant: None,
            terms: vec![Term::Scaled {
                var: self.0,
                matrix,
            }],
            mismatch: None,
        }
    }

    /// The scalar variable as a 1x1 expression.
    pub fn expr(self) -> Expr {
        self.into()
    }
}

impl Sym {
    /// The symmetric variable as an n x n expression.
    pub fn expr(self) -> Expr {
        self.into()
    }
}

impl Mat {
    /// The general (or patterned) variable as a rows x cols expression.
    pub fn expr(self) -> Expr {
        self.into()
    }

    /// The transpose `X'` as an expression.
    pub fn t(self) -> Expr {
        Expr::from(self).t()
    }
}

/// `x * M` and `M * x` for a scalar variable: the scaled matrix.
impl<R: Dim, C: Dim, S: Storage<f64, R, C>> Mul<&Matrix<f64, R, C, S>> for Scalar {
    type Output = Expr;
    fn mul(self, m: &Matrix<f64, R, C, S>) -> Expr {
        self.times(m)
    }
}

impl<R: Dim, C: Dim, S: Storage<f64, R, C>> Mul<Scalar> for &Matrix<f64, R, C, S> {
    type Output = Expr;
    fn mul(self, x: Scalar) -> Expr {
        x.times(self)
    }
}

/// Operators for every expression-like type: `+`, `-` with anything that converts into an
/// [`Expr`] (expressions, variables, constant matrices), unary `-`, `* f64`, `f64 *`,
/// `* &matrix` (right multiplication) and `&matrix *` (left multiplication; not for
/// [`Scalar`], where it means scaling).
macro_rules! expr_ops {
    ($($t:ty),*) => {$(
        impl<T: Into<Expr>> Add<T> for $t {
            type Output = Expr;
            fn add(self, rhs: T) -> Expr {
                Expr::from(self).plus(rhs)
            }
        }

        impl<T: Into<Expr>> Sub<T> for $t {
            type Output = Expr;
            fn sub(self, rhs: T) -> Expr {
                Expr::from(self).minus(rhs)
            }
        }

        impl Neg for $t {
            type Output = Expr;
            fn neg(self) -> Expr {
                Expr::from(self).scale(-1.0)
            }
        }

        impl Mul<f64> for $t {
            type Output = Expr;
            fn mul(self, s: f64) -> Expr {
                Expr::from(self).scale(s)
            }
        }

        impl Mul<$t> for f64 {
            type Output = Expr;
            fn mul(self, e: $t) -> Expr {
                Expr::from(e).scale(self)
            }
        }

        impl<R: Dim, C: Dim, S: Storage<f64, R, C>> Add<$t> for &Matrix<f64, R, C, S> {
            type Output = Expr;
            fn add(self, rhs: $t) -> Expr {
                Expr::constant(self).plus(rhs)
            }
        }

        impl<R: Dim, C: Dim, S: Storage<f64, R, C>> Sub<$t> for &Matrix<f64, R, C, S> {
            type Output = Expr;
            fn sub(self, rhs: $t) -> Expr {
                Expr::constant(self).minus(rhs)
            }
        }
    )*};
}

macro_rules! matrix_product_ops {
    ($($t:ty),*) => {$(
        impl<R: Dim, C: Dim, S: Storage<f64, R, C>> Mul<&Matrix<f64, R, C, S>> for $t {
            type Output = Expr;
            fn mul(self, m: &Matrix<f64, R, C, S>) -> Expr {
                Expr::from(self).rmul(m)
            }
        }

        impl<R: Dim, C: Dim, S: Storage<f64, R, C>> Mul<$t> for &Matrix<f64, R, C, S> {
            type Output = Expr;
            fn mul(self, e: $t) -> Expr {
                Expr::from(e).lmul(self)
            }
        }
    )*};
}

expr_ops!(Expr, Scalar, Sym, Mat);
matrix_product_ops!(Expr, Sym, Mat);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lmi::var::{Structure, VarInfo};

    fn table() -> (VarTable, Sym, Mat, Scalar) {
        let mut t = VarTable {
            problem: 7,
            problem_name: "t".into(),
            vars: Vec::new(),
            n_params: 0,
        };
        let p = Sym(t.add(VarInfo::new("P".into(), 2, 2, Structure::Symmetric)));
        let k = Mat(t.add(VarInfo::new("K".into(), 1, 2, Structure::Full)));
        let g = Scalar(t.add(VarInfo::new("g".into(), 1, 1, Structure::Full)));
        (t, p, k, g)
    }

    /// The compiled form (which feeds the solver) and the direct evaluation agree on a
    /// random-ish point for an expression that uses every kind of term.
    #[test]
    #[allow(non_snake_case)]
    fn compiled_form_matches_direct_evaluation() {
        let (t, P, K, g) = table();
        let A = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -0.5, 0.3]);
        let B = DMatrix::from_row_slice(2, 1, &[0.7, -1.1]);
        let C = DMatrix::from_row_slice(2, 2, &[0.2, 0.0, 1.0, 4.0]);
        let e = (&A * P * &C + (&B * K).t().t() - 3.0 * (&B * K * &A).he() + g.eye(2) - &A)
            .t()
            .rmul(&C);
        let x: Vec<f64> = (0..t.n_params).map(|i| 0.3 * i as f64 - 0.7).collect();
        let direct = e.eval(&t, &x).unwrap();
        let aff = e.compile(&t).unwrap();
        let mut via = aff.constant.clone();
        for (p, m) in &aff.coefs {
            via += m * x[*p];
        }
        assert!((direct - via).abs().max() < 1e-12);
    }

    #[test]
    #[allow(non_snake_case)]
    fn stacking_places_the_parts() {
        let (t, P, K, g) = table();
        let A = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 3.0, 4.0]);
        let top = Expr::hstack([Expr::from(P), Expr::constant(&A)]); // 2x4
        let e = Expr::vstack([
            top,
            Expr::hstack([Expr::from(K), g.times(&DMatrix::from_element(1, 2, 1.0))]),
        ]);
        assert_eq!(e.shape(), Shape::new(3, 4));
        let x: Vec<f64> = (0..t.n_params).map(|i| 1.0 + i as f64).collect();
        let v = e.eval(&t, &x).unwrap();
        // P = [[1, 2], [2, 3]], K = [4, 5], g = 6
        #[rustfmt::skip]
        let expected = DMatrix::from_row_slice(3, 4, &[
            1.0, 2.0, 1.0, 2.0,
            2.0, 3.0, 3.0, 4.0,
            4.0, 5.0, 6.0, 6.0,
        ]);
        assert_eq!(v, expected);
        let bad = Expr::hstack([Expr::from(P), Expr::from(K)]);
        assert_eq!(bad.mismatch().unwrap().op, "hstack");
        let aff = e.compile(&t).unwrap();
        let mut via = aff.constant.clone();
        for (p, m) in &aff.coefs {
            via += m * x[*p];
        }
        assert_eq!(via, expected);
    }

    #[test]
    fn shape_mismatch_is_remembered_not_panicked() {
        let (_, p, k, _) = table();
        let e = Expr::from(p) + k; // 2x2 + 1x2
        let m = e.mismatch().unwrap();
        assert_eq!(m.expected, Shape::new(2, 2));
        assert_eq!(m.got, Shape::new(1, 2));
        assert_eq!(m.op, "addition");
    }
}
