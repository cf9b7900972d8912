//! The H2 model-reference dynamic output-feedback controller of Appendix B at run time.
//!
//! The offline design (eha-synth, (B.2)-(B.4)) treats the reference model as part of the
//! generalised plant, so at run time the controller carries both blocks:
//!
//! ```text
//! reference model   xr(k+1) = Ar xr(k) + Br r(k),   yr(k) = Cr xr(k)     (Dr = 0)   (B.2)
//! measurement       e2(k)   = yr(k) - y(k)
//! controller        xk(k+1) = Ak xk(k) + Bk e2(k),  u(k) = Ck xk(k) + Dk e2(k)      (B.3)
//! ```
//!
//! One tick: yr and e2 from the states of tick k, u, then both states advance. This is the
//! order of the closed loop (B.4) and of [`crate::analysis::simulate`], so a run reproduces it.
//!
//! - Start: on the first `step` after [`H2Controller::new`] or `reset`, xr is set to the
//!   steady state of the reference model for that tick's r, `xr = (I - Ar)^-1 Br r`, so a run
//!   that starts at rest is at rest; xk = 0.
//! - Bumpless switch: xr is set to the same steady state of the current r (yr = DC gain * r:
//!   the reference model is taken to have settled, which keeps e2 = yr - y at the tracking
//!   error the outgoing controller left rather than at a transient of a model that starts from
//!   rest), and xk gets the minimum-norm correction that makes `Ck xk + Dk e2 = u_now`.
//! - Missing samples: on a non-finite measurement the last valid one is held; before any valid
//!   one the estimator's position is used, and failing that yr (e2 = 0). A non-finite reference
//!   is replaced by the last finite one (0 before any), so neither state is ever poisoned.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::{ControlInput, Controller};
use crate::model::design::spectral_radius;

/// Largest order of either block (as `eha_config`'s `MAX_H2_ORDER`; full order for the EHA
/// with a first-order reference model is 4).
pub const MAX_H2_ORDER: usize = 8;

/// `I - Ar` counts as singular below this smallest singular value, relative to
/// `max(1, |Ar|_2)`: a pole within 1e-9 of z = 1 is a time constant of 1e9 periods.
const STEADY_STATE_TOLERANCE: f64 = 1e-9;

/// Which block an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum H2Block {
    /// The reference model (Ar, Br, Cr, Dr) of (B.2), whose output yr the plant is to follow.
    ReferenceModel,
    /// The dynamic output-feedback controller (Ak, Bk, Ck, Dk) of (B.3).
    Controller,
    /// A block checked by [`SisoStateSpace::from_rows`] before it has a role (see
    /// [`H2Error::in_block`]).
    StateSpace,
}

impl std::fmt::Display for H2Block {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            H2Block::ReferenceModel => "reference_model",
            H2Block::Controller => "controller",
            H2Block::StateSpace => "state_space",
        })
    }
}

