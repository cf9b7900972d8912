//! Reference signals (docs/plant.md §6, and a chirp), each giving r, dr/dt and d2r/dt2
//! analytically.
//!
//! [`Reference`] is the one type the loop holds: every kind is validated when it is built and
//! [`Reference::at`] never allocates. Before t = 0 (and at a NaN time) every kind is at rest at
//! its starting value.

mod chirp;
mod error;
mod quasi_step;
mod stepped_sine;
mod table;

use std::f64::consts::TAU;

pub use chirp::Chirp;
pub use error::ReferenceError;
pub use quasi_step::{QuasiStep, StepPoint};
pub use stepped_sine::{MAX_FREQUENCIES, SineSegment, SteppedSine};
pub use table::TableRef;

/// The reference and its first two time derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefSample {
    /// Position [m].
    pub r: f64,
    /// Velocity [m/s].
    pub dr: f64,
    /// Acceleration [m/s^2].
    pub d2r: f64,
}

/// Any reference signal of the project.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// The D.4 test trajectory (docs/plant.md §6): `r = 5 t^2` for 0 < t <= 0.1,
    /// `-5 t^2 + 2 t - 0.1` for 0.1 < t <= 0.2, 0.1 after, all times `scale`
    /// (0.2 gives the 0.02 m version of the figures).
    D4 {
        /// Scale factor on the 0.1 m trajectory, dimensionless (1 = 0.1 m, 0.2 = 0.02 m).
        scale: f64,
    },
    /// A train of steps with quintic ramps (Ch. 4).
    QuasiStep(QuasiStep),
    /// `r = A (1 - cos 2 pi f t)` (Ch. 4).
    Sine {
        /// Amplitude A [m]; r spans [0, 2A].
        amplitude: f64,
        /// Frequency f [Hz], > 0.
        freq_hz: f64,
    },
    /// A trajectory loaded from a table (CSV).
    Table(TableRef),
    /// Stepped sines `A (1 - cos w_j t)` for frequency response (Fig. 4.7).
    SteppedSine(SteppedSine),
    /// A linear chirp `A (1 - cos phi(t))` from f0 to f1, ending at rest.
    Chirp(Chirp),
}

impl Reference {
    /// A validated D.4 trajectory.
    pub fn d4(scale: f64) -> Result<Self, ReferenceError> {
        let r = Self::D4 { scale };
        r.validate()?;
        Ok(r)
    }

    /// A validated sine `A (1 - cos 2 pi f t)`.
    pub fn sine(amplitude: f64, freq_hz: f64) -> Result<Self, ReferenceError> {
        let r = Self::Sine { amplitude, freq_hz };
        r.validate()?;
        Ok(r)
    }

    /// Stable name as used in config files and the CLI.
    pub fn name(&self) -> &'static str {
        match self {
            Self::D4 { .. } => "d4",
            Self::QuasiStep(_) => "quasi_step",
            Self::Sine { .. } => "sine",
            Self::Table(_) => "table",
            Self::SteppedSine(_) => "stepped_sine",
            Self::Chirp(_) => "chirp",
        }
    }

    /// Checks the parameters of the kinds with public fields (the others are valid by
    /// construction).
    pub fn validate(&self) -> Result<(), ReferenceError> {
        match *self {
            Self::D4 { scale } => {
                finite("scale", scale, "a finite scale (1 = 0.1 m, 0.2 = 0.02 m)")
            }
            Self::Sine { amplitude, freq_hz } => {
                finite("amplitude", amplitude, "a finite amplitude [m]")?;
                if freq_hz.is_finite() && freq_hz > 0.0 {
                    Ok(())
                } else {
                    Err(ReferenceError::InvalidParameter {
                        field: "freq_hz",
                        value: freq_hz,
                        expected: "a finite frequency > 0 Hz",
                    })
                }
            }
            Self::QuasiStep(_) | Self::Table(_) | Self::SteppedSine(_) | Self::Chirp(_) => Ok(()),
        }
    }

    /// r, dr/dt and d2r/dt2 at time `t` [s]. Allocation-free.
    pub fn at(&self, t: f64) -> RefSample {
        match self {
            Self::D4 { scale } => d4(*scale, t),
            Self::QuasiStep(q) => q.at(t),
            Self::Sine { amplitude, freq_hz } => sine(*amplitude, *freq_hz, t),
            Self::Table(table) => table.at(t),
            Self::SteppedSine(s) => s.at(t),
            Self::Chirp(c) => c.at(t),
        }
    }
}

fn finite(field: &'static str, value: f64, expected: &'static str) -> Result<(), ReferenceError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ReferenceError::InvalidParameter {
            field,
            value,
            expected,
        })
    }
}

/// D.4 (docs/plant.md §6): two parabolic arcs, peak speed `scale` m/s at t = 0.1 s.
fn d4(scale: f64, t: f64) -> RefSample {
    let (r, dr, d2r) = if t.is_nan() || t <= 0.0 {
        (0.0, 0.0, 0.0)
    } else if t <= 0.1 {
        (5.0 * t * t, 10.0 * t, 10.0)
    } else if t <= 0.2 {
        (-5.0 * t * t + 2.0 * t - 0.1, -10.0 * t + 2.0, -10.0)
    } else {
        (0.1, 0.0, 0.0)
    };
    RefSample {
        r: scale * r,
        dr: scale * dr,
        d2r: scale * d2r,
    }
}

