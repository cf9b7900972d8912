//! Quasi-step train (docs/plant.md §6, Ch. 4): steps between levels, each taken by a quintic
//! (minimum-jerk) ramp `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`, tau = (t - t_j)/T in [0, 1],
//! which starts and ends with zero velocity and acceleration.

use super::{RefSample, ReferenceError};

/// One step of the train: at `time` [s] the ramp to `level` [m] starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepPoint {
    /// Time at which the ramp to `level` starts [s].
    pub time: f64,
    /// Level reached at the end of the ramp [m].
    pub level: f64,
}

/// Steps with quintic ramps of one duration. Built once; [`QuasiStep::at`] does not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct QuasiStep {
    initial: f64,
    steps: Vec<StepPoint>,
    ramp: f64,
}

impl Default for QuasiStep {
    /// Ch. 4: 0 -> 0.01 m at 0.25 s, -> 0 at 1.25 s, -> 0.01 m at 2.25 s, 50 ms ramps (3 s run).
    fn default() -> Self {
        Self::new(0.0, &[(0.25, 0.01), (1.25, 0.0), (2.25, 0.01)], 0.05)
            .expect("the default train is valid")
    }
}

impl QuasiStep {
    /// `initial` level before the first step, `(time, level)` steps in time order and at
    /// least `ramp` apart (ramps may not overlap), `ramp` duration T > 0 [s].
    pub fn new(initial: f64, steps: &[(f64, f64)], ramp: f64) -> Result<Self, ReferenceError> {
        if !initial.is_finite() {
            return Err(ReferenceError::InvalidParameter {
                field: "initial",
                value: initial,
                expected: "a finite level [m]",
            });
        }
        if !(ramp.is_finite() && ramp > 0.0) {
            return Err(ReferenceError::InvalidParameter {
                field: "ramp",
                value: ramp,
                expected: "a finite ramp duration > 0 s",
            });
        }
        let mut earliest = f64::NEG_INFINITY;
        for (index, &(time, level)) in steps.iter().enumerate() {
            let bad = |field, value, expected| ReferenceError::InvalidStep {
                index,
                field,
                value,
                expected,
            };
            if !time.is_finite() {
                return Err(bad("time", time, "a finite time [s]"));
            }
            if !level.is_finite() {
                return Err(bad("level", level, "a finite level [m]"));
            }
            if time < earliest {
                return Err(ReferenceError::StepOverlap {
                    index,
                    time,
                    earliest,
                });
            }
            earliest = time + ramp;
        }
        let steps = steps
            .iter()
            .map(|&(time, level)| StepPoint { time, level })
            .collect();
        Ok(Self {
            initial,
            steps,
            ramp,
        })
    }

    /// Level before the first step [m].
    pub fn initial(&self) -> f64 {
        self.initial
    }

    /// The steps, in time order and at least one ramp duration apart.
    pub fn steps(&self) -> &[StepPoint] {
        &self.steps
    }

    /// Ramp duration T [s].
    pub fn ramp(&self) -> f64 {
        self.ramp
    }

    /// r, dr, d2r at t. Allocation-free, O(log n) in the number of steps.
    pub fn at(&self, t: f64) -> RefSample {
        let started = self.steps.partition_point(|s| s.time <= t);
        let Some(j) = started.checked_sub(1) else {
            return RefSample {
                r: self.initial,
                dr: 0.0,
                d2r: 0.0,
            };
        };
        let step = self.steps[j];
        let from = if j == 0 {
            self.initial
        } else {
            self.steps[j - 1].level
        };
        let tau = (t - step.time) / self.ramp;
        if tau >= 1.0 {
            return RefSample {
                r: step.level,
                dr: 0.0,
                d2r: 0.0,
            };
        }
        let height = step.level - from;
        let (t2, t3) = (tau * tau, tau * tau * tau);
        RefSample {
            r: from + height * t3 * (10.0 - 15.0 * tau + 6.0 * t2),
            dr: height / self.ramp * 30.0 * t2 * (1.0 - 2.0 * tau + t2),
            d2r: height / (self.ramp * self.ramp) * 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Reference;
    use super::super::tests::check_derivatives;
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn default_train_levels_and_smooth_joints() {
        let q = QuasiStep::default();
        let at = |t| q.at(t);
        assert_eq!(at(0.0), RefSample::default());
        assert_eq!(at(0.25).r, 0.0);
        assert_relative_eq!(at(0.275).r, 0.005, max_relative = 1e-12); // ramp midpoint
        assert_relative_eq!(at(0.3).r, 0.01, max_relative = 1e-12);
        assert_eq!(
            at(1.0),
            RefSample {
                r: 0.01,
                dr: 0.0,
                d2r: 0.0
            }
        );
        assert_relative_eq!(at(1.275).r, 0.005, max_relative = 1e-12);
        assert_eq!(at(2.0).r, 0.0);
        assert_eq!(at(3.0).r, 0.01);
        // Peak speed of a quintic ramp: 15/8 of height / T, at the midpoint.
        assert_relative_eq!(at(0.275).dr, 15.0 / 8.0 * 0.01 / 0.05, max_relative = 1e-12);
        assert_relative_eq!(
            at(1.275).dr,
            -15.0 / 8.0 * 0.01 / 0.05,
            max_relative = 1e-12
        );
        // Zero velocity and acceleration at both ends of a ramp (continuity of the feedforward).
        for t in [0.25, 0.3 - 1e-12, 1.25, 2.3 - 1e-12] {
            let s = at(t);
            assert!(s.dr.abs() < 1e-8 && s.d2r.abs() < 1e-5, "{t}: {s:?}");
        }
    }

    #[test]
    fn quasi_step_derivatives_match_finite_differences() {
        let r = Reference::QuasiStep(QuasiStep::default());
        for t in [0.1, 0.26, 0.27, 0.29, 0.6, 1.26, 1.283, 2.28, 2.9] {
            check_derivatives(&r, t, 1e-6, 1e-5);
        }
    }

    #[test]
    fn bad_trains_are_named() {
        let e = QuasiStep::new(0.0, &[(0.5, 0.01), (0.52, 0.0)], 0.05).unwrap_err();
        assert_eq!(
            e,
            ReferenceError::StepOverlap {
                index: 1,
                time: 0.52,
                earliest: 0.55
            }
        );
        let e = QuasiStep::new(0.0, &[(0.5, 0.01), (0.2, 0.0)], 0.05).unwrap_err();
        assert!(matches!(e, ReferenceError::StepOverlap { index: 1, .. }));
        let e = QuasiStep::new(0.0, &[(0.5, f64::NAN)], 0.05).unwrap_err();
        assert!(
            matches!(
                e,
                ReferenceError::InvalidStep {
                    index: 0,
                    field: "level",
                    ..
                }
            ),
            "{e}"
        );
        let e = QuasiStep::new(0.0, &[], 0.0).unwrap_err();
        assert!(matches!(
            e,
            ReferenceError::InvalidParameter { field: "ramp", .. }
        ));
        // No steps is a constant reference.
        let q = QuasiStep::new(0.003, &[], 0.05).unwrap();
        assert_eq!(q.at(10.0).r, 0.003);
    }
}
