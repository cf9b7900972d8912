//! The discrete nonlinear EHA model of Wang et al. 2008, (D.5)-(D.7), and its exact-ZOH variant.
//!
//! States x1 = position [m], x2 = velocity [m/s], x3 = acceleration [m/s^2]; input u in volts.
//! Written as in (D.10), with the friction nonlinearity matched to the input:
//!
//! ```text
//! x(k+1) = A x(k) + B [u(k) + df(x(k))]                                        (D.10)
//! df(x)  = -[2 a1 V0 x2 x3 + beta CT (a1 x2^2 + a3)] sgn(x2) / (2 Ap Dp beta Kv)  [V]
//! ```
//!
//! `B df` reproduces the two friction terms of (D.7), `-Ts 2 a1 V0 x2 x3 sgn(x2)/(M V0)` and
//! `-Ts beta CT [a1 x2^2 + a3] sgn(x2)/(M V0)`; `df` is the thesis's per-rad/s term divided by Kv
//! because our u is in volts.
//!
//! `(A, B)` is either the printed forward-Euler pair (D.8), `A = I + Ts Ac`, `B = Ts bc`
//! (A(3,2) = -78.10, A(3,3) = 1.07, B(3) = 1.07 per volt at Ts = 1 ms), or the exact
//! zero-order-hold discretisation of the same continuous linear part (`Phi = e^(Ac Ts)`,
//! `Gamma = int_0^Ts e^(Ac s) ds bc`), with `df` then held over the period like the input it is
//! matched to.
//!
//! Limits of (D.7) worth knowing: it is the time derivative of the force balance (D.2), so the
//! jump 2 a3 / M of the acceleration when the velocity reverses (the Dirac of d sgn(v)/dt) is
//! not in it; and its friction term is explicit, so for |x2| > (1 + A(3,3)) M / (2 a1 Ts)
//! (0.72 m/s, five times the pump's top speed) one step of it is numerically unstable.
//!
//! **sgn(x2) is regularised** as `tanh(x2 / v_eps)` (default `v_eps` = 1e-3 m/s) in `f` and
//! in the Jacobian alike, so that the Jacobian is the true derivative of `f`. With a hard sgn
//! the Jacobian of the Coulomb term `beta CT a3 sgn(x2)` is zero almost everywhere and infinite
//! at x2 = 0: an EKF would ignore that term's sensitivity everywhere and blow up at a reversal.
//! The smooth version adds at most `Ts beta CT a3 / (M V0 v_eps)` = 2.2 to J(3,2) at v = 0
//! (against A(3,2) = -78.1, i.e. 3 %); `v_eps` = 1e-3 m/s is above the velocity-estimate noise
//! at 0.1 um encoder resolution (about 5e-5 m/s), so the sign does not chatter on noise, and it
//! is under 1 % of the 0.137 m/s maximum speed.

use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::params::{EhaParams, ParamError};

/// Default velocity scale of the smooth sign, tanh(v / v_eps) [m/s].
pub const DEFAULT_V_EPS: f64 = 1e-3;

/// How the continuous linear part is discretised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretisation {
    /// Forward Euler (D.8), the matrices as printed in (D.10). Open-loop spectral radius 1.0719
    /// at Ts = 1 ms against 1.0361 for the exact discretisation.
    PrintedEuler,
    /// Exact zero-order hold of the continuous linear part (matrix exponential).
    ExactZoh,
}

/// Coefficients of the friction term `df` of (D.10), in volts.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrictionInput {
    /// 2 a1 V0 / (2 Ap Dp beta Kv) [V s^3/m^2].
    k_x2x3: f64,
    /// beta CT a1 / (2 Ap Dp beta Kv) [V s^2/m^2].
    k_x2sq: f64,
    /// beta CT a3 / (2 Ap Dp beta Kv) [V].
    k_const: f64,
}

/// Discrete nonlinear model (D.5)-(D.7) of the EHA, u in volts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearD {
    p: EhaParams,
    ts: f64,
    v_eps: f64,
    discretisation: Discretisation,
    a: Matrix3<f64>,
    b: Vector3<f64>,
    friction: FrictionInput,
}

impl NonlinearD {
    /// The model as printed: forward Euler (D.5)-(D.7) at period `ts`, `v_eps` = 1e-3 m/s.
    pub fn new(p: EhaParams, ts: f64) -> Result<Self, ParamError> {
        Self::build(p, ts, DEFAULT_V_EPS, Discretisation::PrintedEuler)
    }

    /// The same continuous model with its linear part discretised exactly (ZOH).
    pub fn exact_zoh(p: EhaParams, ts: f64) -> Result<Self, ParamError> {
        Self::build(p, ts, DEFAULT_V_EPS, Discretisation::ExactZoh)
    }

