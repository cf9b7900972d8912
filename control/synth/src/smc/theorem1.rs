//! Theorem 1 of Appendix D: the robust sliding surface from the LMI (D.18) with the coupling
//! `P Y = I` (D.19), solved by cone complementarity linearisation (Remark 4).
//!
//! ```text
//! [ -P                       *                     *   ]
//! [ A11 - A12 C              psi U2'G G'U2 - Y     *   ]  < 0,   P Y = I,   P, Y, psi > 0.  (D.18)
//! [ H1 U2 - H1 U1 C          0                     -psi]
//! ```
//!
//! With `Y = P^-1` this is, by Lemma 1 (Xie 1996) and two Schur complements (D.21)-(D.25),
//! the quadratic stability of the uncertain sliding dynamics (D.17) for every `|D| <= 1`.
//!
//! **What it does not do** (docs/thesis-inconsistencies.md §9): the friction uncertainty is
//! matched, `U2'G = 0` for the Euler model (5e-5 for the ZOH model), so the `psi` terms only ask
//! for a large enough `psi` and (D.18) reduces to "`A11 - A12 C` is Schur stable": it does not
//! determine `C`. Any stabilising surface, the thesis's included, is a Theorem 1 solution; which
//! one the CCL returns depends on its starting point. See [`super::disc`] for a requirement
//! that does determine it.
//!
//! **Certificate.** For a fixed `C`, the congruence `diag(Y, I, I)` of (D.18) with
//! `P = Y^-1` gives the LMI in `(Y, psi)` alone
//!
//! ```text
//! [ -Y                 *                    *   ]
//! [ (A11 - A12 C) Y    psi U2'GG'U2 - Y     *   ]  < 0,   Y >= I (scale; (D.18) is homogeneous)
//! [ (H1U2 - H1U1 C) Y  0                    -psi]
//! ```
//!
//! which is feasible iff `C` satisfies Theorem 1; its solution with `P := Y^-1` satisfies
//! (D.18) and (D.19) exactly. [`theorem1_certificate`] solves it; the CCL accepts a point as
//! soon as its `C` has a certificate. (The same congruence with `W = C Y` makes the whole of
//! Theorem 1 convex: that is the disc-region design with centre 0 and radius 1.)
//!
//! **Decay rate** ([`robust_surface_theorem1_decay`]). Because (D.18) alone does not determine
//! `C`, the CCL may return any stabilising surface; on the ZOH model it returned
//! `C = [14.1 1012.4]`, sliding eigenvalue 0.999986 (a 72 s time constant), which leaves the
//! piston millimetres off the D.4 target for the whole run. The decay-rate form asks every
//! eigenvalue of (D.17), for every `|D| <= 1`, inside `|z| < rho`: `Acl(D)' P Acl(D) < rho^2 P`
//! in place of (D.21)'s `< P`. Applying Lemma 1 and the Schur complements (D.21)-(D.25) to
//! `(Acl(D) / rho)` and the congruence `diag(I, rho I, rho I)` (with `psi` renamed
//! `rho^2 psi`) gives (D.18) with `Y` replaced by `rho^2 Y` in the (2,2) block:
//!
//! ```text
//! [ -P                       *                          *   ]
//! [ A11 - A12 C              psi U2'G G'U2 - rho^2 Y    *   ]  < 0,   P Y = I.   (D.18 rho)
//! [ H1 U2 - H1 U1 C          0                          -psi]
//! ```
//!
//! still affine in `(P, Y, psi, C)` with the same coupling (D.19), so the CCL of Remark 4 is
//! unchanged. The CCL accepts the first `C` with a certificate, which for the disc alone is a
//! near-deadbeat surface; an optional bound on the per-sample gain `|C diag(Ts^2, Ts)|`
//! (`[[I, Cs'], [Cs, g^2]] >= 0` in the scaled coordinates below) keeps it moderate. Its solutions satisfy (D.18) itself (the (2,2) block only grows from
//! `-rho^2 Y` to `-Y`), and the returned design carries a certificate of plain Theorem 1.
//!
//! Why not stop on `trace(P Y) = n` alone: (D.18) has no stability margin, and on the EHA the
//! linearised CCL reaches `P Y = I` in one step at a boundary point. Measured: for the Euler
//! model it ends at `C = [-0.17 695.5]`, whose sliding dynamics have an eigenvalue
//! `1 + 2.4e-7` (`c1 < 0`), which the LMI's strictness margin cannot tell from stable. The
//! certificate stop checks the `C` itself and never returns such a point.