/// Why an H2 controller cannot be built; names the block, the matrix, the entry, the value
/// and what is accepted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum H2Error {
    #[error("{block}.{matrix} has {found} rows: expected {expected} ({reason})")]
    /// A matrix has the wrong number of rows.
    Rows {
        /// Block the matrix belongs to.
        block: H2Block,
        /// Matrix name within the block (`"a"`, `"b"`, `"c"` or `"d"`).
        matrix: &'static str,
        /// Number of rows given.
        found: usize,
        /// Number of rows required.
        expected: usize,
        /// Why that number, e.g. "one row per state, one input".
        reason: &'static str,
    },
    #[error("{block}.{matrix}[{row}] has {found} entries: expected {expected} ({reason})")]
    /// A row of a matrix has the wrong number of entries.
    Columns {
        /// Block the matrix belongs to.
        block: H2Block,
        /// Matrix name within the block (`"a"`, `"b"`, `"c"` or `"d"`).
        matrix: &'static str,
        /// Index (from 0) of the offending row.
        row: usize,
        /// Number of entries in that row.
        found: usize,
        /// Number of entries required (the number of columns).
        expected: usize,
        /// Why that number, e.g. "a is square".
        reason: &'static str,
    },
    #[error("{block}.{matrix}[{row}][{col}] = {value}: expected a finite number")]
    /// A matrix entry is NaN or infinite.
    NonFinite {
        /// Block the matrix belongs to.
        block: H2Block,
        /// Matrix name within the block (`"a"`, `"b"`, `"c"` or `"d"`).
        matrix: &'static str,
        /// Row index (from 0) of the entry.
        row: usize,
        /// Column index (from 0) of the entry.
        col: usize,
        /// The offending value.
        value: f64,
    },
    #[error("{block}.a is of order {order}: expected an order from {min} to {max}")]
    /// The block's order (number of states, the size of its `a`) is out of range.
    Order {
        /// Block whose order is wrong.
        block: H2Block,
        /// Order given.
        order: usize,
        /// Smallest order accepted (1 for the reference model, 0, a static gain, for the
        /// controller).
        min: usize,
        /// Largest order accepted ([`MAX_H2_ORDER`]).
        max: usize,
    },
    #[error(
        "reference_model.d[0][0] = {value}: expected 0 (yr(k) must follow from the model \
         state alone, Dr = 0)"
    )]
    /// The reference model has a nonzero feedthrough Dr, which the law does not allow.
    ReferenceFeedthrough {
        /// The Dr given (must be 0).
        value: f64,
    },
    #[error(
        "reference_model.a: smallest singular value of I - a is {sigma_min:e}: expected at \
         least {tolerance:e} (I - Ar invertible, no pole at z = 1), for the steady-state \
         initialisation xr = (I - Ar)^-1 Br r"
    )]
    /// `I - Ar` is (numerically) singular: the reference model has a pole at or near z = 1,
    /// so its steady state `xr = (I - Ar)^-1 Br r` does not exist.
    ReferenceSteadyState {
        /// Smallest singular value of `I - Ar` (dimensionless).
        sigma_min: f64,
        /// Smallest value accepted, `1e-9 max(1, |Ar|_2)`.
        tolerance: f64,
    },
    #[error(
        "reference_model.a has spectral radius {spectral_radius}: expected < 1 (a Schur \
         stable reference model, whose steady state exists)"
    )]
    /// The reference model is not Schur stable.
    ReferenceUnstable {
        /// Largest eigenvalue modulus of Ar (must be below 1).
        spectral_radius: f64,
    },
}

impl H2Error {
    /// The same error attributed to `block` (for errors of [`SisoStateSpace::from_rows`],
    /// which does not know the role of the block it checks).
    pub fn in_block(mut self, role: H2Block) -> Self {
        match &mut self {
            H2Error::Rows { block, .. }
            | H2Error::Columns { block, .. }
            | H2Error::NonFinite { block, .. }
            | H2Error::Order { block, .. } => *block = role,
            _ => {}
        }
        self
    }
}

/// A SISO discrete state-space block `x+ = A x + B v`, `z = C x + D v`, of order 0 to
/// [`MAX_H2_ORDER`]; matrices given as rows (as in the config's TOML).
#[derive(Debug, Clone, PartialEq)]
pub struct SisoStateSpace {
    a: DMatrix<f64>,
    b: DVector<f64>,
    /// The single row of C, stored as a column.
    c: DVector<f64>,
    d: f64,
}

/// Checks that `rows` is `expected` rows of `width` finite entries.
fn check_rows(
    matrix: &'static str,
    rows: &[Vec<f64>],
    expected: usize,
    width: usize,
    reason: &'static str,
) -> Result<(), H2Error> {
    let block = H2Block::StateSpace;
    if rows.len() != expected {
        return Err(H2Error::Rows {
            block,
            matrix,
            found: rows.len(),
            expected,
            reason,
        });
    }
    for (row, entries) in rows.iter().enumerate() {
        if entries.len() != width {
            return Err(H2Error::Columns {
                block,
                matrix,
                row,
                found: entries.len(),
                expected: width,
                reason,
            });
        }
        if let Some((col, &value)) = entries.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(H2Error::NonFinite {
                block,
                matrix,
                row,
                col,
                value,
            });
        }
    }
    Ok(())
}

