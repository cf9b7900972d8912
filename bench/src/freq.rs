//! Frequency response from a stepped-sine run: a least-squares sine fit of x_true and of r over
//! the measured periods of each segment, their amplitude ratio and phase difference, and the
//! -3 dB bandwidth (docs/plant.md §7, Fig. 4.7).

use std::f64::consts::PI;

use eha_control::reference::SineSegment;
use nalgebra::{Matrix4, Vector4};
use serde::Serialize;

use crate::series::Series;

/// `c0 + c1 (t - tm) + a sin(w t') + b cos(w t')` fitted to samples, t' = t - segment start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SineFit {
    /// Amplitude `sqrt(a^2 + b^2)`.
    pub amplitude: f64,
    /// Phase phi of `amplitude cos(w t' + phi)` [rad].
    pub phase: f64,
    /// Mean level c0.
    pub offset: f64,
    /// RMS of the residual, to judge how sinusoidal the signal was.
    pub residual_rms: f64,
}

/// Least-squares fit of a sine of known frequency `omega` [rad/s] plus a constant and a linear
/// trend (what is left of a slow transient) to `(t, v)` with `t` in `[from, to)`; `t0` is the
/// phase origin. None with fewer than 8 samples or a singular fit.
pub fn fit_sine(t: &[f64], v: &[f64], omega: f64, t0: f64, from: f64, to: f64) -> Option<SineFit> {
    let lo = t.partition_point(|&x| x < from);
    let hi = t.partition_point(|&x| x < to);
    if hi < lo + 8 {
        return None;
    }
    let tm = 0.5 * (from + to);
    let basis = |x: f64| {
        let (s, c) = (omega * (x - t0)).sin_cos();
        Vector4::new(1.0, x - tm, s, c)
    };
    let mut ata = Matrix4::<f64>::zeros();
    let mut atb = Vector4::<f64>::zeros();
    for i in lo..hi {
        let phi = basis(t[i]);
        ata += phi * phi.transpose();
        atb += phi * v[i];
    }
    let coef = ata.lu().solve(&atb)?;
    if !coef.iter().all(|c| c.is_finite()) {
        return None;
    }
    let sq: f64 = (lo..hi)
        .map(|i| (v[i] - basis(t[i]).dot(&coef)).powi(2))
        .sum();
    let (a, b) = (coef[2], coef[3]);
    // a sin + b cos = M cos(w t' + phi) with M cos phi = b, M sin phi = -a.
    Some(SineFit {
        amplitude: a.hypot(b),
        phase: (-a).atan2(b),
        offset: coef[0],
        residual_rms: (sq / (hi - lo) as f64).sqrt(),
    })
}

/// One point of a measured frequency response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FreqPoint {
    /// Frequency of the segment [rad/s].
    pub omega: f64,
    /// |X| / |R|.
    pub ratio: f64,
    /// 20 log10 ratio.
    pub ratio_db: f64,
    /// Phase of x against r [deg], unwrapped along the frequencies (first in (-180, 180]).
    pub phase_deg: f64,
    /// Residual of the x fit relative to its amplitude: large when x was not sinusoidal
    /// (saturation, limit cycles).
    pub distortion: f64,
}

/// The response at every segment (segments without enough samples are left out).
pub fn response(s: &Series, segments: &[SineSegment]) -> Vec<FreqPoint> {
    let mut out: Vec<FreqPoint> = Vec::with_capacity(segments.len());
    for seg in segments {
        let fit = |v: &[f64]| fit_sine(&s.t, v, seg.omega, seg.start, seg.measure_start, seg.end);
        let (Some(r), Some(x)) = (fit(&s.r), fit(&s.x_true)) else {
            continue;
        };
        let mut phase = x.phase - r.phase;
        // First point into (-pi, pi]; then each within pi of the previous one.
        let reference = out.last().map_or(0.0, |p| p.phase_deg.to_radians());
        phase -= 2.0 * PI * ((phase - reference) / (2.0 * PI)).round();
        if out.is_empty() && phase <= -PI {
            phase += 2.0 * PI;
        }
        let ratio = x.amplitude / r.amplitude;
        out.push(FreqPoint {
            omega: seg.omega,
            ratio,
            ratio_db: 20.0 * ratio.log10(),
            phase_deg: phase.to_degrees(),
            distortion: x.residual_rms / x.amplitude.max(f64::MIN_POSITIVE),
        });
    }
    out
}

/// Where the response first leaves a band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", content = "rad_s", rename_all = "snake_case")]
pub enum Crossing {
    /// Already outside at the lowest frequency measured.
    Below(f64),
    /// Crosses at this frequency (interpolated linearly in dB against log frequency).
    At(f64),
    /// Inside the band up to the highest frequency measured.
    Above(f64),
}

impl Crossing {
    /// A lower bound of the crossing frequency (the value itself, or the highest frequency
    /// measured); None when it was outside from the start.
    pub fn at_least(self) -> Option<f64> {
        match self {
            Crossing::Below(_) => None,
            Crossing::At(w) | Crossing::Above(w) => Some(w),
        }
    }
}

impl std::fmt::Display for Crossing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Crossing::Below(w) => write!(f, "< {w:.0} rad/s"),
            Crossing::At(w) => write!(f, "{w:.0} rad/s"),
            Crossing::Above(w) => write!(f, "> {w:.0} rad/s"),
        }
    }
}

