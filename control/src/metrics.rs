//! Tracking metrics of a run (docs/plant.md §7) and a percentile helper for timing statistics.
//!
//! `e_k = r_k - x_k` at every control sample. The thesis's "2-norm" (0.0012 for its RSMC on the
//! 0.02 m D.4 reference) behaves like the RMS, not like `sqrt(sum e^2)`: both are reported.

/// Running accumulator of the tracking metrics; [`TrackingMetrics::push`] is O(1) and does not
/// allocate. A non-finite sample makes the affected figures NaN (it is not silently skipped).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingMetrics {
    n: u64,
    sum_sq: f64,
    max_abs_e: f64,
    max_abs_u_commanded: f64,
    max_abs_u_applied: f64,
    saturated: u64,
}

/// `max` that propagates NaN (`f64::max` would drop it).
fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

impl TrackingMetrics {
    /// An empty accumulator (no samples; the same as `Default`).
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample: tracking error `e` [m]; the controller's command `u_commanded` [V]
    /// before the saturation (what docs/plant.md §7 asks for as "max |u| commanded") and
    /// `u_applied` [V], the command written after the saturation and the other limits; whether
    /// the command was saturated.
    pub fn push(&mut self, e: f64, u_commanded: f64, u_applied: f64, saturated: bool) {
        self.n += 1;
        self.sum_sq += e * e;
        self.max_abs_e = max_nan(self.max_abs_e, e.abs());
        self.max_abs_u_commanded = max_nan(self.max_abs_u_commanded, u_commanded.abs());
        self.max_abs_u_applied = max_nan(self.max_abs_u_applied, u_applied.abs());
        self.saturated += u64::from(saturated);
    }

    /// Number of samples N.
    pub fn n(&self) -> u64 {
        self.n
    }

    /// `sqrt(sum e_k^2)` [m] (0 for no samples).
    pub fn error_2norm(&self) -> f64 {
        self.sum_sq.sqrt()
    }

    /// `sqrt(sum e_k^2 / N)` [m]; NaN for no samples.
    pub fn rms(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }

    /// `max |e_k|` [m] (0 for no samples).
    pub fn max_abs_error(&self) -> f64 {
        self.max_abs_e
    }

    /// `max |u_k|` of the controller's command before the saturation [V] (0 for no samples):
    /// above the +/-10 V limit when the controller asks more than the pump can take.
    pub fn max_abs_commanded(&self) -> f64 {
        self.max_abs_u_commanded
    }

    /// `max |u_k|` of the command applied (written, after the saturation) [V] (0 for no
    /// samples): at most the saturation limit.
    pub fn max_abs_applied(&self) -> f64 {
        self.max_abs_u_applied
    }

    /// Number of saturated samples.
    pub fn saturated_count(&self) -> u64 {
        self.saturated
    }

    /// Fraction of samples saturated, in [0, 1]; NaN for no samples.
    pub fn saturated_fraction(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.saturated as f64 / self.n as f64
        }
    }
}

/// Settling time into `|e| <= band`: the time of the first sample from which on every `|e|`
/// stays within the band, i.e. the sample just after the last time `|e|` left it.
///
/// - `Some(t[0])` if the error never leaves the band;
/// - `None` if the last sample is outside (never settles), if the series is empty, or if
///   `band` is not a finite number >= 0.
///
/// Uses the first `min(t.len(), e.len())` samples. A NaN error counts as outside the band.
pub fn settling_time(t: &[f64], e: &[f64], band: f64) -> Option<f64> {
    if !(band.is_finite() && band >= 0.0) {
        return None;
    }
    let n = t.len().min(e.len());
    let inside = |ek: f64| ek.abs() <= band; // false for NaN
    match e[..n].iter().rposition(|&ek| !inside(ek)) {
        None => t.first().copied().filter(|_| n > 0),
        Some(last_out) => t[..n].get(last_out + 1).copied(),
    }
}

