//! Fast peak gain of the closed loop (C.14) and its gradient with respect to K, for the search
//! loops (thousands of evaluations). Fixed-size matrices, no allocation per frequency point.
//! Every figure it produces is re-checked with eha-control ([`HinfProblem::verify`]).
//!
//! Peak: `sigma_max(T(e^{j theta}))` on a grid (theta = 0, log-spaced points up to pi, and
//! the angle of every closed-loop pole with points either side at its half-power width, so
//! lightly damped resonances are sampled), the best local maxima refined by golden-section
//! search.
//!
//! Gradient: with `T = C R B + D`, `R = (zI - A)^-1` and (C.14)'s
//! `A = Abar + Bbar K Cbar`, `B = B1bar + Bbar K Dbar`, `C = E + F K Cbar`, `D = D0 + F K Dbar`,
//!
//! ```text
//!     dT = dC R B + C R dA R B + C R dB + dD = (F + C R Bbar) dK (Cbar R B + Dbar),
//! ```
//!
//! so for a simple largest singular value `sigma = u' T v` (u, v its singular vectors),
//! `d sigma / dK_i = Re(alpha beta_i)` with `alpha = u' (F + C R Bbar)` (a scalar: one input)
//! and `beta = (Cbar R B + Dbar) v`. At a peak, d sigma / d theta = 0, so the frequency shift
//! does not enter (envelope theorem); where two peaks are equal the function has a kink and
//! this is the gradient of the one found.

use nalgebra::{Complex, Matrix5, SMatrix, Vector3, Vector5};

use super::plant::{ClosedLoop, HinfProblem};
use super::weights::Z_ROWS;
use eha_control::model::design::eigenvalues;

type C64 = Complex<f64>;

/// Log-spaced grid points from `1e-5 pi` to `pi`.
const GRID_POINTS: usize = 160;
/// Local maxima of the grid refined by golden section.
const REFINED_MAXIMA: usize = 3;

/// The peak gain of a stable closed loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Peak {
    pub(crate) gamma: f64,
    /// Normalised frequency `theta = w Ts` in `[0, pi]`.
    pub(crate) theta: f64,
    pub(crate) spectral_radius: f64,
}

/// `T(e^{j theta})`, the intermediate `R B` and the LU factors of `zI - A`.
type Response = (
    SMatrix<C64, Z_ROWS, 3>,
    SMatrix<C64, 5, 3>,
    nalgebra::LU<C64, nalgebra::U5, nalgebra::U5>,
);

fn response(cl: &ClosedLoop, theta: f64) -> Option<Response> {
    let z = C64::from_polar(1.0, theta);
    let m: Matrix5<C64> = Matrix5::identity() * z - cl.a.map(|v| C64::new(v, 0.0));
    let lu = m.lu();
    let rb = lu.solve(&cl.b.map(|v| C64::new(v, 0.0)))?;
    let t = cl.c.map(|v| C64::new(v, 0.0)) * rb + cl.d.map(|v| C64::new(v, 0.0));
    Some((t, rb, lu))
}

fn sigma_max(t: &SMatrix<C64, Z_ROWS, 3>) -> f64 {
    t.singular_values().max()
}

/// sigma_max at theta; +inf if the resolvent is singular (a pole on the unit circle).
fn sigma_at(cl: &ClosedLoop, theta: f64) -> f64 {
    response(cl, theta).map_or(f64::INFINITY, |(t, _, _)| sigma_max(&t))
}

/// The peak gain of the closed loop with gain `k`, or `None` when it is not Schur stable (or
/// its eigenvalues cannot be computed).
pub(crate) fn peak(problem: &HinfProblem, k: &[f64; 3]) -> Option<Peak> {
    let cl = problem.closed_loop(k);
    let poles = eigenvalues(&cl.a).ok()?;
    let spectral_radius = poles.iter().map(|z| z.norm()).fold(0.0, f64::max);
    if spectral_radius.is_nan() || spectral_radius >= 1.0 {
        return None;
    }
    let pi = std::f64::consts::PI;
    let mut grid: Vec<f64> = Vec::with_capacity(GRID_POINTS + 1 + 7 * poles.len());
    grid.push(0.0);
    let (lo, hi) = ((1e-5f64).ln(), 0.0f64);
    for i in 0..GRID_POINTS {
        let s = lo + (hi - lo) * i as f64 / (GRID_POINTS - 1) as f64;
        grid.push(pi * s.exp());
    }
    for p in &poles {
        let (r, angle) = (p.norm(), p.arg().abs());
        if r == 0.0 {
            continue;
        }
        let width = (1.0 - r).max(1e-12);
        for m in [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0] {
            let t = angle + m * width;
            if (0.0..=pi).contains(&t) {
                grid.push(t);
            }
        }
    }
    grid.sort_by(f64::total_cmp);
    grid.dedup();
    let values: Vec<f64> = grid.iter().map(|&t| sigma_at(&cl, t)).collect();
    if values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // Local maxima, largest first.
    let last = grid.len() - 1;
    let mut maxima: Vec<usize> = (0..=last)
        .filter(|&i| {
            let left = if i == 0 {
                f64::NEG_INFINITY
            } else {
                values[i - 1]
            };
            let right = if i == last {
                f64::NEG_INFINITY
            } else {
                values[i + 1]
            };
            values[i] >= left && values[i] >= right
        })
        .collect();
    maxima.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    let mut best = Peak {
        gamma: values[maxima[0]],
        theta: grid[maxima[0]],
        spectral_radius,
    };
    for &i in maxima.iter().take(REFINED_MAXIMA) {
        // Bracket by the neighbours; at the ends mirror about 0 or pi (|T| is even there).
        let lo = if i == 0 { -grid[1] } else { grid[i - 1] };
        let hi = if i == last {
            2.0 * pi - grid[last - 1]
        } else {
            grid[i + 1]
        };
        let fold = |t: f64| {
            if t < 0.0 {
                -t
            } else if t > pi {
                2.0 * pi - t
            } else {
                t
            }
        };
        let (value, theta) = golden_max(|t| sigma_at(&cl, fold(t)), lo, grid[i], values[i], hi);
        if value > best.gamma {
            best.gamma = value;
            best.theta = fold(theta);
        }
    }
    Some(best)
}

