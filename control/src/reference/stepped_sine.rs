//! Stepped sines for frequency response (docs/plant.md §6, Fig. 4.7): a sequence of frequencies,
//! each segment `r = A (1 - cos w (t - t_j))` held for a whole number of periods, so every
//! segment starts and ends at r = 0 with dr = 0. Position and velocity are continuous at the
//! joints (only the acceleration jumps, from `A w_j^2` to `A w_{j+1}^2`), which keeps the
//! transient a segment change excites small. Each segment first runs `settle` periods (the
//! closed loop's transient) and then `cycles` periods to be measured.

use std::f64::consts::TAU;

use super::{RefSample, ReferenceError};

/// One frequency of the sequence and its time window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SineSegment {
    /// Frequency [rad/s].
    pub omega: f64,
    /// Start of the segment (r = 0, dr = 0) [s].
    pub start: f64,
    /// End of the settling periods, start of the measured ones [s].
    pub measure_start: f64,
    /// End of the segment, a whole number of periods after `start` [s].
    pub end: f64,
    /// Settling periods of this segment.
    pub settle_periods: u32,
}

/// Stepped sines of one amplitude. Built once; [`SteppedSine::at`] does not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct SteppedSine {
    amplitude: f64,
    segments: Vec<SineSegment>,
}

/// Most frequencies in one sequence (keeps runs and reports bounded).
pub const MAX_FREQUENCIES: usize = 256;

impl SteppedSine {
    /// `amplitude` A > 0 [m] (r spans [0, 2A]); frequencies `omegas` [rad/s], each finite > 0;
    /// `cycles` >= 1 measured periods per frequency after a settling time of at least
    /// `settle_cycles` periods and at least `settle_min_s` seconds (rounded up to whole periods).
    pub fn new(
        amplitude: f64,
        omegas: &[f64],
        cycles: u32,
        settle_cycles: u32,
        settle_min_s: f64,
    ) -> Result<Self, ReferenceError> {
        let bad = |field, value: f64, expected| {
            Err(ReferenceError::InvalidParameter {
                field,
                value,
                expected,
            })
        };
        if !(amplitude.is_finite() && amplitude > 0.0) {
            return bad("amplitude", amplitude, "a finite amplitude > 0 m");
        }
        if omegas.is_empty() || omegas.len() > MAX_FREQUENCIES {
            return bad(
                "freqs_rad_s",
                omegas.len() as f64,
                "1 to 256 frequencies (this value is the count)",
            );
        }
        if cycles == 0 {
            return bad("cycles", 0.0, "at least 1 measured period per frequency");
        }
        if !(settle_min_s.is_finite() && settle_min_s >= 0.0) {
            return bad("settle_s", settle_min_s, "a finite settling time >= 0 s");
        }
        let mut segments = Vec::with_capacity(omegas.len());
        let mut start = 0.0;
        for (index, &omega) in omegas.iter().enumerate() {
            if !(omega.is_finite() && omega > 0.0) {
                return Err(ReferenceError::InvalidStep {
                    index,
                    field: "freqs_rad_s",
                    value: omega,
                    expected: "a finite frequency > 0 rad/s",
                });
            }
            let period = TAU / omega;
            // Whole periods, so that the segment ends at r = 0, dr = 0.
            let by_time = (settle_min_s / period - 1e-9).ceil().max(0.0) as u32;
            let settle_periods = settle_cycles.max(by_time);
            let measure_start = start + f64::from(settle_periods) * period;
            let end = measure_start + f64::from(cycles) * period;
            segments.push(SineSegment {
                omega,
                start,
                measure_start,
                end,
                settle_periods,
            });
            start = end;
        }
        Ok(Self {
            amplitude,
            segments,
        })
    }