use eha_control::EhaParams;
use nalgebra::{Matrix2, RowVector2, SMatrix, SymmetricEigen};

use super::disc::DiscRegion;
use super::error::SmcError;
use super::regular_form::{DesignModel, PlantModel, RegularForm};
use super::surface::{
    CclLog, Finish, SolverSummary, SurfaceDesign, SurfaceMethod, SurfaceSettings,
    UNCERTAINTY_SAMPLES,
};
use crate::ccl::{CclPair, CclStop, ccl};
use crate::lmi::{Expr, Mat, Problem, Scalar, SolverSettings, Sym, SymBlocks};

/// A point satisfying (D.18) and (D.19) exactly for a given `C`, with its independent check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theorem1Certificate {
    /// `P = Y^-1`.
    pub p: Matrix2<f64>,
    /// `Y > 0` of (D.18), scaled so that `Y >= I` ((D.18) is homogeneous in `(Y, psi)`).
    pub y: Matrix2<f64>,
    /// The multiplier `psi > 0` of the norm-bounded uncertainty in (D.18).
    pub psi: f64,
    /// Largest eigenvalue of the (D.18) matrix at `(P, Y, psi, C)`, evaluated with nalgebra
    /// (< 0).
    pub d18_max_eigenvalue: f64,
    /// Largest eigenvalue of `Acl(D)' P Acl(D) - P` (D.21) over the sampled `D` (< 0).
    pub lyapunov_max_eigenvalue: f64,
    /// Statistics of the SDP in `(Y, psi)` that found the point.
    pub solver: SolverSummary,
}

/// The (D.18) matrix at a point, assembled with nalgebra (independent of the LMI layer).
pub fn d18_matrix(
    rf: &RegularForm,
    p: &Matrix2<f64>,
    y: &Matrix2<f64>,
    psi: f64,
    c: &RowVector2<f64>,
) -> SMatrix<f64, 5, 5> {
    d18_matrix_in_disc(rf, p, y, psi, c, 1.0)
}

/// The (D.18 rho) matrix of the decay-rate form (module doc): (D.18) with `rho^2 Y` in the
/// (2,2) block; `rho = 1` is (D.18).
pub fn d18_matrix_in_disc(
    rf: &RegularForm,
    p: &Matrix2<f64>,
    y: &Matrix2<f64>,
    psi: f64,
    c: &RowVector2<f64>,
    rho: f64,
) -> SMatrix<f64, 5, 5> {
    let acl = rf.sliding_matrix(c);
    let f = rf.uncertainty_output(c);
    let mut m = SMatrix::<f64, 5, 5>::zeros();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-p));
    m.fixed_view_mut::<2, 2>(2, 0).copy_from(&acl);
    m.fixed_view_mut::<2, 2>(0, 2).copy_from(&acl.transpose());
    m.fixed_view_mut::<2, 2>(2, 2)
        .copy_from(&(rf.u2_g * rf.u2_g.transpose() * psi - y * (rho * rho)));
    m.fixed_view_mut::<1, 2>(4, 0).copy_from(&f);
    m.fixed_view_mut::<2, 1>(0, 4).copy_from(&f.transpose());
    m[(4, 4)] = -psi;
    m
}

/// Largest eigenvalue of the symmetric part of a square matrix.
fn max_eigenvalue<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    let d = nalgebra::DMatrix::from_fn(N, N, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
    SymmetricEigen::new(d)
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
}

fn to2(m: &nalgebra::DMatrix<f64>) -> Matrix2<f64> {
    Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
}

/// Solves the fixed-`C` form of Theorem 1 (module doc) and checks the point with nalgebra.
pub fn theorem1_certificate(
    rf: &RegularForm,
    c: &RowVector2<f64>,
    solver: &SolverSettings,
) -> Result<Theorem1Certificate, SmcError> {
    certificate_in_disc(rf, c, 1.0, solver, "Theorem 1 certificate for a fixed C")
}

