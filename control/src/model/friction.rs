//! Nonlinear friction of the EHA, (D.4), and the slow drift of its coefficients that stands for
//! the friction uncertainty of D.2.2 (docs/plant.md §3.2).
//!
//! (D.4): `Ff = a1 v^2 + a2 v + a3` for v > 0 and `-a1 v^2 + a2 v - a3` for v < 0, that is
//! `Ff = a2 v + sgn(v) (a1 v^2 + a3)`.

use std::f64::consts::TAU;

use thiserror::Error;

use crate::EhaParams;

/// Velocity scale of the regularised sign, `sgn(v) ~ tanh(v / SGN_REGULARISATION)` [m/s]
/// (docs/plant.md §2.3). The simulator uses it so that the right-hand side stays smooth for RK4.
pub const SGN_REGULARISATION: f64 = 1e-4;

/// `tanh(v / 1e-4)`: the smooth sign used by the truth model.
///
/// Beyond |v / 1e-4| = 22 (2.2 mm/s) `tanh` is exactly +/-1 in f64 (1 - tanh(22) = 1.6e-19),
/// so the library call is skipped there: same result, and most of the time in motion. The
/// scaling is a multiplication by 1e4 (a division would sit on the RK4 critical path).
#[inline(always)]
pub fn regularised_sgn(v: f64) -> f64 {
    const INV_SCALE: f64 = 1.0 / SGN_REGULARISATION;
    let x = v * INV_SCALE;
    if x.abs() >= 22.0 {
        x.signum()
    } else {
        x.tanh()
    }
}

/// The three coefficients of (D.4) at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionCoefficients {
    /// Quadratic coefficient a1 [N s^2/m^2].
    pub a1: f64,
    /// Viscous coefficient a2 [N s/m] (negative on the thesis rig: Stribeck-like fall).
    pub a2: f64,
    /// Coulomb coefficient a3 [N].
    pub a3: f64,
}

impl FrictionCoefficients {
    /// The nominal coefficients of the parameter set.
    pub fn from_params(p: &EhaParams) -> Self {
        Self {
            a1: p.a1,
            a2: p.a2,
            a3: p.a3,
        }
    }

    /// (D.4) with the exact sign; `sgn(0) = 0`, so the force at rest is 0 (the thesis leaves
    /// v = 0 undefined).
    #[inline]
    pub fn force(&self, v: f64) -> f64 {
        let sgn = if v > 0.0 {
            1.0
        } else if v < 0.0 {
            -1.0
        } else {
            0.0
        };
        self.a2 * v + sgn * (self.a1 * v * v + self.a3)
    }

    /// (D.4) with `sgn(v)` regularised as `tanh(v / 1e-4)`, as integrated by the truth model.
    #[inline]
    pub fn force_regularised(&self, v: f64) -> f64 {
        self.a2 * v + regularised_sgn(v) * (self.a1 * v * v + self.a3)
    }
}

/// A friction-drift setting that is not acceptable, named with its value and the accepted range.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("friction drift `{field}` = {value}: expected {expected}")]
pub struct FrictionDriftError {
    /// Setting name: `"amplitude"`, `"freq_hz[i]"` or `"phase[i]"` (i = 0, 1, 2 for a1, a2, a3).
    pub field: &'static str,
    /// The value given: the relative amplitude (dimensionless), a frequency [Hz] or a phase [rad].
    pub value: f64,
    /// What is accepted, in words.
    pub expected: &'static str,
}

/// Slow sinusoidal drift of the friction coefficients (docs/plant.md §3.2):
/// `a_i(t) = a_i (1 + amplitude sin(2 pi f_i t + phi_i))` for (a1, a2, a3).
///
/// The thesis bounds the variation at 10 % (D.2.2), so `amplitude = 0.1` is the uncertain plant
/// and `amplitude = 0` (the default) the nominal one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionDrift {
    /// Relative amplitude of the drift, in [0, 1).
    pub amplitude: f64,
    /// Drift frequencies f_i of (a1, a2, a3) [Hz].
    pub freq_hz: [f64; 3],
    /// Drift phases phi_i of (a1, a2, a3) [rad].
    pub phase: [f64; 3],
}

impl Default for FrictionDrift {
    /// No drift, with the frequencies and phases of docs/plant.md §3.2 ready for a non-zero
    /// amplitude.
    fn default() -> Self {
        Self {
            amplitude: 0.0,
            freq_hz: [0.37, 0.61, 0.83],
            phase: [0.3, 1.9, 4.1],
        }
    }
}

impl FrictionDrift {
    /// The thesis's +/-10 % variation with the default frequencies and phases.
    pub fn thesis_ten_percent() -> Self {
        Self {
            amplitude: 0.10,
            ..Self::default()
        }
    }

    /// Whether the drift changes anything (amplitude not zero).
    pub fn is_active(&self) -> bool {
        self.amplitude != 0.0
    }

    /// Checks every field; the first bad one is named.
    pub fn validate(&self) -> Result<(), FrictionDriftError> {
        if !(self.amplitude.is_finite() && (0.0..1.0).contains(&self.amplitude)) {
            return Err(FrictionDriftError {
                field: "amplitude",
                value: self.amplitude,
                expected: "a finite number in [0, 1) (the coefficients must keep their sign)",
            });
        }
        const FREQ: [&str; 3] = ["freq_hz[0]", "freq_hz[1]", "freq_hz[2]"];
        const PHASE: [&str; 3] = ["phase[0]", "phase[1]", "phase[2]"];
        for i in 0..3 {
            let f = self.freq_hz[i];
            if !(f.is_finite() && f >= 0.0) {
                return Err(FrictionDriftError {
                    field: FREQ[i],
                    value: f,
                    expected: "a finite frequency >= 0 Hz",
                });
            }
            if !self.phase[i].is_finite() {
                return Err(FrictionDriftError {
                    field: PHASE[i],
                    value: self.phase[i],
                    expected: "a finite phase [rad]",
                });
            }
        }
        Ok(())
    }