    /// Any discretisation and sign-regularisation scale.
    pub fn with_discretisation(
        p: EhaParams,
        ts: f64,
        v_eps: f64,
        discretisation: Discretisation,
    ) -> Result<Self, ParamError> {
        Self::build(p, ts, v_eps, discretisation)
    }

    /// Replaces the velocity scale of the smooth sign [m/s].
    pub fn with_v_eps(self, v_eps: f64) -> Result<Self, ParamError> {
        Self::build(self.p, self.ts, v_eps, self.discretisation)
    }

    fn build(
        p: EhaParams,
        ts: f64,
        v_eps: f64,
        discretisation: Discretisation,
    ) -> Result<Self, ParamError> {
        p.validate()?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(ParamError {
                field: "ts",
                value: ts,
                expected: "a finite period > 0 s",
            });
        }
        if !(v_eps.is_finite() && v_eps > 0.0) {
            return Err(ParamError {
                field: "v_eps",
                value: v_eps,
                expected: "a finite velocity scale > 0 m/s",
            });
        }
        let (ac, bc) = continuous_linear(&p);
        let (a, b) = match discretisation {
            Discretisation::PrintedEuler => (Matrix3::identity() + ac * ts, bc * ts), // (D.8)
            Discretisation::ExactZoh => zoh(&ac, &bc, ts),
        };
        if !(a.iter().all(|v| v.is_finite()) && b.iter().all(|v| v.is_finite())) {
            return Err(ParamError {
                field: "ts",
                value: ts,
                expected: "a period whose discretisation is finite",
            });
        }
        // 2 Ap Dp beta Kv: the factor that turns the force-rate terms of (D.7) into volts.
        let to_volts = 2.0 * p.piston_area * p.pump_displacement * p.bulk_modulus * p.kv();
        let beta_ct = p.bulk_modulus * p.leakage;
        let friction = FrictionInput {
            k_x2x3: 2.0 * p.a1 * p.v0() / to_volts,
            k_x2sq: beta_ct * p.a1 / to_volts,
            k_const: beta_ct * p.a3 / to_volts,
        };
        Ok(Self {
            p,
            ts,
            v_eps,
            discretisation,
            a,
            b,
            friction,
        })
    }

    /// The EHA parameters the model was built from.
    pub fn params(&self) -> &EhaParams {
        &self.p
    }

    /// Sampling period [s].
    pub fn ts(&self) -> f64 {
        self.ts
    }

    /// Velocity scale of the smooth sign [m/s].
    pub fn v_eps(&self) -> f64 {
        self.v_eps
    }

    /// Whether A and B are the printed forward Euler of (D.10) or the exact ZOH of the linear part.
    pub fn discretisation(&self) -> Discretisation {
        self.discretisation
    }

    /// Discrete linear part A of (D.10) (or Phi for the exact ZOH).
    #[allow(non_snake_case)]
    pub fn A(&self) -> Matrix3<f64> {
        self.a
    }

    /// Discrete input vector B of (D.10) (or Gamma for the exact ZOH), per volt.
    #[allow(non_snake_case)]
    pub fn B(&self) -> Vector3<f64> {
        self.b
    }

    /// Smooth sgn(v) = tanh(v / v_eps) and its derivative.
    fn sgn(&self, v: f64) -> (f64, f64) {
        let s = (v / self.v_eps).tanh();
        (s, (1.0 - s * s) / self.v_eps)
    }

    /// Friction term df(x) of (D.10), in volts (negative of the friction's force-rate in u units).
    pub fn friction_input(&self, x: &Vector3<f64>) -> f64 {
        let (s, _) = self.sgn(x[1]);
        let f = &self.friction;
        -(f.k_x2x3 * x[1] * x[2] + f.k_x2sq * x[1] * x[1] + f.k_const) * s
    }

    /// Gradient of `friction_input` with respect to x.
    fn friction_gradient(&self, x: &Vector3<f64>) -> Vector3<f64> {
        let (s, ds) = self.sgn(x[1]);
        let f = &self.friction;
        let (x2, x3) = (x[1], x[2]);
        let n = f.k_x2x3 * x2 * x3 + f.k_x2sq * x2 * x2 + f.k_const;
        let dn_dx2 = f.k_x2x3 * x3 + 2.0 * f.k_x2sq * x2;
        let dn_dx3 = f.k_x2x3 * x2;
        Vector3::new(0.0, -(dn_dx2 * s + n * ds), -dn_dx3 * s)
    }

    /// One period: x(k+1) = A x + B (u + df(x)), (D.5)-(D.7).
    pub fn f(&self, x: &Vector3<f64>, u: f64) -> Vector3<f64> {
        self.a * x + self.b * (u + self.friction_input(x))
    }

    /// Jacobian d f / d x at (x, u); f is affine in u, so u does not enter.
    pub fn jacobian(&self, x: &Vector3<f64>, _u: f64) -> Matrix3<f64> {
        self.a + self.b * self.friction_gradient(x).transpose()
    }
}