/// The fixed-`C` form of the decay-rate Theorem 1 (D.18 rho), checked with nalgebra: every
/// eigenvalue of (D.17) for `|D| <= 1` inside `|z| < rho` with a common Lyapunov matrix `P`.
pub fn theorem1_certificate_in_disc(
    rf: &RegularForm,
    c: &RowVector2<f64>,
    rho: f64,
    solver: &SolverSettings,
) -> Result<Theorem1Certificate, SmcError> {
    check_radius(rho)?;
    certificate_in_disc(
        rf,
        c,
        rho,
        solver,
        "decay-rate Theorem 1 certificate for a fixed C",
    )
}

fn check_radius(rho: f64) -> Result<(), SmcError> {
    super::error::check_arg(
        "radius",
        rho,
        |r| r > 0.0 && r <= 1.0,
        "a finite sliding-eigenvalue radius in (0, 1]",
    )
}

fn certificate_in_disc(
    rf: &RegularForm,
    c: &RowVector2<f64>,
    rho: f64,
    solver: &SolverSettings,
    design: &'static str,
) -> Result<Theorem1Certificate, SmcError> {
    let rho2 = rho * rho;
    super::error::check_arg("c[0]", c[0], |_| true, "a finite number")?;
    super::error::check_arg("c[1]", c[1], |_| true, "a finite number")?;
    let acl = rf.sliding_matrix(c);
    // |D| <= 1 includes D = 0: nominal sliding dynamics outside the disc rule any certificate
    // out. Decided here by eigenvalues, not by where the solver stops on an infeasible SDP
    // (Infeasible on most BLAS kernels, NumericalError on OpenBLAS's Nehalem kernel).
    let nominal = acl
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    if nominal >= rho || nominal.is_nan() {
        return Err(SmcError::Lmi {
            design,
            source: crate::lmi::LmiError::Infeasible {
                problem: design.to_owned(),
                involved: vec![format!(
                    "nominal sliding dynamics (D = 0): spectral radius {nominal} >= {rho}"
                )],
                reduced_accuracy: false,
            },
        });
    }
    let f = rf.uncertainty_output(c);
    let eg = rf.u2_g * rf.u2_g.transpose();
    let mut prob = Problem::new(design);
    let y = prob.sym("Y", 2);
    let psi = prob.scalar("psi");
    let lmi = SymBlocks::new(3)
        .set(0, 0, -y)
        .set(1, 0, &acl * y)
        .set(1, 1, psi.times(&eg) - Expr::from(y) * rho2)
        .set(2, 0, &f * y)
        .set(2, 2, -psi);
    let err = SmcError::lmi(design);
    prob.lt0("(D.18) after congruence diag(Y, I, I), P = Y^-1", lmi)
        .map_err(SmcError::lmi(design))?;
    prob.ge0("Y >= I (scale)", Expr::from(y) - Expr::identity(2))
        .map_err(SmcError::lmi(design))?;
    prob.gt0("psi > 0", psi).map_err(SmcError::lmi(design))?;
    let sol = prob.solve(solver).map_err(err)?;
    let yv = to2(&sol.value_sym(y).map_err(SmcError::lmi(design))?);
    let psi_v = sol.value(psi).map_err(SmcError::lmi(design))?;
    let pv = yv.try_inverse().ok_or(SmcError::VerificationFailed {
        design,
        what: "a singular Y, determinant",
        value: yv.determinant(),
        required: 0.0,
    })?;
    let pv = (pv + pv.transpose()) * 0.5;
    certify(rf, c, pv, yv, psi_v, rho, SolverSummary::from(&sol), design)
}