    /// Amplitude A of the sinusoidal part [m] (r = A (1 - cos) spans [0, 2A]).
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }

    /// The segments in time order.
    pub fn segments(&self) -> &[SineSegment] {
        &self.segments
    }

    /// End of the last segment [s].
    pub fn duration(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.end)
    }

    /// r, dr, d2r at t; at rest at 0 before the first segment and after the last.
    /// Allocation-free, O(log n) in the number of frequencies.
    pub fn at(&self, t: f64) -> RefSample {
        if t.is_nan() {
            return RefSample::default();
        }
        let started = self.segments.partition_point(|s| s.start <= t);
        let Some(j) = started.checked_sub(1) else {
            return RefSample::default();
        };
        let s = self.segments[j];
        if t >= s.end {
            return RefSample::default();
        }
        let (w, a) = (s.omega, self.amplitude);
        let (sin, cos) = (w * (t - s.start)).sin_cos();
        RefSample {
            r: a * (1.0 - cos),
            dr: a * w * sin,
            d2r: a * w * w * cos,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Reference;
    use super::super::tests::check_derivatives;
    use super::*;
    use approx::assert_relative_eq;

    fn sweep() -> SteppedSine {
        SteppedSine::new(5e-4, &[5.0, 50.0, 500.0], 3, 2, 0.1).unwrap()
    }

    #[test]
    fn segments_are_whole_periods_and_contiguous() {
        let s = sweep();
        let segs = s.segments();
        assert_eq!(segs.len(), 3);
        assert_eq!(segs[0].start, 0.0);
        for (seg, settle) in segs.iter().zip([2u32, 2, 8]) {
            // 0.1 s at 500 rad/s is 7.96 periods: rounded up to 8; 2 cycles win below.
            assert_eq!(seg.settle_periods, settle, "{seg:?}");
            let period = TAU / seg.omega;
            assert_relative_eq!(
                seg.measure_start - seg.start,
                f64::from(settle) * period,
                max_relative = 1e-12
            );
            assert_relative_eq!(
                seg.end - seg.measure_start,
                3.0 * period,
                max_relative = 1e-12
            );
        }
        for pair in segs.windows(2) {
            assert_eq!(pair[0].end, pair[1].start);
        }
        assert_eq!(s.duration(), segs[2].end);
    }

    #[test]
    fn at_rest_at_every_joint_and_outside() {
        let s = sweep();
        assert_eq!(s.at(-1.0), RefSample::default());
        assert_eq!(s.at(f64::NAN), RefSample::default());
        assert_eq!(s.at(s.duration() + 0.1), RefSample::default());
        for seg in s.segments() {
            for t in [seg.start, seg.end - 1e-12, seg.end] {
                let x = s.at(t);
                assert!(x.r.abs() < 1e-12 && x.dr.abs() < 1e-8, "t = {t}: {x:?}");
            }
            // Half a period in: the peak 2A.
            let mid = seg.start + 0.5 * TAU / seg.omega;
            assert_relative_eq!(s.at(mid).r, 1e-3, max_relative = 1e-9);
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let s = sweep();
        let segs = s.segments().to_vec();
        let r = Reference::SteppedSine(s);
        for seg in &segs {
            let period = TAU / seg.omega;
            // A step small against the period: the truncation error is O((w h)^2) relative,
            // the rounding error of the second difference eps A / h^2.
            let h = period * 1e-4;
            for frac in [0.13, 0.25, 0.5, 0.77, 1.31] {
                check_derivatives(&r, seg.start + frac * period, h, 1e-6);
            }
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let field_of = |e: ReferenceError| match e {
            ReferenceError::InvalidParameter { field, .. } => field,
            ReferenceError::InvalidStep { field, index, .. } => {
                assert_eq!(index, 1);
                field
            }
            other => panic!("unexpected {other}"),
        };
        let e = SteppedSine::new(0.0, &[5.0], 1, 1, 0.0).unwrap_err();
        assert!(e.to_string().contains("amplitude"), "{e}");
        assert_eq!(field_of(e), "amplitude");
        let e = SteppedSine::new(5e-4, &[], 1, 1, 0.0).unwrap_err();
        assert_eq!(field_of(e), "freqs_rad_s");
        let e = SteppedSine::new(5e-4, &[5.0, -3.0], 1, 1, 0.0).unwrap_err();
        assert!(e.to_string().contains("-3"), "{e}");
        assert_eq!(field_of(e), "freqs_rad_s");
        let e = SteppedSine::new(5e-4, &[5.0], 0, 1, 0.0).unwrap_err();
        assert_eq!(field_of(e), "cycles");
        let e = SteppedSine::new(5e-4, &[5.0], 1, 1, f64::NAN).unwrap_err();
        assert_eq!(field_of(e), "settle_s");
    }
}
