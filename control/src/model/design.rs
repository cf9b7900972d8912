//! Linear design models of the EHA (docs/plant.md §4), all computed from [`EhaParams`].
//!
//! States `x = [x, v, a]` (position, velocity, acceleration of the load), input in volts,
//! output `y = x` (`Cd = [1 0 0]`).
//!
//! - Appendix C, (C.5)-(C.8): the printed Ad uses `beta/(M V0)` where its own derivation gives
//!   `2 beta/(M V0)`; we use `V0/2` in the printed formula (docs/thesis-inconsistencies.md §4),
//!   `K_LCP + Lie/2 = CT` and `B = eta`, so that C and D describe the same hydraulics (279.7 rad/s,
//!   B = 1.07 per volt).
//! - Appendix D, (D.7)/(D.10): the linear part of the nonlinear model, its Euler form being the
//!   printed `A = [1 Ts 0; 0 1 Ts; 0 -78.10 1.07]`, `B = [0 0 1.07]'`, and the friction
//!   uncertainty `Delta A = G D H1` of (D.11)-(D.12).
//!
//! Each comes as the printed forward-Euler discretisation (C.8)/(D.8), `A = I + Ts Ac`,
//! `B = Ts Bc`, and as the exact zero-order hold, `[Ad Bd; 0 1] = exp([Ac Bc; 0 0] Ts)`. The Euler
//! models are open-loop unstable at 1 ms (spectral radius 1.0185 and 1.0719); synthesis should use
//! the ZOH models.

use nalgebra::{
    Complex, DMatrix, Dim, Matrix, Matrix3, Matrix4, Matrix5, RowVector3, SMatrix, Schur, Storage,
    Vector3, Vector5,
};
use thiserror::Error;

use crate::{EhaParams, ParamError};

/// Relative bound of the friction variation in D.2.2: `|Delta a2| <= 0.1 |a2|`.
pub const FRICTION_VARIATION: f64 = 0.10;

/// Why a design model or an eigenvalue computation could not be produced.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DesignError {
    /// An EHA parameter is refused by [`EhaParams::validate`].
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The sampling period (the value, [s]) is not finite or not positive.
    #[error("sampling period ts = {0}: expected a finite number > 0 s")]
    SamplingPeriod(f64),
    #[error("matrix is {rows}x{cols}: expected a square matrix")]
    /// A matrix that must be square is not.
    NotSquare {
        /// Number of rows it has.
        rows: usize,
        /// Number of columns it has.
        cols: usize,
    },
    #[error("matrix entry ({row}, {col}) = {value}: expected a finite number")]
    /// A matrix entry is NaN or infinite.
    NonFinite {
        /// Row index (from 0) of the entry.
        row: usize,
        /// Column index (from 0) of the entry.
        col: usize,
        /// The offending value.
        value: f64,
    },
    #[error("B has {b_rows} rows but A is {a_rows}x{a_rows}: expected as many rows as A")]
    /// The input matrix B does not have as many rows as A.
    InputRows {
        /// Size n of the n x n matrix A.
        a_rows: usize,
        /// Number of rows of B.
        b_rows: usize,
    },
    /// The eigenvalue (Schur) iteration stopped at its iteration limit (the value).
    #[error("eigenvalue iteration did not converge within {0} iterations")]
    NoConvergence(usize),
}

/// A continuous-time linear model `x' = Ac x + Bc u`, `y = C x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousModel {
    /// State matrix Ac on `[x, v, a]`: two integrator rows and the hydraulic row
    /// `[0, a32, a33]` (a32 [1/s^2], a33 [1/s]; docs/plant.md §4.1-4.2).
    pub a: Matrix3<f64>,
    /// Input vector Bc `= [0, 0, b3]'`, b3 [m/s^3 per V] (1070 for the thesis's rig).
    pub b: Vector3<f64>,
    /// Output row C `= [1, 0, 0]`: the measured position [m].
    pub c: RowVector3<f64>,
}

impl ContinuousModel {
    /// Forward Euler (C.8)/(D.8): `A = I + Ts Ac`, `B = Ts Bc`.
    pub fn euler(&self, ts: f64) -> Result<DiscreteModel, DesignError> {
        check_ts(ts)?;
        Ok(DiscreteModel {
            a: Matrix3::identity() + self.a * ts,
            b: self.b * ts,
            c: self.c,
            ts,
        })
    }