/// The independent check of a candidate `(P, Y = P^-1, psi, C)` for (D.18 rho) and
/// `Acl(D)' P Acl(D) - rho^2 P < 0` ((D.21) for `rho = 1`).
#[allow(clippy::too_many_arguments)]
fn certify(
    rf: &RegularForm,
    c: &RowVector2<f64>,
    p: Matrix2<f64>,
    y: Matrix2<f64>,
    psi: f64,
    rho: f64,
    solver: SolverSummary,
    design: &'static str,
) -> Result<Theorem1Certificate, SmcError> {
    let d18 = max_eigenvalue(&d18_matrix_in_disc(rf, &p, &y, psi, c, rho));
    let lyapunov = UNCERTAINTY_SAMPLES
        .iter()
        .map(|&d| {
            let a = rf.sliding_matrix_uncertain(c, d);
            max_eigenvalue(&(a.transpose() * p * a - p * (rho * rho)))
        })
        .fold(f64::NEG_INFINITY, f64::max);
    if !(d18 < 0.0 && lyapunov < 0.0 && psi > 0.0) {
        return Err(SmcError::VerificationFailed {
            design,
            what: "(D.18) or (D.21) largest eigenvalue",
            value: d18.max(lyapunov),
            required: 0.0,
        });
    }
    Ok(Theorem1Certificate {
        p,
        y,
        psi,
        d18_max_eigenvalue: d18,
        lyapunov_max_eigenvalue: lyapunov,
        solver,
    })
}

/// The variables of the (D.18) problem.
struct Theorem1Vars {
    p: Sym,
    y: Sym,
    psi: Scalar,
    c: Mat,
}

fn theorem1_problem(
    rf: &RegularForm,
    rho: f64,
    max_gain: Option<f64>,
) -> Result<(Problem, Theorem1Vars), SmcError> {
    const DESIGN: &str = "Theorem 1 (D.18)";
    let mut prob = Problem::new(DESIGN);
    let p = prob.sym("P", 2);
    let y = prob.sym("Y", 2);
    let psi = prob.scalar("psi");
    let c = prob.mat("C", 1, 2);
    let eg = rf.u2_g * rf.u2_g.transpose();
    let lmi = SymBlocks::new(3)
        .set(0, 0, -p)
        .set(1, 0, &rf.a11 - &rf.a12 * c)
        .set(1, 1, psi.times(&eg) - Expr::from(y) * (rho * rho))
        .set(2, 0, Expr::constant(&rf.h1_u2) - c * rf.h1_u1)
        .set(2, 2, -psi);
    let name = if rho < 1.0 { "(D.18 rho)" } else { "(D.18)" };
    prob.lt0(name, lmi).map_err(SmcError::lmi(DESIGN))?;
    prob.gt0("P > 0", p).map_err(SmcError::lmi(DESIGN))?;
    prob.gt0("Y > 0", y).map_err(SmcError::lmi(DESIGN))?;
    prob.gt0("psi > 0", psi).map_err(SmcError::lmi(DESIGN))?;
    if let Some(g) = max_gain {
        // [[I, C'], [C, g^2]] >= 0  <=>  |C|^2 <= g^2 (Schur complement).
        let bound = SymBlocks::new(2)
            .set(0, 0, Expr::identity(2))
            .set(1, 0, c)
            .set(1, 1, Expr::scalar(g * g));
        prob.ge0("|C| <= max_gain", bound)
            .map_err(SmcError::lmi(DESIGN))?;
    }
    Ok((prob, Theorem1Vars { p, y, psi, c }))
}

/// Theorem 1 by CCL (Remark 4). The CCL stops as soon as the current `C` has a Theorem 1
/// certificate (so the returned `(P, Y, psi, C)` satisfy (D.18)-(D.19) exactly), or reports
/// [`SmcError::CclNotConverged`]. (D.18) alone leaves `C` free among the stabilising surfaces
/// (module doc): [`robust_surface_theorem1_decay`] is the form that positions the rig.
pub fn robust_surface_theorem1(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    theorem1_ccl(p, ts, model, 1.0, None, settings)
}

/// Theorem 1 with a decay rate: (D.18 rho)-(D.19) by CCL (module doc), every sliding
/// eigenvalue for `|D| <= 1` inside `|z| < rho = region.radius`, verified independently by
/// eigenvalues; the design also carries a certificate of (D.18)-(D.19) as printed.
/// `region.center` must be 0 (a decay-rate disc); `region.max_gain` bounds the per-sample gain
/// `|C diag(Ts^2, Ts)|` ([`super::disc::per_sample_gain`]): without it the CCL stops at the
/// first point of the disc it reaches, which on the EHA is a near-deadbeat surface.
pub fn robust_surface_theorem1_decay(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    region: &DiscRegion,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    super::error::check_arg(
        "center",
        region.center,
        |c| c == 0.0,
        "0 (Theorem 1 with a decay rate: the disc |z| < radius)",
    )?;
    check_radius(region.radius)?;
    if let Some(g) = region.max_gain {
        super::error::check_arg("max_gain", g, |g| g > 0.0, "a finite number > 0")?;
    }
    theorem1_ccl(p, ts, model, region.radius, region.max_gain, settings)
}

