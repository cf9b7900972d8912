//! Tracking metrics of one run (docs/plant.md §7), computed from its recording.

use eha_control::metrics::{TrackingMetrics, settling_time};
use serde::Serialize;

use crate::series::Series;

/// The docs/plant.md §7 figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tracking {
    /// sqrt(sum e_k^2) [m].
    pub sqrt_sum_e2: f64,
    /// sqrt(sum e_k^2 / N) [m], what the thesis calls its "2-norm".
    pub rms: f64,
    /// max |e_k| [m].
    pub max_abs_e: f64,
    /// max |e| as a percentage of the reference's travel (max r - min r), as C.4 states it.
    pub max_e_percent_of_travel: f64,
    /// Time from `settle_from` until |e| stays within `settle_band` [s]; None when it does
    /// not settle within the run or the scenario has no settling time.
    pub settling_time: Option<f64>,
    /// When the settling time is counted from [s] (the scenario's; None: no settling time).
    pub settle_from: Option<f64>,
    /// Half-width of the settling band [m].
    pub settle_band: f64,
    /// max |u| the controller commanded, before the saturation [V] (docs/plant.md §7).
    pub max_abs_u_commanded: f64,
    /// max |u| applied (written after the saturation) [V]: at most the limit.
    pub max_abs_u_applied: f64,
    /// Fraction of the samples (0 to 1) whose command reached the saturation.
    pub saturated_fraction: f64,
    /// Samples the figures are computed over.
    pub samples: u64,
}

/// Computes the figures; `settle_from` None: no settling time (e.g. a sine).
pub fn tracking(s: &Series, settle_from: Option<f64>, settle_band: f64) -> Tracking {
    let mut m = TrackingMetrics::new();
    for i in 0..s.len() {
        m.push(s.e[i], s.u_raw[i], s.u[i], s.saturated[i]);
    }
    let (lo, hi) =
        s.r.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            });
    let travel = hi - lo;
    let settling = settle_from.and_then(|from| {
        let first = s.t.partition_point(|&t| t < from);
        settling_time(&s.t[first..], &s.e[first..], settle_band).map(|t| t - from)
    });
    Tracking {
        sqrt_sum_e2: m.error_2norm(),
        rms: m.rms(),
        max_abs_e: m.max_abs_error(),
        max_e_percent_of_travel: if travel > 0.0 {
            100.0 * m.max_abs_error() / travel
        } else {
            f64::NAN
        },
        settling_time: settling,
        settle_from,
        settle_band,
        max_abs_u_commanded: m.max_abs_commanded(),
        max_abs_u_applied: m.max_abs_applied(),
        saturated_fraction: m.saturated_fraction(),
        samples: m.n(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn series(e: &[f64]) -> Series {
        let n = e.len();
        Series {
            t: (0..n).map(|i| i as f64 * 0.1).collect(),
            r: (0..n).map(|i| if i >= 2 { 0.01 } else { 0.0 }).collect(),
            y: vec![0.0; n],
            x_true: vec![0.0; n],
            e: e.to_vec(),
            u_raw: (0..n).map(|i| if i == 2 { -14.5 } else { 1.0 }).collect(),
            u: (0..n).map(|i| if i == 2 { -10.0 } else { 1.0 }).collect(),
            saturated: (0..n).map(|i| i == 2).collect(),
        }
    }

    #[test]
    fn figures_of_a_hand_series() {
        // e = 0, 0, 3, -4, 0.1, 0.05 (mm): sum e^2 = 25.0125 mm^2.
        let s = series(&[0.0, 0.0, 3e-3, -4e-3, 1e-4, 5e-5]);
        let m = tracking(&s, Some(0.15), 2e-4);
        assert_relative_eq!(m.sqrt_sum_e2, 25.0125e-6_f64.sqrt(), max_relative = 1e-12);
        assert_relative_eq!(m.rms, (25.0125e-6_f64 / 6.0).sqrt(), max_relative = 1e-12);
        assert_eq!(m.max_abs_e, 4e-3);
        assert_relative_eq!(m.max_e_percent_of_travel, 40.0, max_relative = 1e-12);
        // Inside the band for good from t = 0.4 s, counted from 0.15 s.
        assert_relative_eq!(m.settling_time.unwrap(), 0.25, max_relative = 1e-12);
        assert_eq!(m.max_abs_u_commanded, 14.5);
        assert_eq!(m.max_abs_u_applied, 10.0);
        assert_relative_eq!(m.saturated_fraction, 1.0 / 6.0);
        assert_eq!(m.samples, 6);
        assert_eq!(tracking(&s, None, 0.0).settling_time, None);
        // Never back inside a tighter band before the end.
        assert_eq!(tracking(&s, Some(0.0), 1e-5).settling_time, None);
    }
}