/// `A (1 - cos w t)`, `A w sin w t`, `A w^2 cos w t`; at rest before t = 0.
fn sine(amplitude: f64, freq_hz: f64, t: f64) -> RefSample {
    if t.is_nan() || t <= 0.0 {
        return RefSample::default();
    }
    let w = TAU * freq_hz;
    let (s, c) = (w * t).sin_cos();
    RefSample {
        r: amplitude * (1.0 - c),
        dr: amplitude * w * s,
        d2r: amplitude * w * w * c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Central differences of r against the analytic dr and d2r at t.
    pub(super) fn check_derivatives(reference: &Reference, t: f64, h: f64, tol: f64) {
        let s = reference.at(t);
        let (rp, rm) = (reference.at(t + h).r, reference.at(t - h).r);
        let dr = (rp - rm) / (2.0 * h);
        let d2r = (rp - 2.0 * s.r + rm) / (h * h);
        let scale_dr = 1.0 + s.dr.abs();
        let scale_d2r = 1.0 + s.d2r.abs();
        assert!(
            (dr - s.dr).abs() < tol * scale_dr,
            "t = {t}: dr {} vs fd {dr}",
            s.dr
        );
        assert!(
            (d2r - s.d2r).abs() < tol * scale_d2r,
            "t = {t}: d2r {} vs fd {d2r}",
            s.d2r
        );
    }

    #[test]
    fn d4_derivatives_match_finite_differences() {
        let r = Reference::d4(0.2).unwrap();
        for t in [0.01, 0.05, 0.099, 0.101, 0.15, 0.199, 0.3, 2.0] {
            check_derivatives(&r, t, 1e-4, 1e-6);
        }
    }

    #[test]
    fn d4_shape_and_peak_speed() {
        let r = Reference::d4(0.2).unwrap();
        assert_eq!(r.at(0.0), RefSample::default());
        assert_eq!(r.at(-1.0), RefSample::default());
        assert_eq!(r.at(f64::NAN), RefSample::default());
        // Continuous at the joints, 0.02 m at the end.
        assert_relative_eq!(r.at(0.1).r, 0.01, max_relative = 1e-12);
        assert_relative_eq!(r.at(0.1 + 1e-12).r, 0.01, max_relative = 1e-9);
        assert_relative_eq!(r.at(0.2).r, 0.02, max_relative = 1e-12);
        assert_relative_eq!(r.at(0.2 + 1e-9).r, 0.02, max_relative = 1e-12);
        let peak = (0..=3000)
            .map(|i| r.at(i as f64 * 1e-4).dr)
            .fold(f64::MIN, f64::max);
        assert_relative_eq!(peak, 0.2, max_relative = 1e-12);
        assert_relative_eq!(r.at(0.1).dr, 0.2, max_relative = 1e-12);
        // 1.46 x the 0.137 m/s the pump can deliver (docs/plant.md §6).
        assert_relative_eq!(
            peak / crate::EhaParams::THESIS.max_speed(),
            1.46,
            max_relative = 5e-3
        );
    }

    #[test]
    fn sine_derivatives_and_values() {
        let r = Reference::sine(0.01, 1.0).unwrap();
        for t in [0.01, 0.25, 0.6, 1.3, 2.9] {
            check_derivatives(&r, t, 1e-4, 1e-6);
        }
        assert_relative_eq!(r.at(0.5).r, 0.02, max_relative = 1e-12);
        assert_relative_eq!(r.at(0.25).dr, 0.01 * TAU, max_relative = 1e-12);
        assert_eq!(r.at(-0.1), RefSample::default());
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = Reference::sine(0.01, 0.0).unwrap_err();
        assert!(
            matches!(
                e,
                ReferenceError::InvalidParameter {
                    field: "freq_hz",
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("freq_hz"), "{e}");
        let e = Reference::sine(f64::NAN, 1.0).unwrap_err();
        assert!(matches!(
            e,
            ReferenceError::InvalidParameter {
                field: "amplitude",
                ..
            }
        ));
        let e = Reference::d4(f64::INFINITY).unwrap_err();
        assert!(matches!(
            e,
            ReferenceError::InvalidParameter { field: "scale", .. }
        ));
        // A kind built by hand is caught by validate().
        let hand = Reference::Sine {
            amplitude: 0.01,
            freq_hz: -2.0,
        };
        assert!(hand.validate().is_err());
    }

    #[test]
    fn every_kind_has_a_name() {
        let kinds = [
            Reference::d4(1.0).unwrap(),
            Reference::QuasiStep(QuasiStep::default()),
            Reference::sine(0.01, 1.0).unwrap(),
            Reference::Table(TableRef::from_csv_str("t,r\n0,0\n1,1\n").unwrap()),
            Reference::SteppedSine(SteppedSine::new(5e-4, &[10.0], 1, 1, 0.0).unwrap()),
            Reference::Chirp(Chirp::new(1e-3, 1.0, 5.0, 1.0).unwrap()),
        ];
        let names: Vec<_> = kinds.iter().map(Reference::name).collect();
        assert_eq!(
            names,
            ["d4", "quasi_step", "sine", "table", "stepped_sine", "chirp"]
        );
    }
}