fn theorem1_ccl(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    rho: f64,
    max_gain: Option<f64>,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    const DESIGN: &str = "Theorem 1 (D.18)-(D.19) by CCL";
    let plant = PlantModel::new(p, ts, model)?;
    let rf = RegularForm::of(&plant)?;
    // With the decay rate the CCL works in the scaled coordinates of `super::disc`,
    // `z1s = S z1`, `S = diag(1/Ts^2, 1/Ts)`, where `Cs = C S^-1` is of order one (in SI
    // units its entries differ by 1/Ts and the linearised problems stall short of P Y = I).
    // (D.18) is invariant under the congruence `diag(S', S^-1, 1)` (`P = S' Ps S`), and so
    // are the eigenvalues of (D.17); `C = Cs S`. Theorem 1 as printed keeps SI units.
    let scale = rho < 1.0 || max_gain.is_some();
    let (work, to_si) = if scale {
        let s = Matrix2::new(1.0 / (ts * ts), 0.0, 0.0, 1.0 / ts);
        let s_inv = Matrix2::new(ts * ts, 0.0, 0.0, ts);
        let mut scaled = rf;
        scaled.a11 = s * rf.a11 * s_inv;
        scaled.a12 = s * rf.a12;
        scaled.u2_g = s * rf.u2_g;
        scaled.h1_u2 = rf.h1_u2 * s_inv;
        (scaled, s)
    } else {
        (rf, Matrix2::identity())
    };
    let rf_si = rf;
    let rf = work;
    // In the scaled coordinates `|Cs|` is the per-sample gain `super::disc::per_sample_gain`.
    let (prob, vars) = theorem1_problem(&rf, rho, max_gain)?;
    let pair = CclPair {
        x: vars.p,
        y: vars.y,
    };
    let report = ccl(&prob, pair, &settings.ccl, |s| {
        let c = s.value_mat(vars.c)?;
        let c = RowVector2::new(c[(0, 0)], c[(0, 1)]);
        if rf.sliding_matrix(&c).iter().any(|v| !v.is_finite()) {
            return Ok(None);
        }
        Ok(certificate_in_disc(&rf, &c, rho, &settings.solver, DESIGN)
            .ok()
            .map(|cert| (c, cert)))
    })
    .map_err(SmcError::lmi(DESIGN))?;
    let last = &report.last;
    let trace_gap = report.steps.last().map_or(f64::NAN, |s| s.trace_gap);
    let (c, cert) = match (&report.stop, report.accepted) {
        (CclStop::Accepted, Some(found)) => found,
        (stop, _) => {
            return Err(SmcError::CclNotConverged {
                stop: stop.clone(),
                iterations: report.steps.len().saturating_sub(1),
                trace_gap,
            });
        }
    };
    let value = |e: crate::lmi::LmiError| SmcError::Lmi {
        design: DESIGN,
        source: e,
    };
    let (pv, yv) = (
        to2(&last.value_sym(vars.p).map_err(value)?),
        to2(&last.value_sym(vars.y).map_err(value)?),
    );
    let psi = last.value(vars.psi).map_err(value)?;
    let log = CclLog {
        steps: report.steps,
        stop: report.stop,
        trace_gap,
        d18_max_eigenvalue: max_eigenvalue(&d18_matrix_in_disc(&rf, &pv, &yv, psi, &c, rho)),
    };
    // The design's certificate is of Theorem 1 as printed (rho = 1) in SI coordinates:
    // implied by the decay-rate one, but solved and checked on its own.
    let (c, cert) = if scale {
        let c = c * to_si;
        (c, theorem1_certificate(&rf_si, &c, &settings.solver)?)
    } else {
        (c, cert)
    };
    let rf = rf_si;
    let design = Finish {
        p,
        plant: &plant,
        rf: &rf,
        settings,
    }
    .design(
        SurfaceMethod::Theorem1 {
            radius: rho,
            max_gain,
        },
        c,
        Some(SolverSummary::from(last)),
        Some(log),
        Some(cert),
    )?;
    // Independent of the LMIs: the eigenvalues of (D.17) for the sampled D inside the disc.
    let worst = super::disc::worst_distance(&design.regular_form, &c, 0.0)?;
    let gain = super::disc::per_sample_gain(&c, ts);
    if let Some(g) = max_gain
        && gain > g * (1.0 + super::disc::DISC_TOLERANCE)
    {
        return Err(SmcError::VerificationFailed {
            design: DESIGN,
            what: "per-sample gain |C diag(Ts^2, Ts)|",
            value: gain,
            required: g,
        });
    }
    if rho < 1.0 && worst > rho + super::disc::DISC_TOLERANCE {
        return Err(SmcError::VerificationFailed {
            design: DESIGN,
            what: "largest sliding-eigenvalue modulus over the sampled D",
            value: worst,
            required: rho,
        });
    }
    Ok(design)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smc::surface::given_surface;

    const TS: f64 = 1e-3;
    const THESIS_C: [f64; 2] = [1378.1, 170.3];

    fn settings() -> SurfaceSettings {
        SurfaceSettings::default()
    }

    fn round5(x: f64) -> f64 {
        (x * 1e5).round() / 1e5
    }

    /// Issue 3: the thesis's C is feasible for (D.18) with sliding eigenvalues 0.99148 and
    /// 0.83822, in the thesis's coordinates: the printed Euler model with J = I.
    #[test]
    fn thesis_surface_is_feasible_with_the_printed_eigenvalues() {
        let c = RowVector2::new(THESIS_C[0], THESIS_C[1]);
        let d = given_surface(&EhaParams::THESIS, TS, DesignModel::Euler, c, &settings()).unwrap();
        assert_eq!(d.regular_form.j, nalgebra::Matrix3::identity());
        let eig = d.sliding_eigenvalues;
        assert!(eig.iter().all(|z| z.im == 0.0), "{eig:?}");
        assert_eq!([round5(eig[0].re), round5(eig[1].re)], [0.99148, 0.83822]);
        // Independent: the characteristic polynomial of [[1, Ts], [-Ts c1, 1 - Ts c2]] is
        // z^2 - (2 - Ts c2) z + (1 - Ts c2 + Ts^2 c1).
        let (tr, det) = (2.0 - TS * c[1], 1.0 - TS * c[1] + TS * TS * c[0]);
        let disc = (tr * tr - 4.0 * det).sqrt();
        assert!((eig[0].re - (tr + disc) / 2.0).abs() < 1e-12);
        assert!((eig[1].re - (tr - disc) / 2.0).abs() < 1e-12);
        // Feasible for (D.18)-(D.19): a certificate exists and checks out.
        let cert = d.theorem1.expect("the thesis's C satisfies Theorem 1");
        assert!(cert.d18_max_eigenvalue < 0.0 && cert.lyapunov_max_eigenvalue < 0.0);
        assert!((cert.p * cert.y - Matrix2::identity()).abs().max() < 1e-9);
        // Re-evaluated here, not trusted from the struct.
        let again = max_eigenvalue(&d18_matrix(&d.regular_form, &cert.p, &cert.y, cert.psi, &c));
        assert!(again < 0.0, "{again}");
    }

    /// The thesis prints `B2 = 1` (D.41), but a J that scales `z2 = x3 / 1.07` to get it
    /// moves the eigenvalues of the thesis's C to 0.99151 and 0.82627: the printed ones come
    /// from the orthogonal J = I, with `B2 = 1.07`.
    #[test]
    fn printed_eigenvalues_need_the_orthogonal_j_not_b2_equal_one() {
        let plant = PlantModel::new(&EhaParams::THESIS, TS, DesignModel::Euler).unwrap();
        let rf = RegularForm::of(&plant).unwrap();
        assert!((rf.b2 - 1.07).abs() < 1e-12);
        let c = RowVector2::new(THESIS_C[0], THESIS_C[1]);
        let k = 1.0 / rf.b2;
        let scaled = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, k));
        let a_bar = scaled * plant.A * scaled.try_inverse().unwrap();
        assert!(((scaled * plant.B)[2] - 1.0).abs() < 1e-12);
        let a11 = a_bar.fixed_view::<2, 2>(0, 0).into_owned();
        let a12 = a_bar.fixed_view::<2, 1>(0, 2).into_owned();
        let mut eig: Vec<f64> = (a11 - a12 * c)
            .complex_eigenvalues()
            .iter()
            .map(|z| z.re)
            .collect();
        eig.sort_by(|a, b| b.total_cmp(a));
        assert_eq!([round5(eig[0]), round5(eig[1])], [0.99151, 0.82627]);
    }

    #[test]
    fn thesis_surface_is_also_stable_on_the_zoh_model() {
        let c = RowVector2::new(THESIS_C[0], THESIS_C[1]);
        let d = given_surface(&EhaParams::THESIS, TS, DesignModel::Zoh, c, &settings()).unwrap();
        // numpy: 0.99156 and 0.83564 with the rotation J.
        assert_eq!(
            [
                round5(d.sliding_eigenvalues[0].re),
                round5(d.sliding_eigenvalues[1].re)
            ],
            [0.99156, 0.83564]
        );
        assert!(d.theorem1.is_some());
    }

    #[test]
    fn destabilising_surface_has_no_certificate() {
        let p = EhaParams::THESIS;
        let plant = PlantModel::new(&p, TS, DesignModel::Euler).unwrap();
        let rf = RegularForm::of(&plant).unwrap();
        // c2 < 0 puts an eigenvalue outside the unit circle.
        let c = RowVector2::new(1378.1, -50.0);
        assert!(
            rf.sliding_matrix(&c)
                .complex_eigenvalues()
                .iter()
                .any(|z| z.norm() > 1.0)
        );
        let e = theorem1_certificate(&rf, &c, &SolverSettings::default()).unwrap_err();
        assert!(
            matches!(
                &e,
                SmcError::Lmi {
                    source: crate::lmi::LmiError::Infeasible { .. },
                    ..
                }
            ),
            "{e}"
        );
        let d = given_surface(&p, TS, DesignModel::Euler, c, &settings()).unwrap();
        assert!(d.theorem1.is_none() && d.spectral_radius > 1.0);
    }

    /// Issue 3: Theorem 1 solutions satisfy (D.18) when substituted back.
    #[test]
    fn theorem1_solution_satisfies_d18_when_substituted_back() {
        for model in [DesignModel::Euler, DesignModel::Zoh] {
            let d = robust_surface_theorem1(&EhaParams::THESIS, TS, model, &settings()).unwrap();
            let rf = &d.regular_form;
            let cert = d.theorem1.expect("accepted points carry a certificate");
            // (D.19) exactly and (D.18) at that point, evaluated here with nalgebra.
            assert!((cert.p * cert.y - Matrix2::identity()).abs().max() < 1e-9);
            let m = d18_matrix(rf, &cert.p, &cert.y, cert.psi, &d.c);
            let eig = SymmetricEigen::new(m).eigenvalues;
            assert!(eig.iter().all(|&l| l < 0.0), "{model:?}: {eig}");
            // The CCL's own last point satisfies (D.18) too (its P Y = I holds to the gap).
            let log = d.ccl_log.as_ref().unwrap();
            assert_eq!(log.stop, CclStop::Accepted);
            assert!(log.d18_max_eigenvalue < 0.0, "{log:?}");
            assert!(log.steps.last().unwrap().accepted);
            // And the surface is stable for every sampled D.
            assert!(d.spectral_radius < 1.0 && d.robust_spectral_radius < 1.0);
            assert_eq!(
                d.method,
                SurfaceMethod::Theorem1 {
                    radius: 1.0,
                    max_gain: None
                }
            );
            assert!(d.solver.is_some());
        }
    }

    /// Issue 9: Theorem 1 as printed leaves C free (0.999986 on the ZOH model); with the
    /// decay rate the sliding eigenvalues are inside |z| < rho (0.1 s at 1 ms), checked by
    /// eigenvalues over the sampled D, and the design still carries a (D.18)-(D.19)
    /// certificate, re-evaluated here.
    #[test]
    fn decay_rate_theorem1_meets_the_radius_and_still_satisfies_d18() {
        let rho = (-TS / 0.1_f64).exp();
        for model in [DesignModel::Zoh, DesignModel::Euler] {
            let region = DiscRegion {
                center: 0.0,
                radius: rho,
                max_gain: Some(0.5),
            };
            let d =
                robust_surface_theorem1_decay(&EhaParams::THESIS, TS, model, &region, &settings())
                    .unwrap_or_else(|e| panic!("{model:?}: {e}"));
            assert_eq!(
                d.method,
                SurfaceMethod::Theorem1 {
                    radius: rho,
                    max_gain: Some(0.5)
                }
            );
            assert!(super::super::disc::per_sample_gain(&d.c, TS) <= 0.5 * (1.0 + 1e-6));
            let worst = super::super::disc::worst_distance(&d.regular_form, &d.c, 0.0).unwrap();
            assert!(worst <= rho + 1e-6, "{model:?}: {worst} vs {rho}");
            assert!(d.robust_spectral_radius <= rho + 1e-6);
            let cert = d.theorem1.expect("a Theorem 1 certificate");
            assert!((cert.p * cert.y - Matrix2::identity()).abs().max() < 1e-9);
            let m = d18_matrix(&d.regular_form, &cert.p, &cert.y, cert.psi, &d.c);
            let eig = SymmetricEigen::new(m).eigenvalues;
            assert!(eig.iter().all(|&l| l < 0.0), "{model:?}: {eig}");
            let log = d.ccl_log.as_ref().unwrap();
            assert_eq!(log.stop, CclStop::Accepted);
        }
        // A radius outside (0, 1] is a clear error naming it.
        let bad = |center: f64, radius: f64, max_gain: Option<f64>| {
            let region = DiscRegion {
                center,
                radius,
                max_gain,
            };
            robust_surface_theorem1_decay(
                &EhaParams::THESIS,
                TS,
                DesignModel::Zoh,
                &region,
                &settings(),
            )
            .unwrap_err()
        };
        for radius in [0.0, 1.5, f64::NAN] {
            let e = bad(0.0, radius, None);
            assert!(
                matches!(
                    e,
                    SmcError::InvalidArgument {
                        field: "radius",
                        ..
                    }
                ),
                "{radius}: {e}"
            );
        }
        let e = bad(0.5, 0.4, None);
        assert!(
            matches!(
                e,
                SmcError::InvalidArgument {
                    field: "center",
                    ..
                }
            ),
            "{e}"
        );
        let e = bad(0.0, 0.99, Some(-1.0));
        assert!(
            matches!(
                e,
                SmcError::InvalidArgument {
                    field: "max_gain",
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn non_finite_parameters_are_typed_errors() {
        let mut p = EhaParams::THESIS;
        p.a2 = f64::NAN;
        let e = robust_surface_theorem1(&p, TS, DesignModel::Zoh, &settings()).unwrap_err();
        assert!(matches!(e, SmcError::Design(_) | SmcError::Param(_)), "{e}");
        let e = robust_surface_theorem1(
            &EhaParams::THESIS,
            f64::INFINITY,
            DesignModel::Zoh,
            &settings(),
        )
        .unwrap_err();
        assert!(matches!(e, SmcError::Design(_)), "{e}");
        let rf =
            RegularForm::of(&PlantModel::new(&EhaParams::THESIS, TS, DesignModel::Zoh).unwrap())
                .unwrap();
        let e = theorem1_certificate(
            &rf,
            &RowVector2::new(f64::NAN, 1.0),
            &SolverSettings::default(),
        )
        .unwrap_err();
        assert!(
            matches!(e, SmcError::InvalidArgument { field: "c[0]", .. }),
            "{e}"
        );
        let mut s = settings();
        s.ccl.tol = -1.0;
        let e = robust_surface_theorem1(&EhaParams::THESIS, TS, DesignModel::Zoh, &s).unwrap_err();
        assert!(matches!(e, SmcError::Lmi { .. }), "{e}");
    }
}
