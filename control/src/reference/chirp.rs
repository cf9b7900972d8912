//! A linear chirp `r = A (1 - cos phi(t))`, `phi(t) = 2 pi (f0 t + (f1 - f0) t^2 / (2 T))`:
//! the instantaneous frequency `phi'(t) / 2 pi` sweeps linearly from f0 at t = 0 to f1 at
//! t = T. Like the sine of docs/plant.md §6 it starts at rest at r = 0 (dr = 0; only d2r steps, to
//! `A (2 pi f0)^2`, which is 0 for f0 = 0). After T the sweep goes on at f1 until the phase
//! reaches the next whole turn, where r = 0 and dr = 0 again, and rests there: the signal ends
//! at rest instead of being cut mid-swing.

use std::f64::consts::TAU;

use super::{RefSample, ReferenceError};

/// A validated linear chirp. Copy, allocation-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chirp {
    amplitude: f64,
    f0: f64,
    f1: f64,
    sweep: f64,
    /// Phase at the end of the sweep [rad].
    phase_at_sweep_end: f64,
    /// When the phase reaches the next whole turn after the sweep [s].
    end: f64,
}

impl Chirp {
    /// `amplitude` A > 0 [m] (r spans [0, 2A]); start and end frequencies `f0_hz` >= 0 and
    /// `f1_hz` > 0; sweep time `duration` > 0 [s].
    pub fn new(
        amplitude: f64,
        f0_hz: f64,
        f1_hz: f64,
        duration: f64,
    ) -> Result<Self, ReferenceError> {
        let bad = |field, value, expected| {
            Err(ReferenceError::InvalidParameter {
                field,
                value,
                expected,
            })
        };
        if !(amplitude.is_finite() && amplitude > 0.0) {
            return bad("amplitude", amplitude, "a finite amplitude > 0 m");
        }
        if !(f0_hz.is_finite() && f0_hz >= 0.0) {
            return bad("f0_hz", f0_hz, "a finite start frequency >= 0 Hz");
        }
        if !(f1_hz.is_finite() && f1_hz > 0.0) {
            return bad("f1_hz", f1_hz, "a finite end frequency > 0 Hz");
        }
        if !(duration.is_finite() && duration > 0.0) {
            return bad("duration", duration, "a finite sweep time > 0 s");
        }
        let phase_at_sweep_end = TAU * duration * 0.5 * (f0_hz + f1_hz);
        // The next whole turn at or after the sweep's end (a sweep ending on one stops there).
        let turns = (phase_at_sweep_end / TAU - 1e-12).ceil();
        let end = duration + (TAU * turns - phase_at_sweep_end).max(0.0) / (TAU * f1_hz);
        Ok(Chirp {
            amplitude,
            f0: f0_hz,
            f1: f1_hz,
            sweep: duration,
            phase_at_sweep_end,
            end,
        })
    }