    /// Exact zero-order-hold discretisation (see [`zoh`]).
    pub fn zoh(&self, ts: f64) -> Result<DiscreteModel, DesignError> {
        check_ts(ts)?;
        let (a, b) = zoh(&self.a, &self.b, ts);
        Ok(DiscreteModel {
            a,
            b,
            c: self.c,
            ts,
        })
    }
}

/// A discrete-time linear model `x_{k+1} = A x_k + B u_k`, `y_k = C x_k`, period `ts`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteModel {
    /// State matrix Ad (Phi for the ZOH) on `[x, v, a]`, per period `ts`.
    pub a: Matrix3<f64>,
    /// Input vector Bd (Gamma for the ZOH) [m, m/s, m/s^2 per V], per period `ts`.
    pub b: Vector3<f64>,
    /// Output row `Cd = [1, 0, 0]`: the measured position [m].
    pub c: RowVector3<f64>,
    /// Sampling period [s].
    pub ts: f64,
}

impl DiscreteModel {
    /// Eigenvalues of A.
    pub fn eigenvalues(&self) -> Result<Vec<Complex<f64>>, DesignError> {
        eigenvalues(&self.a)
    }

    /// Largest eigenvalue modulus of A; NaN when A has a non-finite entry.
    pub fn spectral_radius(&self) -> f64 {
        spectral_radius(&self.a).unwrap_or(f64::NAN)
    }
}

fn check_ts(ts: f64) -> Result<(), DesignError> {
    if ts.is_finite() && ts > 0.0 {
        Ok(())
    } else {
        Err(DesignError::SamplingPeriod(ts))
    }
}

/// Exact ZOH of `x' = Ac x + Bc u`: `exp([[Ac, Bc], [0, 0]] ts) = [[Ad, Bd], [0, 1]]`.
///
/// A non-finite input gives NaN matrices (nalgebra's `exp` would panic on them).
pub fn zoh(ac: &Matrix3<f64>, bc: &Vector3<f64>, ts: f64) -> (Matrix3<f64>, Vector3<f64>) {
    let finite = ts.is_finite() && ac.iter().chain(bc.iter()).all(|v| v.is_finite());
    if !finite {
        return (
            Matrix3::from_element(f64::NAN),
            Vector3::from_element(f64::NAN),
        );
    }
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(ac);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(bc);
    let e = (m * ts).exp();
    (
        e.fixed_view::<3, 3>(0, 0).into_owned(),
        e.fixed_view::<3, 1>(0, 3).into_owned(),
    )
}

