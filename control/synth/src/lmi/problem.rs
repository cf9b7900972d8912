//! A semidefinite programme written as named LMIs in matrix variables.

use std::collections::BTreeMap;
use std::ops::{Add, Mul, Neg, Sub};
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::DMatrix;

use super::blocks::{BlockLayout, SymBlocks};
use super::error::{LmiError, Shape};
use super::expr::{Affine, ConstMatrix, Expr};
use super::var::{Mat, Scalar, Structure, Sym, VarInfo, VarTable};

static NEXT_PROBLEM_ID: AtomicU64 = AtomicU64::new(1);

/// The sign requirement of a matrix inequality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Sense {
    /// `M > 0` (imposed as `M >= eps I`, see [`SolverSettings::strict_margin`](super::SolverSettings::strict_margin)).
    PositiveDefinite,
    /// `M < 0`.
    NegativeDefinite,
    /// `M >= 0`.
    PositiveSemidefinite,
    /// `M <= 0`.
    NegativeSemidefinite,
}

impl Sense {
    /// +1 for `> 0` / `>= 0`, -1 for `< 0` / `<= 0`.
    pub(crate) fn sign(self) -> f64 {
        match self {
            Sense::PositiveDefinite | Sense::PositiveSemidefinite => 1.0,
            Sense::NegativeDefinite | Sense::NegativeSemidefinite => -1.0,
        }
    }

    /// Whether the inequality is strict (`> 0`, `< 0`), imposed with the margin
    /// `strict_margin * scale` of [`SolverSettings`](super::SolverSettings).
    pub fn is_strict(self) -> bool {
        matches!(self, Sense::PositiveDefinite | Sense::NegativeDefinite)
    }
}

/// What a constraint asks of its expression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ConstraintKind {
    /// A matrix inequality on a symmetric matrix.
    Lmi(Sense),
    /// Every entry equals zero (`lhs - rhs = 0`).
    Equality,
    /// Every entry is non-negative.
    NonNegative,
}

/// Index of a constraint in its problem (in the order added).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ConstraintId(pub usize);

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Constraint {
    pub(crate) name: String,
    pub(crate) kind: ConstraintKind,
    /// The constrained matrix (for `Equality`: `lhs - rhs`), kept for the independent check.
    pub(crate) expr: Expr,
    pub(crate) affine: Affine,
    pub(crate) layout: Option<BlockLayout>,
    /// Largest absolute entry of the data.
    pub(crate) data_scale: f64,
}

/// A linear objective: a sum of weighted scalar expressions and traces.
#[derive(Debug, Clone, Default)]
pub struct Objective {
    parts: Vec<(f64, ObjectivePart)>,
}

#[derive(Debug, Clone)]
enum ObjectivePart {
    /// A 1x1 expression.
    Entry(Expr),
    /// `trace(W E)` (`W = I` when `None`).
    Trace(Option<DMatrix<f64>>, Expr),
}

impl Objective {
    /// A 1x1 expression, e.g. `gamma`.
    pub fn scalar(e: impl Into<Expr>) -> Self {
        Self {
            parts: vec![(1.0, ObjectivePart::Entry(e.into()))],
        }
    }

    /// `trace(E)` of a square expression.
    pub fn trace(e: impl Into<Expr>) -> Self {
        Self {
            parts: vec![(1.0, ObjectivePart::Trace(None, e.into()))],
        }
    }

    /// `trace(W E)`, e.g. the CCL objective `trace(X_k Y) + trace(Y_k X)`.
    pub fn trace_with(weight: &impl ConstMatrix, e: impl Into<Expr>) -> Self {
        Self {
            parts: vec![(
                1.0,
                ObjectivePart::Trace(Some(weight.to_dmatrix()), e.into()),
            )],
        }
    }

    /// `c0 + sum_p c_p x_p` over the problem's parameters.
    pub(crate) fn compile(&self, vars: &VarTable) -> Result<Linear, LmiError> {
        let mut out = Linear::default();
        for (k, (w, part)) in self.parts.iter().enumerate() {
            let name = format!("objective term {k}");
            let e = part.expr();
            e.check_shape("objective", &name)?;
            e.check_vars(vars)?;
            if e.find_non_finite().is_some() || !w.is_finite() {
                return Err(LmiError::NonFinite { at: name });
            }
            part.check(&name)?;
            let aff = e.compile(vars)?;
            out.constant += w * part.apply(&aff.constant);
            for (p, m) in &aff.coefs {
                *out.coefs.entry(*p).or_insert(0.0) += w * part.apply(m);
            }
        }
        Ok(out)
    }
}