/// Golden-section search for the maximum inside `lo < mid < hi` with `f(mid) >= f(lo), f(hi)`.
fn golden_max(
    f: impl Fn(f64) -> f64,
    mut lo: f64,
    mut mid: f64,
    mut f_mid: f64,
    mut hi: f64,
) -> (f64, f64) {
    const RATIO: f64 = 0.381_966_011_250_105_1;
    for _ in 0..120 {
        if hi - lo <= 1e-11 * mid.abs().max(1e-7) {
            break;
        }
        let x = if hi - mid > mid - lo {
            mid + RATIO * (hi - mid)
        } else {
            mid - RATIO * (mid - lo)
        };
        let fx = f(x);
        if fx > f_mid {
            if x > mid {
                lo = mid;
            } else {
                hi = mid;
            }
            mid = x;
            f_mid = fx;
        } else if x > mid {
            hi = x;
        } else {
            lo = x;
        }
    }
    (f_mid, mid)
}

/// The largest singular value of T and its singular vectors `T v = sigma u`, from the real
/// SVD of the embedding `[[Re T, -Im T], [Im T, Re T]]` (every singular value of T twice):
/// if `[a; b] -> sigma [c; d]` then `v = a + j b`, `u = c + j d`. nalgebra 0.35's complex SVD
/// *with vectors* loses accuracy on nearly rank-one matrices (4e-8 relative seen here), the
/// real one does not.
fn top_singular_triplet(
    t: &SMatrix<C64, Z_ROWS, 3>,
) -> Option<(f64, SMatrix<C64, Z_ROWS, 1>, Vector3<C64>)> {
    const { assert!(Z_ROWS == 3) };
    let m = SMatrix::<f64, 6, 6>::from_fn(|i, j| {
        let x = t[(i % Z_ROWS, j % 3)];
        match (i < Z_ROWS, j < 3) {
            (true, true) | (false, false) => x.re,
            (true, false) => -x.im,
            (false, true) => x.im,
        }
    });
    let svd = m.svd(true, true);
    let (i, sigma) = svd
        .singular_values
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    let (uu, vt) = (svd.u?, svd.v_t?);
    let u = SMatrix::<C64, Z_ROWS, 1>::from_fn(|r, _| C64::new(uu[(r, i)], uu[(r + Z_ROWS, i)]));
    let v = Vector3::from_fn(|r, _| C64::new(vt[(i, r)], vt[(i, r + 3)]));
    Some((sigma, u, v))
}

/// `d sigma_max(T(e^{j theta})) / dK` at a fixed theta (see the module documentation), with
/// the value itself.
pub(crate) fn gradient_at(
    problem: &HinfProblem,
    k: &[f64; 3],
    theta: f64,
) -> Option<(f64, [f64; 3])> {
    let cl = problem.closed_loop(k);
    let (t, rb, lu) = response(&cl, theta)?;
    let (sigma, u, v) = top_singular_triplet(&t)?;
    let aug = problem.augmented();
    let to_c = |m: f64| C64::new(m, 0.0);
    let bbar: Vector5<C64> = aug.bbar.map(to_c);
    let r_bbar = lu.solve(&bbar)?;
    let f: SMatrix<C64, Z_ROWS, 1> = problem.output().F.map(to_c);
    let left = f + cl.c.map(to_c) * r_bbar; // F + C R Bbar
    let alpha = (u.adjoint() * left)[0];
    let right = aug.cbar.map(to_c) * rb + aug.dbar.map(to_c); // Cbar R B + Dbar
    let beta: Vector3<C64> = right * v;
    Some((sigma, [0, 1, 2].map(|j| (alpha * beta[j]).re)))
}