/// [`zoh`] for any size: `a` is n x n, `b` is n x m (for the larger systems of Appendix B).
pub fn zoh_dyn(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    ts: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), DesignError> {
    check_ts(ts)?;
    let n = check_square_finite(a)?;
    if b.nrows() != n {
        return Err(DesignError::InputRows {
            a_rows: n,
            b_rows: b.nrows(),
        });
    }
    check_finite(b)?;
    let m = b.ncols();
    let mut block = DMatrix::zeros(n + m, n + m);
    block.view_mut((0, 0), (n, n)).copy_from(a);
    block.view_mut((0, n), (n, m)).copy_from(b);
    let e = (block * ts).exp();
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

fn check_finite<R: Dim, C: Dim, S: Storage<f64, R, C>>(
    m: &Matrix<f64, R, C, S>,
) -> Result<(), DesignError> {
    for col in 0..m.ncols() {
        for row in 0..m.nrows() {
            let value = m[(row, col)];
            if !value.is_finite() {
                return Err(DesignError::NonFinite { row, col, value });
            }
        }
    }
    Ok(())
}

fn check_square_finite<R: Dim, C: Dim, S: Storage<f64, R, C>>(
    m: &Matrix<f64, R, C, S>,
) -> Result<usize, DesignError> {
    let (rows, cols) = m.shape();
    if rows != cols {
        return Err(DesignError::NotSquare { rows, cols });
    }
    check_finite(m)?;
    Ok(rows)
}

/// Eigenvalues of any square matrix (fixed-size or `DMatrix`), by a real Schur decomposition.
pub fn eigenvalues<R: Dim, C: Dim, S: Storage<f64, R, C>>(
    m: &Matrix<f64, R, C, S>,
) -> Result<Vec<Complex<f64>>, DesignError> {
    let n = check_square_finite(m)?;
    if n == 0 {
        return Ok(Vec::new());
    }
    let d = DMatrix::from_fn(n, n, |i, j| m[(i, j)]);
    let max_iter = 1000 + 100 * n;
    let schur =
        Schur::try_new(d, f64::EPSILON, max_iter).ok_or(DesignError::NoConvergence(max_iter))?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// Largest eigenvalue modulus of any square matrix (0 for an empty one).
pub fn spectral_radius<R: Dim, C: Dim, S: Storage<f64, R, C>>(
    m: &Matrix<f64, R, C, S>,
) -> Result<f64, DesignError> {
    Ok(eigenvalues(m)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Chain of integrators x' = v, v' = a closed by the third row `a' = a32 v + a33 a + b3 u`.
#[rustfmt::skip]
fn third_order(a32: f64, a33: f64, b3: f64) -> ContinuousModel {
    ContinuousModel {
        a: Matrix3::new(
            0.0, 1.0, 0.0,
            0.0, 0.0, 1.0,
            0.0, a32, a33,
        ),
        b: Vector3::new(0.0, 0.0, b3),
        c: RowVector3::new(1.0, 0.0, 0.0),
    }
}

/// Continuous Appendix C model behind (C.8), with `V0/2` in the printed formula (docs/plant.md
/// §4.1): `a' = -2 beta (Ap^2 + eta CT)/(M V0) v - (2 beta M CT + eta V0)/(M V0) a
///       + 2 beta Ap Dp Kv/(M V0) u`.
#[allow(non_snake_case)]
pub fn appendix_c_continuous(p: &EhaParams) -> Result<ContinuousModel, DesignError> {
    p.validate()?;
    let (M, Ap, beta, CT, eta, V0) = (
        p.mass,
        p.piston_area,
        p.bulk_modulus,
        p.leakage,
        p.viscous_friction,
        p.v0(),
    );
    let a32 = -2.0 * beta * (Ap * Ap + eta * CT) / (M * V0);
    let a33 = -(2.0 * beta * M * CT + eta * V0) / (M * V0);
    let b3 = 2.0 * beta * Ap * p.pump_displacement * p.kv() / (M * V0);
    Ok(third_order(a32, a33, b3))
}

/// Continuous linear part of (D.7)/(D.10) for a given a2 and V0.
#[allow(non_snake_case)]
fn appendix_d_continuous_with(p: &EhaParams, a2: f64, V0: f64) -> ContinuousModel {
    let (M, Ap, beta, CT) = (p.mass, p.piston_area, p.bulk_modulus, p.leakage);
    let a32 = -(2.0 * Ap * Ap + a2 * CT) * beta / (M * V0);
    let a33 = -(a2 * V0 + M * beta * CT) / (M * V0);
    let b3 = 2.0 * Ap * p.pump_displacement * beta * p.kv() / (M * V0);
    third_order(a32, a33, b3)
}

/// Continuous linear part of (D.7)/(D.10):
/// `a' = -(2 Ap^2 + a2 CT) beta/(M V0) v - (a2 V0 + M beta CT)/(M V0) a + 2 Ap Dp beta Kv/(M V0) u`.
/// With a2 < 0 the a-pole is unstable (negative viscous friction).
pub fn appendix_d_continuous(p: &EhaParams) -> Result<ContinuousModel, DesignError> {
    p.validate()?;
    Ok(appendix_d_continuous_with(p, p.a2, p.v0()))
}

/// (C.8) as printed (forward Euler), with the V0/2 reading.
pub fn appendix_c_euler(p: &EhaParams, ts: f64) -> Result<DiscreteModel, DesignError> {
    appendix_c_continuous(p)?.euler(ts)
}

/// Exact ZOH of the Appendix C model.
pub fn appendix_c_zoh(p: &EhaParams, ts: f64) -> Result<DiscreteModel, DesignError> {
    appendix_c_continuous(p)?.zoh(ts)
}

/// (D.10) as printed (forward Euler (D.8)): `A = [1 Ts 0; 0 1 Ts; 0 -78.10 1.07]`,
/// `B = [0 0 1.07]'` at Ts = 1 ms.
pub fn appendix_d_euler(p: &EhaParams, ts: f64) -> Result<DiscreteModel, DesignError> {
    appendix_d_continuous(p)?.euler(ts)
}

/// Exact ZOH of the linear part of the Appendix D model.
pub fn appendix_d_zoh(p: &EhaParams, ts: f64) -> Result<DiscreteModel, DesignError> {
    appendix_d_continuous(p)?.zoh(ts)
}

/// `Delta A = G D H1` of (D.11)-(D.12) for the Euler model (D.10), returned as `(G, H1)`.
///
/// (D.11): `Delta A(3,2) = -Ts Delta a2 CT beta/(M V0)`, `Delta A(3,3) = -Ts Delta a2 / M`
/// (the printed signs are dropped). With `G = [0 0 0.1]'` as printed and
/// `D = Delta a2 / (0.1 |a2|)` in [-1, 1]:
/// `H1 = -Ts |a2| [0, CT beta/(M V0), 1/M]` = `[0 -0.111 -0.0725]` at 1 ms (printed without
/// signs as `[0 0.111 0.073]`).
#[allow(non_snake_case)]
pub fn appendix_d_uncertainty(
    p: &EhaParams,
    ts: f64,
) -> Result<(Vector3<f64>, RowVector3<f64>), DesignError> {
    p.validate()?;
    check_ts(ts)?;
    let (M, beta, CT, V0) = (p.mass, p.bulk_modulus, p.leakage, p.v0());
    let G = Vector3::new(0.0, 0.0, FRICTION_VARIATION);
    let scale = -ts * p.a2.abs();
    let H1 = RowVector3::new(0.0, scale * CT * beta / (M * V0), scale / M);
    Ok((G, H1))
}

/// The PI plus feedforward loop (C.10) written as static output feedback (C.11)-(C.12).
///
/// States `xbar = [x (3), sum_{i<k} e_i, r_{k-1}]`, outputs
/// `ybar = [e_k, sum_{i<k} e_i, G (r_{k-1} - r_k)]`, exogenous `w = [r_k, v1_k, v2_k]`
/// (reference, input disturbance, measurement noise), `u_k = K ybar_k`, `K = [Kp Ki Kff]`.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentedSof {
    /// Abar = [[Ad, 0, 0], [-Cd, 1, 0], [0, 0, 0]].
    pub abar: Matrix5<f64>,
    /// Bbar = [Bd; 0; 0].
    pub bbar: Vector5<f64>,
    /// B1bar = [[0, Bd, 0], [1, 0, -1], [1, 0, 0]].
    pub b1bar: SMatrix<f64, 5, 3>,
    /// Cbar = [[-Cd, 0, 0], [0, 1, 0], [0, 0, G]].
    pub cbar: SMatrix<f64, 3, 5>,
    /// Dbar = [[1, 0, -1], [0, 0, 0], [-G, 0, 0]].
    pub dbar: Matrix3<f64>,
    /// Feedforward weighting factor G.
    pub g: f64,
}

impl AugmentedSof {
    /// `Abar + Bbar K Cbar` of (C.14).
    pub fn closed_loop(&self, k: [f64; 3]) -> Matrix5<f64> {
        self.abar + self.bbar * RowVector3::from(k) * self.cbar
    }

    /// `Bbar K Dbar + B1bar` of (C.14): how w = [r_k, v1_k, v2_k] enters the closed loop.
    pub fn closed_loop_exogenous(&self, k: [f64; 3]) -> SMatrix<f64, 5, 3> {
        self.bbar * RowVector3::from(k) * self.dbar + self.b1bar
    }
}

/// Builds (C.11) from a discrete model and the feedforward weight `g` (a finite number;
/// a non-finite one propagates to the matrices, which [`spectral_radius`] then refuses).
pub fn pi_ff_augmented(model: &DiscreteModel, g: f64) -> AugmentedSof {
    let mut abar = Matrix5::zeros();
    abar.fixed_view_mut::<3, 3>(0, 0).copy_from(&model.a);
    abar.fixed_view_mut::<1, 3>(3, 0).copy_from(&(-model.c));
    abar[(3, 3)] = 1.0;

    let mut bbar = Vector5::zeros();
    bbar.fixed_rows_mut::<3>(0).copy_from(&model.b);

    let mut b1bar = SMatrix::<f64, 5, 3>::zeros();
    b1bar.fixed_view_mut::<3, 1>(0, 1).copy_from(&model.b); // input disturbance v1 (C.9)
    b1bar[(3, 0)] = 1.0; // e_k = r_k - y_k - v2_k enters the error sum
    b1bar[(3, 2)] = -1.0;
    b1bar[(4, 0)] = 1.0; // r_k becomes the stored r_{k-1}

    let mut cbar = SMatrix::<f64, 3, 5>::zeros();
    cbar.fixed_view_mut::<1, 3>(0, 0).copy_from(&(-model.c));
    cbar[(1, 3)] = 1.0;
    cbar[(2, 4)] = g;

    #[rustfmt::skip]
    let dbar = Matrix3::new(
        1.0, 0.0, -1.0,
        0.0, 0.0, 0.0,
        -g,  0.0, 0.0,
    );
    AugmentedSof {
        abar,
        bbar,
        b1bar,
        cbar,
        dbar,
        g,
    }
}

/// The discrete PID of [`crate::controller::Pid`] closed around a discrete model, for `r = 0`
/// and away from the limits (no saturation, no conditional integration): the matrix whose
/// spectral radius says whether the small-signal loop is stable. The controller's equations:
///
/// ```text
/// u_k     = Kp e_k + I_k + D_k,                       e_k = -y_k = -C x_k
/// I_{k+1} = I_k + Ki Ts e_k
/// D_k     = p D_{k-1} - g (y_k - y_{k-1}),            p = Tf/(Tf+Ts), g = Kd/(Tf+Ts)
/// ```
///
/// with `Tf = 1/(2 pi f_d)`; states `s_k = [x_k (3), I_k, D_{k-1}, y_{k-1}]`, `s_{k+1} = Acl s_k`.
pub fn pid_closed_loop(
    model: &DiscreteModel,
    gains: &crate::controller::PidGains,
) -> Result<SMatrix<f64, 6, 6>, ParamError> {
    gains.validate()?;
    let ts = model.ts;
    let tf = 1.0 / (std::f64::consts::TAU * gains.derivative_filter_hz);
    let (p, g) = (tf / (tf + ts), gains.kd / (tf + ts));
    let c = model.c;
    // u_k = [(-Kp - g) C, 1, p, g] s_k
    let mut u = SMatrix::<f64, 1, 6>::zeros();
    u.fixed_view_mut::<1, 3>(0, 0)
        .copy_from(&(c * (-gains.kp - g)));
    u[3] = 1.0;
    u[4] = p;
    u[5] = g;
    let mut a = SMatrix::<f64, 6, 6>::zeros();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(&model.a);
    let mut top = a.fixed_view_mut::<3, 6>(0, 0);
    top += model.b * u;
    a.fixed_view_mut::<1, 3>(3, 0)
        .copy_from(&(c * (-gains.ki * ts)));
    a[(3, 3)] = 1.0;
    a.fixed_view_mut::<1, 3>(4, 0).copy_from(&(c * -g));
    a[(4, 4)] = p;
    a[(4, 5)] = g;
    a.fixed_view_mut::<1, 3>(5, 0).copy_from(&c);
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const TS: f64 = 1e-3;
    const THESIS_K: [f64; 3] = [2428.6, 20.2, 2.8e4];

    fn p() -> EhaParams {
        EhaParams::THESIS
    }

    /// Rounds to 4 decimals, as the figures are quoted.
    fn four(x: f64) -> f64 {
        (x * 1e4).round() / 1e4
    }

    #[test]
    fn appendix_d_euler_reproduces_the_printed_matrices() {
        let m = appendix_d_euler(&p(), TS).unwrap();
        #[rustfmt::skip]
        let printed = Matrix3::new(
            1.0, 0.001, 0.0,
            0.0, 1.0, 0.001,
            0.0, -78.10, 1.07,
        );
        // Printed to 2 decimals; A(3,2) and B(3) are exact by construction of V0 and Kv.
        assert!((m.a - printed).abs().max() < 0.005, "{}", m.a);
        assert_relative_eq!(m.a[(2, 1)], -78.10, max_relative = 1e-12);
        assert_relative_eq!(m.b[2], 1.07, max_relative = 1e-12);
        assert_eq!((m.b[0], m.b[1]), (0.0, 0.0));
        assert_eq!(four(m.spectral_radius()), 1.0719);
    }

    #[test]
    fn appendix_c_euler_with_half_volume_matches_d_hydraulics() {
        let m = appendix_c_euler(&p(), TS).unwrap();
        // Same input gain and (up to eta CT) the same stiffness as the D model.
        assert_relative_eq!(m.b[2], 1.07, max_relative = 1e-12);
        assert_relative_eq!(m.a[(2, 1)], -78.33, max_relative = 1e-4);
        // 1 - Ts (2 beta CT / V0 + eta / M) = 1 - 0.001 (3.067 + 38).
        assert_relative_eq!(m.a[(2, 2)], 0.95893, max_relative = 1e-5);
        assert_eq!(four(m.spectral_radius()), 1.0185);
        // Continuous natural frequency: sqrt(-a32) ~ 279.7 rad/s (docs/plant.md §2.2).
        let c = appendix_c_continuous(&p()).unwrap();
        assert_relative_eq!((-c.a[(2, 1)]).sqrt(), 279.7, max_relative = 2e-3);
    }

    #[test]
    fn appendix_c_zoh_has_a_rigid_body_pole_and_a_damped_hydraulic_pair() {
        let m = appendix_c_zoh(&p(), TS).unwrap();
        let eig = m.eigenvalues().unwrap();
        assert_relative_eq!(m.spectral_radius(), 1.0, epsilon = 1e-12);
        let real: Vec<_> = eig.iter().filter(|z| z.im.abs() < 1e-12).collect();
        let pair: Vec<_> = eig.iter().filter(|z| z.im.abs() >= 1e-12).collect();
        assert_eq!((real.len(), pair.len()), (1, 2), "{eig:?}");
        assert_relative_eq!(real[0].re, 1.0, epsilon = 1e-12);
        assert_eq!(four(pair[0].norm()), 0.9797);
        assert_relative_eq!(pair[0].norm(), pair[1].norm(), max_relative = 1e-12);
    }

    #[test]
    fn thesis_gains_destabilise_printed_c_but_stabilise_its_zoh() {
        let euler = pi_ff_augmented(&appendix_c_euler(&p(), TS).unwrap(), 1.0);
        let exact = pi_ff_augmented(&appendix_c_zoh(&p(), TS).unwrap(), 1.0);
        let rho_euler = spectral_radius(&euler.closed_loop(THESIS_K)).unwrap();
        let rho_zoh = spectral_radius(&exact.closed_loop(THESIS_K)).unwrap();
        assert!(rho_euler > 1.0, "{rho_euler}");
        assert!(rho_zoh < 1.0, "{rho_zoh}");
        // numpy: 1.03446 and 0.99609.
        assert_relative_eq!(rho_euler, 1.03446, max_relative = 1e-5);
        assert_relative_eq!(rho_zoh, 0.99609, max_relative = 1e-5);
    }

    #[test]
    fn zoh_matches_its_series_expansion() {
        // Phi = sum (Ac Ts)^k / k!, Gamma = sum Ac^k Bc Ts^(k+1) / (k+1)!.
        for c in [
            appendix_c_continuous(&p()).unwrap(),
            appendix_d_continuous(&p()).unwrap(),
        ] {
            let (ad, bd) = zoh(&c.a, &c.b, TS);
            let (mut phi, mut gamma) = (Matrix3::identity(), c.b * TS);
            let (mut term_a, mut term_b) = (Matrix3::identity(), c.b * TS);
            for k in 1..30 {
                term_a = term_a * c.a * (TS / k as f64);
                term_b = c.a * term_b * (TS / (k + 1) as f64);
                phi += term_a;
                gamma += term_b;
            }
            assert!((ad - phi).abs().max() < 1e-12, "{ad} vs {phi}");
            for i in 0..3 {
                assert_relative_eq!(bd[i], gamma[i], max_relative = 1e-10);
            }
        }
    }

    #[test]
    fn zoh_of_a_triple_integrator_is_analytic() {
        let c = third_order(0.0, 0.0, 2.0);
        let t = 0.05;
        let (ad, bd) = zoh(&c.a, &c.b, t);
        #[rustfmt::skip]
        let phi = Matrix3::new(
            1.0, t, t * t / 2.0,
            0.0, 1.0, t,
            0.0, 0.0, 1.0,
        );
        let gamma = Vector3::new(t * t * t / 6.0, t * t / 2.0, t) * 2.0;
        assert!((ad - phi).abs().max() < 1e-15, "{ad}");
        assert!((bd - gamma).abs().max() < 1e-15, "{bd}");
        // The dynamic version agrees.
        let (a_dyn, b_dyn) = zoh_dyn(
            &DMatrix::from_column_slice(3, 3, c.a.as_slice()),
            &DMatrix::from_column_slice(3, 1, c.b.as_slice()),
            t,
        )
        .unwrap();
        assert!(
            (a_dyn - DMatrix::from_column_slice(3, 3, phi.as_slice()))
                .abs()
                .max()
                < 1e-15
        );
        assert!((b_dyn[(0, 0)] - gamma[0]).abs() < 1e-15);
    }

    #[test]
    fn zoh_input_gain_is_the_euler_gain_to_first_order() {
        let c = appendix_c_continuous(&p()).unwrap();
        // At 1 ms the hydraulic mode already bends it: 1.0347 against Euler's 1.07.
        let zoh_1ms = c.zoh(TS).unwrap();
        assert_eq!(four(zoh_1ms.b[2]), 1.0347);
        // Bd = Ts Bc + Ts^2/2 Ac Bc + O(Ts^3): the ratio to Euler tends to 1 as Ts -> 0.
        for ts in [1e-5, 1e-6] {
            let (z, e) = (c.zoh(ts).unwrap(), c.euler(ts).unwrap());
            let first_order = 1.0 + ts / 2.0 * c.a[(2, 2)];
            assert_relative_eq!(z.b[2] / e.b[2], first_order, max_relative = 1e-5);
            assert_relative_eq!(z.b[1], ts * ts / 2.0 * c.b[2], max_relative = 1e-3);
        }
    }

    #[test]
    fn uncertainty_is_the_exact_change_of_a_for_a_varied_a2() {
        let prm = p();
        let (g, h1) = appendix_d_uncertainty(&prm, TS).unwrap();
        assert_eq!(g, Vector3::new(0.0, 0.0, 0.1));
        // Printed (without signs) as [0 0.111 0.073].
        assert_relative_eq!(h1[1], -0.1112, max_relative = 1e-3);
        assert_relative_eq!(h1[2], -0.0725, max_relative = 1e-9);
        // Per unit Delta a2 (D.11): -7.667e-5 and -5.00e-5 (printed 7.66e-5 and 5.03e-5).
        let per_a2 = g * h1 / (FRICTION_VARIATION * prm.a2.abs());
        assert_relative_eq!(per_a2[(2, 1)], -7.667e-5, max_relative = 1e-3);
        assert_relative_eq!(per_a2[(2, 2)], -5.00e-5, max_relative = 1e-9);
        // Against a re-derivation of A with a2 + Delta a2 at the same V0.
        let v0 = prm.v0();
        let nominal = appendix_d_continuous_with(&prm, prm.a2, v0)
            .euler(TS)
            .unwrap();
        for d in [-1.0, -0.4, 0.7, 1.0] {
            let delta_a2 = d * FRICTION_VARIATION * prm.a2.abs();
            let varied = appendix_d_continuous_with(&prm, prm.a2 + delta_a2, v0)
                .euler(TS)
                .unwrap();
            let delta_a = g * d * h1;
            // Rounding of the ~78 entries: 1e-14 absolute.
            assert!(
                (varied.a - nominal.a - delta_a).abs().max() < 1e-12,
                "{}",
                delta_a
            );
        }
        // The uncertainty is matched: G is along B.
        let b = appendix_d_euler(&prm, TS).unwrap().b;
        assert!(g.cross(&b).norm() < 1e-15);
    }

    #[test]
    fn augmented_sof_reproduces_the_pi_ff_loop() {
        let model = appendix_c_zoh(&p(), TS).unwrap();
        let (g, k) = (0.7, THESIS_K);
        let aug = pi_ff_augmented(&model, g);
        let (acl, bcl) = (aug.closed_loop(k), aug.closed_loop_exogenous(k));
        // Direct simulation of (C.9)-(C.10).
        let (mut x, mut sum_e, mut r_prev) = (Vector3::zeros(), 0.0, 0.0);
        let mut xbar = Vector5::zeros();
        for i in 0..60 {
            let t = i as f64;
            let (r, v1, v2) = (
                0.01 * (0.1 * t).sin(),
                0.2 * (0.37 * t).cos(),
                1e-5 * (1.3 * t).sin(),
            );
            let e = r - (model.c * x)[0] - v2;
            let u = k[0] * e + k[1] * sum_e + k[2] * g * (r_prev - r);
            // The output map (C.11) gives the same ybar.
            let ybar = aug.cbar * xbar + aug.dbar * Vector3::new(r, v1, v2);
            assert_relative_eq!(ybar[0], e, epsilon = 1e-12);
            assert_relative_eq!(ybar[2], g * (r_prev - r), epsilon = 1e-15);
            x = model.a * x + model.b * (u + v1);
            sum_e += e;
            r_prev = r;
            xbar = acl * xbar + bcl * Vector3::new(r, v1, v2);
            let direct = Vector5::new(x[0], x[1], x[2], sum_e, r_prev);
            assert!(
                (xbar - direct).abs().max() <= 1e-9 * (1.0 + direct.abs().max()),
                "{i}"
            );
        }
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        assert_eq!(
            appendix_c_zoh(&p(), 0.0).unwrap_err(),
            DesignError::SamplingPeriod(0.0)
        );
        assert!(matches!(
            appendix_d_euler(&p(), f64::NAN),
            Err(DesignError::SamplingPeriod(_))
        ));
        let mut bad = p();
        bad.mass = 0.0;
        assert!(
            matches!(appendix_c_euler(&bad, TS), Err(DesignError::Param(e)) if e.field == "mass")
        );
        assert_eq!(
            spectral_radius(&DMatrix::<f64>::zeros(2, 3)),
            Err(DesignError::NotSquare { rows: 2, cols: 3 })
        );
        let mut m = Matrix3::<f64>::identity();
        m[(1, 2)] = f64::NAN;
        assert!(matches!(
            spectral_radius(&m),
            Err(DesignError::NonFinite { row: 1, col: 2, .. })
        ));
        let (a, _) = zoh(&m, &Vector3::zeros(), TS);
        assert!(a[(0, 0)].is_nan());
        assert!(matches!(
            zoh_dyn(&DMatrix::identity(3, 3), &DMatrix::zeros(2, 1), TS),
            Err(DesignError::InputRows {
                a_rows: 3,
                b_rows: 2
            })
        ));
        assert_eq!(spectral_radius(&DMatrix::<f64>::zeros(0, 0)), Ok(0.0));
    }

    #[test]
    fn generic_spectral_radius_on_a_larger_system() {
        // Block diagonal: rotation scaled by 0.9 and a real pole at -1.2.
        let mut m = DMatrix::<f64>::zeros(6, 6);
        let (c, s) = (0.9 * 0.3f64.cos(), 0.9 * 0.3f64.sin());
        m[(0, 0)] = c;
        m[(0, 1)] = -s;
        m[(1, 0)] = s;
        m[(1, 1)] = c;
        m[(2, 2)] = -1.2;
        m[(3, 3)] = 0.5;
        m[(4, 4)] = 0.1;
        m[(5, 5)] = 0.0;
        assert_relative_eq!(spectral_radius(&m).unwrap(), 1.2, max_relative = 1e-12);
    }

    /// The PID closed loop matrix against the controller itself: `crate::controller::Pid`
    /// stepped on the ZOH model from a displaced start (limits far away) must follow
    /// `s_{k+1} = Acl s_k` sample by sample.
    #[test]
    fn pid_closed_loop_matches_the_controller_step_by_step() {
        use crate::controller::{Pid, PidGains};
        use crate::testing::regulate;
        let m = appendix_c_zoh(&p(), TS).unwrap();
        let gains = PidGains {
            kp: 800.0,
            ki: 4000.0,
            kd: 3.0,
            derivative_filter_hz: 100.0,
        };
        let acl = pid_closed_loop(&m, &gains).unwrap();
        let mut pid = Pid::new(gains, TS, 1e9).unwrap();
        let x0 = Vector3::new(1e-3, 0.0, 0.0);
        let mut s = SMatrix::<f64, 6, 1>::zeros();
        s.fixed_rows_mut::<3>(0).copy_from(&x0);
        s[5] = (m.c * x0)[0]; // the controller's first y_{k-1} is y_0 (no derivative kick)
        regulate(&mut pid, &m, x0, 400, |tick| {
            let (k, x) = (tick.k, tick.x_next);
            s = acl * s;
            let scale = s.fixed_rows::<3>(0).norm().max(1e-12);
            assert!(
                (x - s.fixed_rows::<3>(0)).norm() <= 1e-9 * scale,
                "tick {k}: controller {x} vs matrix {s}"
            );
        });
        // A bad gain is a clear error naming the field.
        let bad = PidGains { kd: -1.0, ..gains };
        assert_eq!(pid_closed_loop(&m, &bad).unwrap_err().field, "kd");
    }
}