impl ObjectivePart {
    fn expr(&self) -> &Expr {
        match self {
            ObjectivePart::Entry(e) | ObjectivePart::Trace(_, e) => e,
        }
    }

    /// Shape and finiteness of the functional against its expression.
    fn check(&self, name: &str) -> Result<(), LmiError> {
        let e = self.expr();
        let (what, expected) = match self {
            ObjectivePart::Entry(_) => ("a scalar objective", Shape::new(1, 1)),
            ObjectivePart::Trace(None, _) => ("trace", Shape::square(e.rows())),
            ObjectivePart::Trace(Some(w), _) => {
                if w.iter().any(|v| !v.is_finite()) {
                    return Err(LmiError::NonFinite {
                        at: format!("{name}: weight"),
                    });
                }
                ("trace(W E)", Shape::new(w.ncols(), w.nrows()))
            }
        };
        if e.shape() == expected {
            Ok(())
        } else {
            Err(LmiError::Dimension {
                lmi: "objective".into(),
                block: format!("{name} ({what})"),
                expected,
                got: e.shape(),
            })
        }
    }

    /// The functional applied to one coefficient matrix of the expression.
    fn apply(&self, m: &DMatrix<f64>) -> f64 {
        match self {
            ObjectivePart::Entry(_) => m[(0, 0)],
            ObjectivePart::Trace(None, _) => m.trace(),
            // trace(W M) = sum_ij W_ij M_ji
            ObjectivePart::Trace(Some(w), _) => w.component_mul(&m.transpose()).sum(),
        }
    }
}

impl Add for Objective {
    type Output = Objective;
    fn add(mut self, rhs: Objective) -> Objective {
        self.parts.extend(rhs.parts);
        self
    }
}

impl Sub for Objective {
    type Output = Objective;
    fn sub(self, rhs: Objective) -> Objective {
        self + rhs * -1.0
    }
}

impl Mul<f64> for Objective {
    type Output = Objective;
    fn mul(mut self, s: f64) -> Objective {
        for (w, _) in &mut self.parts {
            *w *= s;
        }
        self
    }
}

impl Neg for Objective {
    type Output = Objective;
    fn neg(self) -> Objective {
        self * -1.0
    }
}

impl From<Scalar> for Objective {
    fn from(x: Scalar) -> Self {
        Objective::scalar(x)
    }
}

impl From<Expr> for Objective {
    fn from(e: Expr) -> Self {
        Objective::scalar(e)
    }
}

/// A compiled linear functional.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Linear {
    pub(crate) coefs: BTreeMap<usize, f64>,
    pub(crate) constant: f64,
}

impl Linear {
    pub(crate) fn add(&mut self, other: &Linear) {
        self.constant += other.constant;
        for (p, c) in &other.coefs {
            *self.coefs.entry(*p).or_insert(0.0) += c;
        }
    }

    pub(crate) fn eval(&self, x: &[f64]) -> f64 {
        self.constant + self.coefs.iter().map(|(p, c)| c * x[*p]).sum::<f64>()
    }
}

/// The matrix of a matrix inequality, ready for [`Problem::lmi`]: made from an [`Expr`],
/// a variable, a constant matrix or [`SymBlocks`] through [`IntoLmi`].
#[derive(Debug, Clone)]
pub struct LmiMatrix {
    expr: Expr,
    layout: Option<BlockLayout>,
}

/// What can stand on the left of `< 0`, `> 0`, `<= 0`, `>= 0`: expressions, variables,
/// constant matrices, and [`SymBlocks`] (assembled under the constraint's name, so that
/// block errors name it).
pub trait IntoLmi {
    /// The matrix of the inequality, shape- and symmetry-checked; errors name constraint `name`.
    fn into_lmi(self, name: &str) -> Result<LmiMatrix, LmiError>;
}

impl<T: Into<Expr>> IntoLmi for T {
    fn into_lmi(self, _name: &str) -> Result<LmiMatrix, LmiError> {
        Ok(LmiMatrix {
            expr: self.into(),
            layout: None,
        })
    }
}

impl IntoLmi for SymBlocks {
    fn into_lmi(self, name: &str) -> Result<LmiMatrix, LmiError> {
        let (expr, layout) = self.assemble(name)?;
        Ok(LmiMatrix {
            expr,
            layout: Some(layout),
        })
    }
}