    /// The multiplicative factors `1 + amplitude sin(2 pi f_i t + phi_i)` of (a1, a2, a3) at t.
    pub fn factors(&self, t: f64) -> [f64; 3] {
        std::array::from_fn(|i| {
            1.0 + self.amplitude * (TAU * self.freq_hz[i] * t + self.phase[i]).sin()
        })
    }

    /// The drifted coefficients `a_i(t)` about the nominal ones.
    pub fn coefficients_at(&self, nominal: &FrictionCoefficients, t: f64) -> FrictionCoefficients {
        let [f1, f2, f3] = self.factors(t);
        FrictionCoefficients {
            a1: nominal.a1 * f1,
            a2: nominal.a2 * f2,
            a3: nominal.a3 * f3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn d4_matches_plant_md_curve_points() {
        // docs/plant.md §2.3: F(0+) = 29 N, minimum 10.7 N at 0.025 m/s, 45.6 N at 0.06 m/s.
        let c = FrictionCoefficients::from_params(&EhaParams::THESIS);
        assert_relative_eq!(c.force(1e-12), 29.0, max_relative = 1e-6);
        assert_relative_eq!(c.force(0.025), 10.7, max_relative = 5e-3);
        assert_relative_eq!(c.force(0.06), 45.6, max_relative = 2e-3);
        // Minimum of a1 v^2 + a2 v + a3 at v = -a2 / (2 a1).
        let v_min = -c.a2 / (2.0 * c.a1);
        assert_relative_eq!(v_min, 0.025, max_relative = 1e-2);
        assert!(c.force(v_min) < c.force(v_min * 0.9) && c.force(v_min) < c.force(v_min * 1.1));
    }

    #[test]
    fn friction_is_odd_and_zero_at_rest() {
        let c = FrictionCoefficients::from_params(&EhaParams::THESIS);
        for v in [1e-6, 1e-3, 0.02, 0.1] {
            assert_eq!(c.force(-v), -c.force(v));
            assert_eq!(c.force_regularised(-v), -c.force_regularised(v));
        }
        assert_eq!(c.force(0.0), 0.0);
        assert_eq!(c.force_regularised(0.0), 0.0);
    }

    #[test]
    fn regularised_sign_converges_to_exact_law_above_the_scale() {
        let c = FrictionCoefficients::from_params(&EhaParams::THESIS);
        // tanh(10) = 1 - 4e-9: at 1 mm/s the two laws agree to ~1e-7 N.
        for v in [1e-3, 0.01, 0.05] {
            assert_relative_eq!(c.force_regularised(v), c.force(v), epsilon = 1e-6);
        }
        // At the regularisation scale the Coulomb part is reduced to tanh(1) = 0.7616.
        let v = SGN_REGULARISATION;
        let expected = c.a2 * v + 1f64.tanh() * (c.a1 * v * v + c.a3);
        assert_relative_eq!(c.force_regularised(v), expected, max_relative = 1e-12);
        // The fast path beyond |v / 1e-4| = 22 is bitwise the library tanh.
        for x in [-1e3, -22.0, -21.99, 0.5, 18.0, 21.99, 22.0, 22.01, 40.0] {
            let v = x * SGN_REGULARISATION;
            assert_eq!(regularised_sgn(v), (v * 1e4).tanh(), "{x}");
            assert_relative_eq!(
                regularised_sgn(v),
                (v / SGN_REGULARISATION).tanh(),
                max_relative = 1e-15
            );
        }
    }

    #[test]
    fn drift_default_is_nominal_and_bounded_when_active() {
        let nominal = FrictionCoefficients::from_params(&EhaParams::THESIS);
        let d = FrictionDrift::default();
        assert!(!d.is_active());
        assert_eq!(d.coefficients_at(&nominal, 1.234), nominal);

        let d = FrictionDrift::thesis_ten_percent();
        d.validate().unwrap();
        // At t = 0 the factors are 1 + 0.1 sin(phi_i).
        let f0 = d.factors(0.0);
        for (f, phi) in f0.iter().zip([0.3f64, 1.9, 4.1]) {
            assert_relative_eq!(*f, 1.0 + 0.1 * phi.sin(), max_relative = 1e-15);
        }
        // Over a long window every factor stays within +/-10 % and gets close to both bounds.
        let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
        for k in 0..20_000 {
            let f = d.factors(k as f64 * 1e-3);
            for i in 0..3 {
                lo[i] = lo[i].min(f[i]);
                hi[i] = hi[i].max(f[i]);
            }
        }
        for i in 0..3 {
            assert!(lo[i] >= 0.9 - 1e-12 && lo[i] < 0.9001, "{lo:?}");
            assert!(hi[i] <= 1.1 + 1e-12 && hi[i] > 1.0999, "{hi:?}");
        }
    }

    #[test]
    fn bad_drift_is_named() {
        let mut d = FrictionDrift::thesis_ten_percent();
        d.amplitude = 1.0;
        assert_eq!(d.validate().unwrap_err().field, "amplitude");
        let mut d = FrictionDrift::default();
        d.freq_hz[1] = f64::NAN;
        let e = d.validate().unwrap_err();
        assert_eq!(e.field, "freq_hz[1]");
        assert!(e.to_string().contains("freq_hz[1]"), "{e}");
        let mut d = FrictionDrift::default();
        d.phase[2] = f64::INFINITY;
        assert_eq!(d.validate().unwrap_err().field, "phase[2]");
    }
}