/// Continuous linear part of the model that (D.5)-(D.7) discretises: x' = Ac x + bc u, u in volts.
/// Row 3 is (D.7) divided by Ts without its friction terms.
pub fn continuous_linear(p: &EhaParams) -> (Matrix3<f64>, Vector3<f64>) {
    let m_v0 = p.mass * p.v0();
    let ap = p.piston_area;
    let damping = (p.a2 * p.v0() + p.mass * p.bulk_modulus * p.leakage) / m_v0; // (D.7) x3
    let stiffness = (2.0 * ap * ap + p.a2 * p.leakage) * p.bulk_modulus / m_v0; // (D.7) x2
    let gain = 2.0 * ap * p.pump_displacement * p.bulk_modulus * p.kv() / m_v0; // (D.7) u
    #[rustfmt::skip]
    let ac = Matrix3::new(
        0.0, 1.0, 0.0,
        0.0, 0.0, 1.0,
        0.0, -stiffness, -damping,
    );
    (ac, Vector3::new(0.0, 0.0, gain))
}

/// Exact ZOH: exp([[Ac, bc], [0, 0]] ts) = [[Phi, Gamma], [0, 1]].
fn zoh(ac: &Matrix3<f64>, bc: &Vector3<f64>, ts: f64) -> (Matrix3<f64>, Vector3<f64>) {
    let mut aug = Matrix4::zeros();
    aug.fixed_view_mut::<3, 3>(0, 0).copy_from(&(ac * ts));
    aug.fixed_view_mut::<3, 1>(0, 3).copy_from(&(bc * ts));
    let e = aug.exp();
    (
        e.fixed_view::<3, 3>(0, 0).into_owned(),
        e.fixed_view::<3, 1>(0, 3).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn thesis(discretisation: Discretisation) -> NonlinearD {
        NonlinearD::with_discretisation(EhaParams::THESIS, 0.001, DEFAULT_V_EPS, discretisation)
            .unwrap()
    }

    fn finite_difference_jacobian(m: &NonlinearD, x: &Vector3<f64>, u: f64) -> Matrix3<f64> {
        let mut j = Matrix3::zeros();
        for c in 0..3 {
            let h = 1e-7 * x[c].abs().max(1e-3);
            let mut xp = *x;
            let mut xm = *x;
            xp[c] += h;
            xm[c] -= h;
            j.set_column(c, &((m.f(&xp, u) - m.f(&xm, u)) / (2.0 * h)));
        }
        j
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let points = [
            Vector3::new(0.01, 0.05, 0.3),
            Vector3::new(-0.02, -0.08, -2.0),
            Vector3::new(0.0, 2e-4, 5.0), // inside the smooth-sign layer
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.03, -0.13, 40.0),
        ];
        for d in [Discretisation::PrintedEuler, Discretisation::ExactZoh] {
            let m = thesis(d);
            for x in &points {
                let j = m.jacobian(x, 3.0);
                let fd = finite_difference_jacobian(&m, x, 3.0);
                for (a, b) in j.iter().zip(fd.iter()) {
                    assert!(
                        (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                        "{d:?} x={x:?}\n{j}\n{fd}"
                    );
                }
            }
        }
    }

    #[test]
    fn without_friction_nonlinearity_the_model_is_the_printed_linear_d_model() {
        let mut p = EhaParams::THESIS;
        p.a1 = 0.0;
        p.a3 = 0.0;
        let m = NonlinearD::new(p, 0.001).unwrap();
        // (D.10) as printed, 3 significant digits.
        #[rustfmt::skip]
        let printed_a = Matrix3::new(
            1.0, 0.001, 0.0,
            0.0, 1.0, 0.001,
            0.0, -78.10, 1.07,
        );
        let printed_b = Vector3::new(0.0, 0.0, 1.07);
        // Within half a unit of the last printed digit (0.005 on -78.10, 1.07, 1.07).
        for (a, b) in m.A().iter().zip(printed_a.iter()) {
            assert!((a - b).abs() <= 0.005, "{}", m.A());
        }
        assert_relative_eq!(m.A()[(0, 1)], 0.001, max_relative = 1e-15);
        assert!((m.B()[2] - printed_b[2]).abs() <= 0.005, "{}", m.B());
        assert_eq!(m.B()[0], 0.0);
        assert_eq!(m.B()[1], 0.0);
        // f is exactly A x + B u: a2 only enters the linear part.
        for (x, u) in [
            (Vector3::new(0.01, 0.05, 0.3), 4.0),
            (Vector3::new(-0.0, -0.1, 7.0), -9.0),
        ] {
            let lin = m.A() * x + m.B() * u;
            assert_relative_eq!(m.f(&x, u), lin, max_relative = 1e-14);
            assert_relative_eq!(m.jacobian(&x, u), m.A(), max_relative = 1e-14);
            let printed = printed_a * x + printed_b * u;
            assert_relative_eq!(m.f(&x, u), printed, max_relative = 2e-3, epsilon = 2e-3);
        }
    }

    #[test]
    fn friction_terms_are_those_of_d7() {
        // Evaluate (D.7)'s two friction terms literally and compare with B * df.
        let p = EhaParams::THESIS;
        let m = NonlinearD::new(p, 0.001).unwrap().with_v_eps(1e-9).unwrap(); // ~ hard sgn
        let (ts, v0, mass) = (0.001, p.v0(), p.mass);
        let beta_ct = p.bulk_modulus * p.leakage;
        for x in [
            Vector3::new(0.0_f64, 0.05, 0.7),
            Vector3::new(0.0, -0.03, 2.0),
        ] {
            let sgn = x[1].signum();
            let d7 = -ts * 2.0 * p.a1 * v0 * x[1] * x[2] * sgn / (mass * v0)
                - ts * beta_ct * (p.a1 * x[1] * x[1] + p.a3) * sgn / (mass * v0);
            assert_relative_eq!(m.B()[2] * m.friction_input(&x), d7, max_relative = 1e-12);
        }
    }

    #[test]
    fn exact_zoh_matches_taylor_substeps_and_is_less_unstable() {
        let p = EhaParams::THESIS;
        let zoh = NonlinearD::exact_zoh(p, 0.001).unwrap();
        // Independent of the Pade exponential: 1000 sub-steps of the 4th-order Taylor step of
        // the augmented system [[Ac, bc], [0, 0]] (error per sub-step ~ (280 rad/s * 1 us)^5).
        let (ac, bc) = continuous_linear(&p);
        let mut aug = Matrix4::zeros();
        aug.fixed_view_mut::<3, 3>(0, 0).copy_from(&ac);
        aug.fixed_view_mut::<3, 1>(0, 3).copy_from(&bc);
        let h = 0.001 / 1000.0;
        let ah = aug * h;
        let step = Matrix4::identity()
            + ah
            + ah * ah / 2.0
            + ah * ah * ah / 6.0
            + ah * ah * ah * ah / 24.0;
        let mut e = Matrix4::identity();
        for _ in 0..1000 {
            e = step * e;
        }
        let phi = e.fixed_view::<3, 3>(0, 0).into_owned();
        let gamma = e.fixed_view::<3, 1>(0, 3).into_owned();
        assert_relative_eq!(zoh.A(), phi, max_relative = 1e-10, epsilon = 1e-13);
        assert_relative_eq!(zoh.B(), gamma, max_relative = 1e-10, epsilon = 1e-16);
        // Cross-checked with scipy.linalg.expm: Phi(3,2) = -79.8886, Gamma(3) = 1.094505.
        assert_relative_eq!(zoh.A()[(2, 1)], -79.8886, max_relative = 1e-5);
        assert_relative_eq!(zoh.B()[2], 1.094505, max_relative = 1e-5);

        let radius = |a: Matrix3<f64>| {
            a.complex_eigenvalues()
                .iter()
                .map(|z| z.norm())
                .fold(0.0, f64::max)
        };
        let euler = NonlinearD::new(p, 0.001).unwrap();
        assert_relative_eq!(radius(euler.A()), 1.0719, max_relative = 1e-4); // docs/plant.md §4.4
        assert_relative_eq!(
            radius(zoh.A()),
            (35.4833_f64 * 0.001).exp(),
            max_relative = 1e-5
        );
    }

    #[test]
    fn bad_inputs_are_named() {
        let p = EhaParams::THESIS;
        assert_eq!(NonlinearD::new(p, 0.0).unwrap_err().field, "ts");
        assert_eq!(NonlinearD::new(p, f64::NAN).unwrap_err().field, "ts");
        let m = NonlinearD::new(p, 0.001).unwrap();
        assert_eq!(m.with_v_eps(-1.0).unwrap_err().field, "v_eps");
        let mut bad = p;
        bad.mass = 0.0;
        assert_eq!(NonlinearD::exact_zoh(bad, 0.001).unwrap_err().field, "mass");
    }
}