/// A semidefinite programme: variables, named constraints, a linear objective (or none:
/// a feasibility problem). Cheap to clone; clones share variable handles, so a base problem
/// can be cloned and extended (as [`ccl()`](crate::ccl()) does).
#[derive(Debug, Clone)]
pub struct Problem {
    pub(crate) vars: VarTable,
    pub(crate) constraints: Vec<Constraint>,
    pub(crate) objective: Linear,
}

impl Problem {
    /// An empty problem; `name` appears in errors.
    pub fn new(name: impl Into<String>) -> Self {
        Self {
            vars: VarTable {
                problem: NEXT_PROBLEM_ID.fetch_add(1, Ordering::Relaxed),
                problem_name: name.into(),
                vars: Vec::new(),
                n_params: 0,
            },
            constraints: Vec::new(),
            objective: Linear::default(),
        }
    }

    /// The problem's name, used in every error and report.
    pub fn name(&self) -> &str {
        &self.vars.problem_name
    }

    /// Number of scalar unknowns (columns of the solver's `x`).
    pub fn num_params(&self) -> usize {
        self.vars.n_params
    }

    /// Names of the constraints, in the order added.
    pub fn constraint_names(&self) -> impl Iterator<Item = &str> {
        self.constraints.iter().map(|c| c.name.as_str())
    }

    /// A scalar variable.
    pub fn scalar(&mut self, name: impl Into<String>) -> Scalar {
        Scalar(
            self.vars
                .add(VarInfo::new(name.into(), 1, 1, Structure::Full)),
        )
    }

    /// A symmetric n x n variable (n (n + 1) / 2 unknowns).
    pub fn sym(&mut self, name: impl Into<String>, n: usize) -> Sym {
        Sym(self
            .vars
            .add(VarInfo::new(name.into(), n, n, Structure::Symmetric)))
    }

    /// A diagonal n x n variable (n unknowns), e.g. a multiplier `psi I` of (D.18) with
    /// several channels.
    pub fn diag(&mut self, name: impl Into<String>, n: usize) -> Sym {
        Sym(self
            .vars
            .add(VarInfo::new(name.into(), n, n, Structure::Diagonal)))
    }

    /// A general rows x cols variable (e.g. a gain K).
    pub fn mat(&mut self, name: impl Into<String>, rows: usize, cols: usize) -> Mat {
        Mat(self
            .vars
            .add(VarInfo::new(name.into(), rows, cols, Structure::Full)))
    }

    /// A general variable whose entries are free where `free` is true and fixed at zero
    /// elsewhere (e.g. a decentralised gain).
    pub fn mat_pattern(&mut self, name: impl Into<String>, free: &DMatrix<bool>) -> Mat {
        Mat(self.vars.add(VarInfo::new(
            name.into(),
            free.nrows(),
            free.ncols(),
            Structure::Pattern(free.clone()),
        )))
    }

    /// `M > 0`.
    pub fn gt0(
        &mut self,
        name: impl Into<String>,
        m: impl IntoLmi,
    ) -> Result<ConstraintId, LmiError> {
        self.lmi(name, m, Sense::PositiveDefinite)
    }

    /// `M < 0`.
    pub fn lt0(
        &mut self,
        name: impl Into<String>,
        m: impl IntoLmi,
    ) -> Result<ConstraintId, LmiError> {
        self.lmi(name, m, Sense::NegativeDefinite)
    }

    /// `M >= 0`.
    pub fn ge0(
        &mut self,
        name: impl Into<String>,
        m: impl IntoLmi,
    ) -> Result<ConstraintId, LmiError> {
        self.lmi(name, m, Sense::PositiveSemidefinite)
    }

    /// `M <= 0`.
    pub fn le0(
        &mut self,
        name: impl Into<String>,
        m: impl IntoLmi,
    ) -> Result<ConstraintId, LmiError> {
        self.lmi(name, m, Sense::NegativeSemidefinite)
    }