impl SisoStateSpace {
    /// A is n x n (n = its number of rows, at most [`MAX_H2_ORDER`]), B n x 1, C 1 x n, D 1 x 1,
    /// every entry finite. For n = 0 (a static gain) `a` and `b` are empty and `c` is empty
    /// or one empty row. Errors name the block as `state_space`: see [`H2Error::in_block`].
    pub fn from_rows(
        a: &[Vec<f64>],
        b: &[Vec<f64>],
        c: &[Vec<f64>],
        d: &[Vec<f64>],
    ) -> Result<Self, H2Error> {
        let n = a.len();
        if n > MAX_H2_ORDER {
            return Err(H2Error::Order {
                block: H2Block::StateSpace,
                order: n,
                min: 0,
                max: MAX_H2_ORDER,
            });
        }
        check_rows("a", a, n, n, "a is square")?;
        check_rows("b", b, n, 1, "one row per state, one input")?;
        if !(n == 0 && c.is_empty()) {
            check_rows("c", c, 1, n, "one output, one column per state")?;
        }
        check_rows("d", d, 1, 1, "one output, one input")?;
        Ok(Self {
            a: DMatrix::from_fn(n, n, |i, j| a[i][j]),
            b: DVector::from_fn(n, |i, _| b[i][0]),
            c: DVector::from_fn(n, |j, _| c[0][j]),
            d: d[0][0],
        })
    }

    /// Number of states n.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }
    /// State matrix A (n x n).
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    /// Input column B (n x 1).
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }
    /// The row C, as a column vector.
    pub fn c(&self) -> &DVector<f64> {
        &self.c
    }
    /// Feedthrough D from the input v to the output z (a scalar).
    pub fn d(&self) -> f64 {
        self.d
    }

    /// `x <- A x + B v`, through the preallocated `scratch` (same length as x).
    fn advance(&self, x: &mut DVector<f64>, scratch: &mut DVector<f64>, v: f64) {
        scratch.gemv(1.0, &self.a, x, 0.0);
        scratch.axpy(v, &self.b, 1.0);
        std::mem::swap(x, scratch);
    }
}

/// The run-time H2 model-reference controller: reference model (B.2) plus (B.3).
#[derive(Debug, Clone)]
pub struct H2Controller {
    reference: SisoStateSpace,
    controller: SisoStateSpace,
    /// `(I - Ar)^-1 Br`: the reference model's steady state per unit r.
    xr_per_r: DVector<f64>,
    /// `Cr (I - Ar)^-1 Br`.
    dc_gain: f64,
    /// `|Ck|^2`, for the minimum-norm bumpless correction.
    ck_norm2: f64,
    xr: DVector<f64>,
    xk: DVector<f64>,
    xr_scratch: DVector<f64>,
    xk_scratch: DVector<f64>,
    /// yr of the last step (or the one prepared by `init_bumpless`).
    yr: f64,
    /// False until the first step after construction or reset.
    started: bool,
    y_hold: Option<f64>,
    r_hold: Option<f64>,
}

