//! The weights G, R, F of (C.11)-(C.13) and the controlled output they define.
//!
//! - **G** scales the feedforward measurement `G (r_{k-1} - r_k)` of (C.11). The closed loop
//!   (C.14) depends on `Kff G` only (`u = Kp e + Ki sum e + Kff G (r_{k-1} - r_k)`), so G does
//!   not change the optimum: it sets the unit of Kff (with G = 1, Kff is in V/m per sample;
//!   `Kff G (r_{k-1} - r_k) = -Kff G Ts dr/dt`, so the ideal velocity feedforward is
//!   `Kff G = -Ap/(Dp Kv Ts) = -73 100` at 1 ms). It must be finite and non-zero.
//! - **R** weights the integral-of-error state: `E = R [0 I 0]` picks `sum_{i<k} e_i` out of
//!   `xbar = [x, sum e, r_{k-1}]` (C.13). Our extension `r_error` also weights the tracking
//!   error `e_k = r_k - y_k - v2_k` itself (the first measurement of (C.11); it carries a
//!   direct feedthrough `r_error [1 0 -1]` from w, which (C.13) has no room for).
//! - **F** weights the control effort u (V).
//!
//! The weighted signals are *stacked* (not summed, so they cannot cancel):
//! `z = [R sum e; r_error e_k; F u]`, rows with a zero weight dropped. Units: z is in metres
//! (sum e in metre-samples), so F is in m/V: the default F = 1e-3 makes 1 V of control count
//! like 1 mm of integrated error. The thesis gives no values; the defaults G = 1, R = 1,
//! r_error = 0, F = 1e-3 are our choice. The exogenous input is `w = [r, v1, v2]`
//! (reference (m), input disturbance (V), measurement noise (m)), unweighted as in (C.11).

use nalgebra::{SMatrix, Vector3};

use super::error::HinfError;

/// Rows of the controlled output z (some may be zero).
pub const Z_ROWS: usize = 3;

/// The weights of (C.11)-(C.13); see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfWeights {
    /// G of (C.11): scale of the feedforward measurement (finite, non-zero).
    pub g: f64,
    /// R of (C.13): weight of the integral-of-error state sum e (finite, >= 0).
    pub r: f64,
    /// Weight of the tracking error e_k (our extension; finite, >= 0; default 0).
    pub r_error: f64,
    /// F of (C.13): weight of the control u (m/V) (finite, >= 0).
    pub f: f64,
}

impl Default for HinfWeights {
    fn default() -> Self {
        Self {
            g: 1.0,
            r: 1.0,
            r_error: 0.0,
            f: 1e-3,
        }
    }
}

/// `z = E xbar + D0 w + F u` with a fixed number of rows ([`Z_ROWS`]); unused rows are zero.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PerformanceOutput {
    pub(crate) E: SMatrix<f64, Z_ROWS, 5>,
    pub(crate) D0: SMatrix<f64, Z_ROWS, 3>,
    pub(crate) F: Vector3<f64>,
    /// Which rows carry a non-zero weight.
    pub(crate) active: [bool; Z_ROWS],
}

impl HinfWeights {
    /// Checks every weight; the error names the field, its value and what is accepted.
    pub fn validate(&self) -> Result<(), HinfError> {
        if !(self.g.is_finite() && self.g != 0.0) {
            return Err(HinfError::InvalidWeight {
                field: "g",
                value: self.g,
                accepted: "a finite, non-zero number (the loop depends on Kff G only)",
            });
        }
        for (field, value) in [("r", self.r), ("r_error", self.r_error), ("f", self.f)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(HinfError::InvalidWeight {
                    field,
                    value,
                    accepted: "a finite number >= 0",
                });
            }
        }
        if self.r == 0.0 && self.r_error == 0.0 && self.f == 0.0 {
            return Err(HinfError::ZeroPerformanceOutput);
        }
        Ok(())
    }

    /// The stacked controlled output `[R sum e; r_error e_k; F u]` (C.13).
    /// `e_k = -Cd x + r_k - v2_k`: with `Cd = [1 0 0]`, state 0 is the position.
    #[allow(non_snake_case)]
    pub(crate) fn output(&self, cd: &nalgebra::RowVector3<f64>) -> PerformanceOutput {
        let mut E = SMatrix::<f64, Z_ROWS, 5>::zeros();
        let mut D0 = SMatrix::<f64, Z_ROWS, 3>::zeros();
        let mut F = Vector3::zeros();
        E[(0, 3)] = self.r; // E = R [0 I 0]
        E.fixed_view_mut::<1, 3>(1, 0)
            .copy_from(&(-cd * self.r_error));
        D0[(1, 0)] = self.r_error;
        D0[(1, 2)] = -self.r_error;
        F[2] = self.f;
        PerformanceOutput {
            E,
            D0,
            F,
            active: [self.r != 0.0, self.r_error != 0.0, self.f != 0.0],
        }
    }
}