/// Nearest-rank percentile of an ascending-sorted slice, `q` a fraction in [0, 1]
/// (0.99 for the 99th percentile): the element of rank `ceil(q N)` (1-based), and the minimum
/// for `q = 0`. So `percentile(s, 1.0)` is the maximum and every result is a member of `s`.
///
/// NaN if `s` is empty, not sorted ascending (or holds NaN), or `q` is outside [0, 1].
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() || !(0.0..=1.0).contains(&q) || !sorted.is_sorted_by(|a, b| a <= b) {
        return f64::NAN;
    }
    let n = sorted.len();
    // q N that is meant to be a whole number (0.99 x 1000) must not round up past it.
    let x = q * n as f64;
    let x = if (x - x.round()).abs() <= 1e-9 * x.max(1.0) {
        x.round()
    } else {
        x.ceil()
    };
    let rank = (x as usize).clamp(1, n);
    sorted[rank - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulator_on_a_hand_series() {
        let mut m = TrackingMetrics::new();
        // e = 3, -4, 0, 0 (sum e^2 = 25), u commanded = 1, -23, 12, 2 and applied (clamped
        // to 10 V) = 1, -10, 10, 2, two saturated.
        for (e, u_cmd, sat) in [
            (3.0, 1.0, false),
            (-4.0, -23.0, true),
            (0.0, 12.0, true),
            (0.0, 2.0, false),
        ] {
            m.push(e, u_cmd, f64::clamp(u_cmd, -10.0, 10.0), sat);
        }
        assert_eq!(m.n(), 4);
        assert_eq!(m.error_2norm(), 5.0);
        assert_eq!(m.rms(), 2.5);
        assert_eq!(m.max_abs_error(), 4.0);
        assert_eq!(m.max_abs_commanded(), 23.0);
        assert_eq!(m.max_abs_applied(), 10.0);
        assert_eq!(m.saturated_count(), 2);
        assert_eq!(m.saturated_fraction(), 0.5);
    }

    #[test]
    fn empty_and_non_finite() {
        let m = TrackingMetrics::new();
        assert_eq!((m.n(), m.error_2norm(), m.max_abs_error()), (0, 0.0, 0.0));
        assert!(m.rms().is_nan() && m.saturated_fraction().is_nan());
        let mut m = TrackingMetrics::new();
        m.push(1.0, 1.0, 1.0, false);
        m.push(f64::NAN, 1.0, 1.0, false);
        m.push(2.0, f64::NAN, 0.0, false);
        assert!(m.rms().is_nan() && m.max_abs_error().is_nan());
        // A non-finite command shows in the commanded figure; 0 V was applied instead.
        assert!(m.max_abs_commanded().is_nan());
        assert_eq!(m.max_abs_applied(), 1.0);
    }

    #[test]
    fn settling_time_on_hand_series() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        // Leaves the band last at 0.3 (|e| = 0.2), inside from 0.4 on.
        let e = [1.0, 0.05, -0.09, 0.2, 0.01, -0.1];
        assert_eq!(settling_time(&t, &e, 0.1), Some(0.4));
        // The band is inclusive.
        assert_eq!(settling_time(&t, &e, 0.2), Some(0.1));
        assert_eq!(settling_time(&t, &e, 1.0), Some(0.0));
        // Outside at the last sample: never settles.
        assert_eq!(settling_time(&t, &e, 0.05), None);
        assert_eq!(
            settling_time(&t, &[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0], 0.1),
            Some(0.3)
        );
        assert_eq!(settling_time(&[], &[], 0.1), None);
        assert_eq!(settling_time(&t, &e, f64::NAN), None);
        assert_eq!(settling_time(&t, &e, -1.0), None);
        // Mismatched lengths: the common prefix.
        assert_eq!(settling_time(&t[..4], &e, 0.1), None);
        assert_eq!(settling_time(&t, &e[..3], 0.1), Some(0.1));
    }

    #[test]
    fn nearest_rank_percentiles() {
        let s = [15.0, 20.0, 35.0, 40.0, 50.0];
        // The classic nearest-rank example: P30 = 20, P40 = 20, P50 = 35, P100 = 50.
        assert_eq!(percentile(&s, 0.30), 20.0);
        assert_eq!(percentile(&s, 0.40), 20.0);
        assert_eq!(percentile(&s, 0.50), 35.0);
        assert_eq!(percentile(&s, 1.0), 50.0);
        assert_eq!(percentile(&s, 0.0), 15.0);
        let many: Vec<f64> = (1..=1000).map(f64::from).collect();
        assert_eq!(percentile(&many, 0.99), 990.0);
        assert_eq!(percentile(&many, 0.999), 999.0);
        assert!(percentile(&[], 0.5).is_nan());
        assert!(percentile(&s, 1.5).is_nan());
        assert!(percentile(&s, f64::NAN).is_nan());
        assert!(percentile(&[2.0, 1.0], 0.5).is_nan());
    }
}