/// The first frequency where `outside(dB)` holds, interpolated between the last point inside
/// and the first outside, at the band edge `edge_db(previous, next)`.
fn first_crossing(points: &[FreqPoint], outside: impl Fn(f64) -> bool, edge: f64) -> Crossing {
    let Some(i) = points.iter().position(|p| outside(p.ratio_db)) else {
        return Crossing::Above(points.last().map_or(0.0, |p| p.omega));
    };
    if i == 0 {
        return Crossing::Below(points[0].omega);
    }
    let (a, b) = (points[i - 1], points[i]);
    // The edge the step crossed: +edge when going up, -edge when going down.
    let target = if b.ratio_db > a.ratio_db { edge } else { -edge };
    let f = ((target - a.ratio_db) / (b.ratio_db - a.ratio_db)).clamp(0.0, 1.0);
    let (la, lb) = (a.omega.ln(), b.omega.ln());
    Crossing::At((la + f * (lb - la)).exp())
}

/// 20 log10 (1/sqrt 2).
pub const MINUS_3DB: f64 = -3.010_299_956_639_812;

/// -3 dB bandwidth: the first frequency where the ratio falls below 1/sqrt(2).
pub fn bandwidth(points: &[FreqPoint]) -> Crossing {
    first_crossing(points, |db| db < MINUS_3DB, -MINUS_3DB)
}

/// The +/-3 dB band of Fig. 4.7's discussion: the first frequency where |ratio dB| exceeds 3 dB
/// (a resonance peak ends it as a roll-off does).
pub fn band_3db(points: &[FreqPoint]) -> Crossing {
    first_crossing(points, |db| db.abs() > -MINUS_3DB, -MINUS_3DB)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn point(omega: f64, ratio: f64) -> FreqPoint {
        FreqPoint {
            omega,
            ratio,
            ratio_db: 20.0 * ratio.log10(),
            phase_deg: 0.0,
            distortion: 0.0,
        }
    }

    #[test]
    fn fit_recovers_amplitude_phase_offset_despite_a_trend() {
        let (w, t0) = (37.0, 0.3);
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * 1e-3).collect();
        let v: Vec<f64> = t
            .iter()
            .map(|&x| 0.2 + 0.05 * x + 1.5 * (w * (x - t0) - 0.7).cos())
            .collect();
        let f = fit_sine(&t, &v, w, t0, 0.5, 2.5).unwrap();
        assert_relative_eq!(f.amplitude, 1.5, max_relative = 1e-9);
        assert_relative_eq!(f.phase, -0.7, epsilon = 1e-9);
        assert!(f.residual_rms < 1e-9);
        // The offset is the mean level at the window's middle (t = 1.5 s).
        assert_relative_eq!(f.offset, 0.2 + 0.05 * 1.5, max_relative = 1e-9);
        assert!(fit_sine(&t, &v, w, t0, 0.5, 0.505).is_none());
    }

    #[test]
    fn first_order_lag_is_measured_as_its_analytic_response() {
        // x' = a (r - x), r = A (1 - cos w t): steady state |X/R| = a / sqrt(a^2 + w^2),
        // phase -atan(w / a). Integrated finely, sampled at 1 kHz: an independent check of the
        // fit, the phase convention and the windowing.
        let a = 100.0;
        let omegas = [20.0, 100.0, 400.0];
        let plan = eha_control::reference::SteppedSine::new(1e-3, &omegas, 4, 3, 0.1).unwrap();
        let (mut x, dt, sub) = (0.0, 1e-3, 200);
        let mut s = Series::default();
        let n = (plan.duration() / dt).ceil() as usize;
        for k in 0..n {
            let t = k as f64 * dt;
            let r = plan.at(t).r;
            s.t.push(t);
            s.r.push(r);
            s.x_true.push(x);
            let h = dt / sub as f64;
            for j in 0..sub {
                let tj = t + (j as f64 + 0.5) * h;
                x += h * a * (plan.at(tj).r - x);
            }
        }
        let pts = response(&s, plan.segments());
        assert_eq!(pts.len(), 3);
        for p in &pts {
            let w = p.omega;
            assert_relative_eq!(p.ratio, a / (a * a + w * w).sqrt(), max_relative = 2e-3);
            assert_relative_eq!(p.phase_deg, -(w / a).atan().to_degrees(), epsilon = 0.3);
        }
        // Analytic -3 dB point of a first-order lag: w = a.
        let bw = bandwidth(&pts);
        let Crossing::At(w) = bw else {
            panic!("{bw:?}")
        };
        assert!((w - a).abs() < 0.1 * a, "{w}");
    }

    #[test]
    fn bandwidth_interpolates_in_log_frequency() {
        // -3.0103 dB halfway (in dB) between 0 dB at 100 and -6.0206 dB at 400: at 200 rad/s.
        let pts = [point(10.0, 1.0), point(100.0, 1.0), point(400.0, 0.5)];
        let Crossing::At(w) = bandwidth(&pts) else {
            panic!()
        };
        assert_relative_eq!(w, 200.0, max_relative = 1e-9);
        assert_eq!(bandwidth(&pts[..2]), Crossing::Above(100.0));
        assert_eq!(bandwidth(&[point(5.0, 0.5)]), Crossing::Below(5.0));
        assert_eq!(Crossing::Above(100.0).at_least(), Some(100.0));
        assert_eq!(Crossing::Below(5.0).at_least(), None);
    }

    #[test]
    fn a_resonance_peak_ends_the_3db_band_but_not_the_bandwidth() {
        // Peak +6.02 dB at 200: the band edge +3 dB is crossed halfway (in dB) from 100.
        let pts = [
            point(10.0, 1.0),
            point(100.0, 1.0),
            point(200.0, 2.0),
            point(400.0, 0.1),
        ];
        let Crossing::At(w) = band_3db(&pts) else {
            panic!()
        };
        assert_relative_eq!(w, (100.0_f64 * 200.0).sqrt(), max_relative = 1e-3);
        let Crossing::At(bw) = bandwidth(&pts) else {
            panic!()
        };
        assert!(bw > 200.0 && bw < 400.0, "{bw}");
    }
}