impl H2Controller {
    /// Both blocks as given by [`SisoStateSpace::from_rows`]; the reference model must have
    /// order >= 1, Dr = 0, be Schur stable and have `I - Ar` invertible. Everything the loop
    /// needs is allocated here.
    pub fn new(
        reference_model: SisoStateSpace,
        controller: SisoStateSpace,
    ) -> Result<Self, H2Error> {
        let nr = reference_model.order();
        for (block, order, min) in [
            (H2Block::ReferenceModel, nr, 1),
            (H2Block::Controller, controller.order(), 0),
        ] {
            if !(min..=MAX_H2_ORDER).contains(&order) {
                return Err(H2Error::Order {
                    block,
                    order,
                    min,
                    max: MAX_H2_ORDER,
                });
            }
        }
        if reference_model.d != 0.0 {
            return Err(H2Error::ReferenceFeedthrough {
                value: reference_model.d,
            });
        }
        let ar = &reference_model.a;
        let rho = spectral_radius(ar).unwrap_or(f64::NAN);
        if rho.is_nan() || rho >= 1.0 {
            return Err(H2Error::ReferenceUnstable {
                spectral_radius: rho,
            });
        }
        let i_minus_ar = DMatrix::identity(nr, nr) - ar;
        let sigma = i_minus_ar.clone().singular_values();
        let sigma_min = sigma.min();
        let tolerance = STEADY_STATE_TOLERANCE * ar.clone().singular_values().max().max(1.0);
        let xr_per_r = i_minus_ar.lu().solve(&reference_model.b);
        let xr_per_r = match xr_per_r {
            Some(v) if sigma_min >= tolerance && v.iter().all(|x| x.is_finite()) => v,
            _ => {
                return Err(H2Error::ReferenceSteadyState {
                    sigma_min,
                    tolerance,
                });
            }
        };
        let dc_gain = reference_model.c.dot(&xr_per_r);
        let nk = controller.order();
        Ok(Self {
            ck_norm2: controller.c.norm_squared(),
            reference: reference_model,
            controller,
            xr_per_r,
            dc_gain,
            xr: DVector::zeros(nr),
            xk: DVector::zeros(nk),
            xr_scratch: DVector::zeros(nr),
            xk_scratch: DVector::zeros(nk),
            yr: 0.0,
            started: false,
            y_hold: None,
            r_hold: None,
        })
    }

    /// yr of the last step (after `init_bumpless`: the yr the next step will use); 0 before.
    pub fn reference_output(&self) -> f64 {
        self.yr
    }

    /// DC gain `Cr (I - Ar)^-1 Br` of the reference model (yr / r at rest).
    pub fn reference_dc_gain(&self) -> f64 {
        self.dc_gain
    }

    /// Controller state xk (B.3).
    pub fn controller_state(&self) -> &DVector<f64> {
        &self.xk
    }

    /// Reference-model state xr.
    pub fn reference_state(&self) -> &DVector<f64> {
        &self.xr
    }

    /// This tick's reference: the sample, else the last finite one, else 0.
    fn reference_value(&mut self, input: &ControlInput) -> f64 {
        if input.reference.r.is_finite() {
            self.r_hold = Some(input.reference.r);
        }
        self.r_hold.unwrap_or(0.0)
    }

    /// Measurement for this tick: the sample, else the last valid one, else the estimate,
    /// else `yr` (no error seen).
    fn measurement(&mut self, input: &ControlInput, yr: f64) -> f64 {
        if input.measured.is_finite() {
            self.y_hold = Some(input.measured);
        }
        match self.y_hold {
            Some(y) => y,
            None if input.estimate.x.is_finite() => input.estimate.x,
            None => yr,
        }
    }

    /// `xr = (I - Ar)^-1 Br r`.
    fn settle_reference(&mut self, r: f64) {
        for (x, g) in self.xr.iter_mut().zip(self.xr_per_r.iter()) {
            *x = g * r;
        }
    }

    /// `Ck xk + Dk e2` (B.3).
    fn output(&self, e2: f64) -> f64 {
        self.controller.c.dot(&self.xk) + self.controller.d * e2
    }
}