    /// Amplitude A [m]; the signal spans [0, 2A].
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }

    /// Sweep time T [s].
    pub fn sweep_duration(&self) -> f64 {
        self.sweep
    }

    /// When the signal comes to rest for good [s] (T plus less than one period at f1).
    pub fn end(&self) -> f64 {
        self.end
    }

    /// Instantaneous frequency [Hz] at t (0 outside the signal).
    pub fn frequency_at(&self, t: f64) -> f64 {
        if !(t > 0.0 && t < self.end) {
            0.0
        } else if t <= self.sweep {
            self.f0 + (self.f1 - self.f0) * t / self.sweep
        } else {
            self.f1
        }
    }

    /// r, dr/dt, d2r/dt2 at t; at rest at 0 before 0 and after [`Chirp::end`].
    pub fn at(&self, t: f64) -> RefSample {
        if !(t > 0.0 && t < self.end) {
            return RefSample::default();
        }
        // phi, phi', phi''.
        let (phi, dphi, d2phi) = if t <= self.sweep {
            let rate = (self.f1 - self.f0) / self.sweep;
            (
                TAU * (self.f0 * t + 0.5 * rate * t * t),
                TAU * (self.f0 + rate * t),
                TAU * rate,
            )
        } else {
            (
                self.phase_at_sweep_end + TAU * self.f1 * (t - self.sweep),
                TAU * self.f1,
                0.0,
            )
        };
        let (s, c) = phi.sin_cos();
        let a = self.amplitude;
        RefSample {
            r: a * (1.0 - c),
            dr: a * dphi * s,
            d2r: a * (dphi * dphi * c + d2phi * s),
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
    fn derivatives_match_finite_differences() {
        let c = Chirp::new(2e-3, 0.5, 20.0, 2.0).unwrap();
        let r = Reference::Chirp(c);
        // Inside the sweep, and in the run-out at f1 after it (h small against 1/f1 = 50 ms).
        for t in [0.013, 0.3, 0.77, 1.2, 1.61, 1.999, 2.004, 2.01] {
            check_derivatives(&r, t, 1e-5, 1e-5);
        }
    }

    #[test]
    fn starts_and_ends_at_rest() {
        let c = Chirp::new(1e-3, 1.0, 10.0, 1.3).unwrap();
        assert_eq!(c.at(0.0), RefSample::default());
        assert_eq!(c.at(-1.0), RefSample::default());
        assert_eq!(c.at(f64::NAN), RefSample::default());
        // Just after the start: r ~ A (2 pi f0 t)^2 / 2, dr ~ A (2 pi f0)^2 t.
        let t = 1e-6;
        let w0 = TAU * 1.0;
        assert_relative_eq!(c.at(t).dr, 1e-3 * w0 * w0 * t, max_relative = 1e-4);
        // The end is a whole turn: r and dr vanish there and stay at 0.
        let end = c.end();
        assert_eq!(c.frequency_at(0.5 * (1.3 + end)), 10.0);
        assert!(end > 1.3 && end < 1.3 + 0.1 + 1e-12, "end {end}");
        let phase = TAU * 1.3 * 0.5 * (1.0 + 10.0) + TAU * 10.0 * (end - 1.3);
        assert_relative_eq!((phase / TAU).round(), phase / TAU, max_relative = 1e-12);
        let before = c.at(end - 1e-9);
        assert!(
            before.r.abs() < 1e-12 && before.dr.abs() < 1e-6,
            "{before:?}"
        );
        assert_eq!(c.at(end + 1e-3), RefSample::default());
    }

    #[test]
    fn the_frequency_sweeps_linearly_and_the_peaks_are_2a() {
        let (f0, f1, sweep) = (2.0, 12.0, 3.0);
        let c = Chirp::new(5e-4, f0, f1, sweep).unwrap();
        assert_relative_eq!(c.frequency_at(1.5), 7.0, max_relative = 1e-12);
        // 21 whole turns end exactly at T: no run-out.
        assert_relative_eq!(c.end(), sweep, max_relative = 1e-12);
        assert_eq!(c.frequency_at(sweep + 0.01), 0.0);
        // Count the whole turns of r = A (1 - cos phi) from samples: r returns to 0 once a turn.
        // The sweep's phase is 2 pi T (f0 + f1) / 2 = 21 turns here.
        let dt = 1e-5;
        let (mut minima, mut peak) = (0, 0.0_f64);
        let mut prev = (c.at(0.0).r, c.at(dt).r);
        let n = (sweep / dt) as usize;
        for i in 2..=n {
            let r = c.at(i as f64 * dt).r;
            if prev.1 < prev.0 && prev.1 <= r {
                minima += 1;
            }
            peak = peak.max(r);
            prev = (prev.1, r);
        }
        assert_eq!(
            minima, 20,
            "whole turns inside the sweep, less the one ending at T"
        );
        assert_relative_eq!(peak, 1e-3, max_relative = 1e-6);
    }

    #[test]
    fn bad_parameters_are_named() {
        let field_of = |e: ReferenceError| match e {
            ReferenceError::InvalidParameter { field, .. } => field,
            other => panic!("unexpected {other}"),
        };
        assert_eq!(
            field_of(Chirp::new(0.0, 1.0, 2.0, 1.0).unwrap_err()),
            "amplitude"
        );
        assert_eq!(
            field_of(Chirp::new(1e-3, -1.0, 2.0, 1.0).unwrap_err()),
            "f0_hz"
        );
        assert_eq!(
            field_of(Chirp::new(1e-3, 1.0, 0.0, 1.0).unwrap_err()),
            "f1_hz"
        );
        assert_eq!(
            field_of(Chirp::new(1e-3, 1.0, 2.0, f64::NAN).unwrap_err()),
            "duration"
        );
        let e = Chirp::new(1e-3, 1.0, 2.0, -1.0).unwrap_err();
        assert!(
            e.to_string().contains("duration") && e.to_string().contains("-1"),
            "{e}"
        );
    }
}