    /// A matrix inequality on a square, symmetric matrix. Shapes, symmetry, finiteness and
    /// variable ownership are checked here; errors name the constraint and the block.
    pub fn lmi(
        &mut self,
        name: impl Into<String>,
        m: impl IntoLmi,
        sense: Sense,
    ) -> Result<ConstraintId, LmiError> {
        let name = name.into();
        let LmiMatrix { expr, layout } = m.into_lmi(&name)?;
        let whole = |layout: &Option<BlockLayout>| {
            if layout.is_some() {
                "assembled matrix"
            } else {
                "matrix"
            }
            .to_owned()
        };
        expr.check_shape(&name, &whole(&layout))?;
        if !expr.shape().is_square() {
            return Err(LmiError::Dimension {
                lmi: name,
                block: "matrix of an LMI (must be square)".into(),
                expected: Shape::square(expr.rows()),
                got: expr.shape(),
            });
        }
        let affine = self.compile_checked(&name, &expr, layout.as_ref())?;
        let (asym, i, j) = affine.asymmetry();
        let scale = affine.data_scale();
        if asym > 1e-12 * scale.max(1e-300) {
            let block = layout
                .as_ref()
                .map_or_else(|| format!("entry ({i},{j})"), |l| l.locate(i, j));
            return Err(LmiError::NotSymmetric {
                lmi: name,
                block,
                asymmetry: asym,
            });
        }
        self.push(name, ConstraintKind::Lmi(sense), expr, affine, layout)
    }

    /// `lhs = rhs`, entry by entry (upper triangle only when both sides are symmetric).
    pub fn equal(
        &mut self,
        name: impl Into<String>,
        lhs: impl Into<Expr>,
        rhs: impl Into<Expr>,
    ) -> Result<ConstraintId, LmiError> {
        let name = name.into();
        let expr = lhs.into().minus(rhs);
        expr.check_shape(&name, "lhs - rhs")?;
        let affine = self.compile_checked(&name, &expr, None)?;
        self.push(name, ConstraintKind::Equality, expr, affine, None)
    }

    /// Every entry of `e` is `>= 0` (e.g. `gamma >= 0`, or `Expr::scalar(10.0) - gamma`).
    pub fn nonneg(
        &mut self,
        name: impl Into<String>,
        e: impl Into<Expr>,
    ) -> Result<ConstraintId, LmiError> {
        let name = name.into();
        let expr = e.into();
        expr.check_shape(&name, "expression")?;
        let affine = self.compile_checked(&name, &expr, None)?;
        self.push(name, ConstraintKind::NonNegative, expr, affine, None)
    }

    /// Minimise a linear objective (replaces any previous one).
    pub fn minimize(&mut self, objective: impl Into<Objective>) -> Result<(), LmiError> {
        self.objective = objective.into().compile(&self.vars)?;
        Ok(())
    }

    /// Maximise a linear objective (replaces any previous one).
    pub fn maximize(&mut self, objective: impl Into<Objective>) -> Result<(), LmiError> {
        self.minimize(-objective.into())
    }

    /// Adds a term to the objective being minimised.
    pub fn add_objective(&mut self, objective: impl Into<Objective>) -> Result<(), LmiError> {
        let extra = objective.into().compile(&self.vars)?;
        self.objective.add(&extra);
        Ok(())
    }

    /// Drops the objective: a feasibility problem.
    pub fn clear_objective(&mut self) {
        self.objective = Linear::default();
    }

    fn compile_checked(
        &self,
        name: &str,
        expr: &Expr,
        layout: Option<&BlockLayout>,
    ) -> Result<Affine, LmiError> {
        expr.check_vars(&self.vars)?;
        if let Some(at) = expr.find_non_finite() {
            return Err(LmiError::NonFinite {
                at: format!("`{name}`: {at}"),
            });
        }
        let affine = expr.compile(&self.vars)?;
        // Finite factors can still overflow when multiplied out.
        let bad = |m: &DMatrix<f64>| m.iter().position(|v| !v.is_finite());
        let found = std::iter::once(&affine.constant)
            .chain(affine.coefs.iter().map(|(_, m)| m))
            .find_map(|m| bad(m).map(|k| (k % m.nrows(), k / m.nrows())));
        if let Some((i, j)) = found {
            let block = layout.map_or_else(|| format!("entry ({i},{j})"), |l| l.locate(i, j));
            return Err(LmiError::NonFinite {
                at: format!("`{name}`, {block}"),
            });
        }
        Ok(affine)
    }

    fn push(
        &mut self,
        name: String,
        kind: ConstraintKind,
        expr: Expr,
        affine: Affine,
        layout: Option<BlockLayout>,
    ) -> Result<ConstraintId, LmiError> {
        let data_scale = affine.data_scale();
        self.constraints.push(Constraint {
            name,
            kind,
            expr,
            affine,
            layout,
            data_scale,
        });
        Ok(ConstraintId(self.constraints.len() - 1))
    }
}