impl Controller for H2Controller {
    fn name(&self) -> &'static str {
        "h2"
    }

    fn step(&mut self, input: &ControlInput) -> f64 {
        let r = self.reference_value(input);
        if !self.started {
            self.settle_reference(r);
            self.started = true;
        }
        let yr = self.reference.c.dot(&self.xr); // Dr = 0
        let e2 = yr - self.measurement(input, yr);
        let u = self.output(e2);
        self.controller
            .advance(&mut self.xk, &mut self.xk_scratch, e2);
        self.reference
            .advance(&mut self.xr, &mut self.xr_scratch, r);
        self.yr = yr;
        u
    }

    fn reset(&mut self) {
        self.xr.fill(0.0);
        self.xk.fill(0.0);
        self.yr = 0.0;
        self.started = false;
        self.y_hold = None;
        self.r_hold = None;
    }

    /// xr to the steady state of this tick's r (see the module documentation), and the
    /// minimum-norm change of xk, `xk += Ck' (u_now - Ck xk - Dk e2) / |Ck|^2`, so that the
    /// next `step(input)` returns `u_now`. With Ck = 0 (or order 0) xk cannot change u and
    /// is left as it is; so is it for a non-finite `u_now`.
    fn init_bumpless(&mut self, input: &ControlInput, u_now: f64) {
        let r = self.reference_value(input);
        self.settle_reference(r);
        self.started = true;
        let yr = self.reference.c.dot(&self.xr);
        self.yr = yr;
        let e2 = yr - self.measurement(input, yr);
        let shortfall = u_now - self.output(e2);
        let scale = shortfall / self.ck_norm2;
        if self.ck_norm2 > 0.0 && scale.is_finite() {
            self.xk.axpy(scale, &self.controller.c, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(r: f64, y: f64) -> ControlInput {
        crate::testing::input_at_rest(0.0, r, y)
    }

    fn ss(a: &[&[f64]], b: &[f64], c: &[f64], d: f64) -> SisoStateSpace {
        let rows = |m: &[&[f64]]| m.iter().map(|r| r.to_vec()).collect::<Vec<_>>();
        let b: Vec<Vec<f64>> = b.iter().map(|&v| vec![v]).collect();
        SisoStateSpace::from_rows(&rows(a), &b, &[c.to_vec()], &[vec![d]]).unwrap()
    }

    /// `xr' = 0.5 xr + 0.5 r`, `yr = xr`: unit DC gain, xr = r at rest.
    fn lag() -> SisoStateSpace {
        ss(&[&[0.5]], &[0.5], &[1.0], 0.0)
    }

    /// `xk' = xk + e2`, `u = 0.1 xk + 2 e2`.
    fn pi() -> SisoStateSpace {
        ss(&[&[1.0]], &[1.0], &[0.1], 2.0)
    }

    #[test]
    fn hand_computed_ticks() {
        let mut c = H2Controller::new(lag(), pi()).unwrap();
        assert_eq!(c.name(), "h2");
        assert_eq!(c.reference_dc_gain(), 1.0);
        // k: (r, y) -> (yr, e2, u); r(k) reaches yr only at k+1.
        //  0: (1, 0)   xr = 1 (at rest), yr = 1, e2 = 1,   u = 2,             xk -> 1
        //  1: (1, 0.5) yr = 1, e2 = 0.5, u = 0.1 + 1 = 1.1,                  xk -> 1.5
        //  2: (3, 1)   yr = 1, e2 = 0,   u = 0.15,         xr -> 0.5 + 1.5 = 2
        //  3: (3, 1)   yr = 2, e2 = 1,   u = 0.15 + 2 = 2.15
        let ticks = [
            (1.0, 0.0, 1.0, 2.0),
            (1.0, 0.5, 1.0, 1.1),
            (3.0, 1.0, 1.0, 0.15),
        ];
        for (r, y, yr, u) in ticks.into_iter().chain([(3.0, 1.0, 2.0, 2.15)]) {
            let got = c.step(&input(r, y));
            assert!((got - u).abs() < 1e-15, "u {got} expected {u}");
            assert_eq!(c.reference_output(), yr);
        }
    }

    /// Two-state blocks against a direct evaluation on the rows as given (row-major), which
    /// would catch a transposed A or a swapped B/C.
    #[test]
    fn matrices_are_read_as_rows() {
        let (ar, br, cr) = ([[0.5, 0.1], [0.0, 0.2]], [1.0, 2.0], [1.0, -1.0]);
        let (ak, bk, ck, dk) = ([[0.9, -0.3], [0.2, 0.4]], [0.5, -1.0], [3.0, 1.0], 0.7);
        let mut c = H2Controller::new(
            ss(&[&ar[0], &ar[1]], &br, &cr, 0.0),
            ss(&[&ak[0], &ak[1]], &bk, &ck, dk),
        )
        .unwrap();
        let mv = |m: &[[f64; 2]; 2], x: [f64; 2]| {
            [
                m[0][0] * x[0] + m[0][1] * x[1],
                m[1][0] * x[0] + m[1][1] * x[1],
            ]
        };
        // Steady state per unit r, solved by hand: (I - Ar) g = Br.
        // g2 = 2 / 0.8 = 2.5, g1 = (1 + 0.1 g2) / 0.5 = 2.5.
        let r0 = 0.4;
        let (mut xr, mut xk) = ([2.5 * r0, 2.5 * r0], [0.0, 0.0]);
        for k in 0..20 {
            let r = r0 + 0.01 * k as f64;
            let y = 0.3 * (k as f64 * 0.7).sin();
            let yr = cr[0] * xr[0] + cr[1] * xr[1];
            let e2 = yr - y;
            let u = ck[0] * xk[0] + ck[1] * xk[1] + dk * e2;
            let got = c.step(&input(r, y));
            assert!(
                (got - u).abs() <= 1e-12 * (1.0 + u.abs()),
                "{k}: {got} vs {u}"
            );
            assert!((c.reference_output() - yr).abs() <= 1e-12 * (1.0 + yr.abs()));
            let (axk, axr) = (mv(&ak, xk), mv(&ar, xr));
            xk = [axk[0] + bk[0] * e2, axk[1] + bk[1] * e2];
            xr = [axr[0] + br[0] * r, axr[1] + br[1] * r];
        }
    }

    #[test]
    fn a_run_that_starts_at_rest_stays_at_rest() {
        // HPCS-like model with DC gain 0.5 (yr = 0.5 xr, xr' = -xr + r): the plant sitting at
        // yr = 0.5 r sees no error, so u stays at 0 (only rounding of xr's fixed point).
        let a = (-0.03f64).exp();
        let model = ss(&[&[a]], &[1.0 - a], &[0.5], 0.0);
        let mut c = H2Controller::new(model, pi()).unwrap();
        assert!((c.reference_dc_gain() - 0.5).abs() < 1e-15);
        let r = 0.02;
        for _ in 0..1000 {
            assert!(c.step(&input(r, 0.5 * r)).abs() < 1e-15);
        }
        assert!((c.reference_output() - 0.01).abs() < 1e-16);
    }

    #[test]
    fn missing_measurements_hold_the_last_valid_one() {
        let mut a = H2Controller::new(lag(), pi()).unwrap();
        let mut b = H2Controller::new(lag(), pi()).unwrap();
        a.step(&input(1.0, 0.2));
        b.step(&input(1.0, 0.2));
        let held = a.step(&input(1.0, f64::NAN));
        assert_eq!(held, b.step(&input(1.0, 0.2)));
        let held = a.step(&input(1.0, f64::INFINITY));
        assert_eq!(held, b.step(&input(1.0, 0.2)));
        assert!(held.is_finite());
        // Before any valid sample: the estimate, then yr (e2 = 0).
        let mut c = H2Controller::new(lag(), pi()).unwrap();
        let mut i = input(1.0, f64::NAN);
        i.estimate.x = 0.25;
        assert_eq!(c.step(&i), 2.0 * 0.75);
        let mut c = H2Controller::new(lag(), pi()).unwrap();
        i.estimate.x = f64::NAN;
        assert_eq!(c.step(&i), 0.0);
        assert_eq!(c.controller_state()[0], 0.0);
    }

    #[test]
    fn a_missing_reference_holds_the_last_finite_one() {
        let mut a = H2Controller::new(lag(), pi()).unwrap();
        let mut b = H2Controller::new(lag(), pi()).unwrap();
        for r in [0.5, 0.7] {
            a.step(&input(r, 0.1));
            b.step(&input(r, 0.1));
        }
        let held = a.step(&input(f64::NAN, 0.1));
        assert_eq!(held, b.step(&input(0.7, 0.1)));
        assert_eq!(a.step(&input(0.7, 0.1)), b.step(&input(0.7, 0.1)));
        assert!(a.reference_state().iter().all(|x| x.is_finite()));
    }

    #[test]
    fn bumpless_init_gives_u_now() {
        let two_state = ss(&[&[0.9, -0.3], &[0.2, 0.4]], &[0.5, -1.0], &[3.0, 1.0], 0.7);
        let mut c = H2Controller::new(lag(), two_state).unwrap();
        for k in 0..10 {
            c.step(&input(0.1 * k as f64, 0.05 * k as f64));
        }
        for u_now in [3.7, -10.0, 0.0] {
            let i = input(2.0, 1.5);
            c.init_bumpless(&i, u_now);
            // The reference model has settled at r = 2: yr = DC gain * r.
            assert_eq!(c.reference_output(), 2.0);
            assert!((c.step(&i) - u_now).abs() < 1e-9);
        }
        // A fresh controller (xk = 0) and a non-finite u_now, which leaves xk alone.
        let mut fresh = H2Controller::new(lag(), pi()).unwrap();
        fresh.init_bumpless(&input(1.0, 0.0), 5.0);
        // Minimum norm: xk = Ck (5 - Dk e2) / |Ck|^2 = (5 - 2) / 0.1 = 30.
        assert!((fresh.controller_state()[0] - 30.0).abs() < 1e-12);
        assert!((fresh.step(&input(1.0, 0.0)) - 5.0).abs() < 1e-9);
        let before = fresh.controller_state().clone();
        fresh.init_bumpless(&input(1.0, 0.0), f64::NAN);
        assert_eq!(fresh.controller_state(), &before);
    }

    #[test]
    fn without_ck_bumpless_init_changes_nothing_it_cannot() {
        // Ck = 0 and an order-0 (static gain) controller: u = Dk e2 whatever xk is.
        for controller in [
            ss(&[&[0.5]], &[1.0], &[0.0], 2.0),
            SisoStateSpace::from_rows(&[], &[], &[], &[vec![2.0]]).unwrap(),
        ] {
            let mut c = H2Controller::new(lag(), controller).unwrap();
            c.init_bumpless(&input(1.0, 0.25), 9.0);
            assert!(c.controller_state().iter().all(|&x| x == 0.0));
            assert_eq!(c.step(&input(1.0, 0.25)), 2.0 * 0.75);
        }
        let order0 = SisoStateSpace::from_rows(&[], &[], &[vec![]], &[vec![2.0]]).unwrap();
        assert_eq!(order0.order(), 0);
    }

    #[test]
    fn reset_forgets_everything() {
        let mut c = H2Controller::new(lag(), pi()).unwrap();
        c.step(&input(1.0, 0.0));
        c.step(&input(f64::NAN, 0.3));
        c.reset();
        assert_eq!(c.reference_output(), 0.0);
        let mut fresh = H2Controller::new(lag(), pi()).unwrap();
        for (r, y) in [(0.5, f64::NAN), (0.5, 0.1), (0.6, 0.2)] {
            assert_eq!(c.step(&input(r, y)), fresh.step(&input(r, y)));
        }
    }

    fn rows(m: &[&[f64]]) -> Vec<Vec<f64>> {
        m.iter().map(|r| r.to_vec()).collect()
    }

    #[test]
    fn bad_shapes_and_entries_are_named() {
        let a2 = rows(&[&[0.5, 0.0], &[0.0, 0.5]]);
        let b2 = rows(&[&[1.0], &[1.0]]);
        let c2 = rows(&[&[1.0, 0.0]]);
        let d = rows(&[&[0.0]]);
        let err = |a: &[Vec<f64>], b: &[Vec<f64>], c: &[Vec<f64>], d: &[Vec<f64>]| {
            SisoStateSpace::from_rows(a, b, c, d).unwrap_err()
        };
        let ragged = err(&rows(&[&[0.5, 0.0], &[0.0]]), &b2, &c2, &d);
        assert!(matches!(
            ragged,
            H2Error::Columns {
                matrix: "a",
                row: 1,
                found: 1,
                expected: 2,
                ..
            }
        ));
        assert!(matches!(
            err(&a2, &rows(&[&[1.0]]), &c2, &d),
            H2Error::Rows {
                matrix: "b",
                found: 1,
                expected: 2,
                ..
            }
        ));
        assert!(matches!(
            err(&a2, &b2, &rows(&[&[1.0, 0.0, 0.0]]), &d),
            H2Error::Columns { matrix: "c", .. }
        ));
        assert!(matches!(
            err(&a2, &b2, &c2, &rows(&[&[0.0, 1.0]])),
            H2Error::Columns { matrix: "d", .. }
        ));
        assert!(matches!(
            err(&a2, &b2, &rows(&[&[1.0, 0.0], &[0.0, 1.0]]), &d),
            H2Error::Rows { matrix: "c", .. }
        ));
        let nan = err(&rows(&[&[0.5, 0.0], &[0.0, f64::NAN]]), &b2, &c2, &d);
        assert!(matches!(
            nan,
            H2Error::NonFinite {
                matrix: "a",
                row: 1,
                col: 1,
                ..
            }
        ));
        let named = nan.in_block(H2Block::Controller).to_string();
        assert!(named.starts_with("controller.a[1][1] = NaN"), "{named}");
        let inf = err(&a2, &rows(&[&[1.0], &[f64::INFINITY]]), &c2, &d);
        assert!(
            inf.in_block(H2Block::ReferenceModel)
                .to_string()
                .starts_with("reference_model.b[1][0] = inf"),
        );
        // Order 9.
        let a9 = vec![vec![0.0; 9]; 9];
        let order = err(&a9, &vec![vec![1.0]; 9], &[vec![1.0; 9]], &d);
        assert!(matches!(
            order,
            H2Error::Order {
                order: 9,
                max: 8,
                ..
            }
        ));
        let text = order.in_block(H2Block::Controller).to_string();
        assert!(text.contains("controller.a is of order 9"), "{text}");
        assert!(text.contains("to 8"), "{text}");
    }

    #[test]
    fn bad_reference_models_are_refused() {
        let feedthrough = ss(&[&[0.5]], &[0.5], &[1.0], 0.1);
        let e = H2Controller::new(feedthrough, pi()).unwrap_err();
        assert_eq!(e, H2Error::ReferenceFeedthrough { value: 0.1 });
        assert!(e.to_string().contains("reference_model.d[0][0] = 0.1"));
        // A pole at z = 1 (an integrator): no steady state.
        let e = H2Controller::new(ss(&[&[1.0]], &[1.0], &[1.0], 0.0), pi()).unwrap_err();
        assert!(matches!(e, H2Error::ReferenceUnstable { .. }), "{e}");
        // Stable but within 1e-12 of z = 1: I - Ar numerically singular.
        let slow = ss(&[&[1.0 - 1e-12]], &[1e-12], &[1.0], 0.0);
        let e = H2Controller::new(slow, pi()).unwrap_err();
        assert!(matches!(e, H2Error::ReferenceSteadyState { .. }), "{e}");
        assert!(e.to_string().contains("I - a"));
        let order0 = SisoStateSpace::from_rows(&[], &[], &[], &[vec![0.0]]).unwrap();
        let e = H2Controller::new(order0, pi()).unwrap_err();
        assert!(matches!(
            e,
            H2Error::Order {
                block: H2Block::ReferenceModel,
                order: 0,
                min: 1,
                ..
            }
        ));
        // The controller itself may be unstable (integrators) and of any order up to 8.
        assert!(H2Controller::new(lag(), ss(&[&[1.5]], &[1.0], &[1.0], 0.0)).is_ok());
    }
}
