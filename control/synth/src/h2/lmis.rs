//! The LMIs (B.5)-(B.8), corrected as docs/thesis-inconsistencies.md §13 says: the discrete-time H2
//! output-feedback conditions of de Oliveira, Geromel & Bernussou (2002, "Extended H2 and
//! H-infinity norm characterizations and controller parametrizations for discrete-time
//! systems", Int. J. Control 75(9)), Theorem 1 of the thesis's Appendix B.
//!
//! Variables: `P, H, W` symmetric; `X, Y, S, J, Q` (n x n), `L` (nu x n), `F` (n x ny),
//! `R` (nu x ny) general. Minimise `trace(W)` (B.5) subject to
//!
//! ```text
//! (B.6)  [ W   C1 X + D12 L    C1 + D12 R C2 ]
//!        [ *   X + X' - P      I + S' - J    ]  > 0
//!        [ *   *               Y + Y' - H    ]
//!
//! (B.7)  [ P  J  A X + B2 L    A + B2 R C2    B1 + B2 R D21 ]
//!        [ *  H  Q             Y A + F C2     Y B1 + F D21  ]
//!        [ *  *  X + X' - P    I + S' - J     0             ]  > 0
//!        [ *  *  *             Y + Y' - H     0             ]
//!        [ *  *  *             *              I             ]
//!
//! (B.8)  D11 + D12 R D21 = 0
//! ```
//!
//! Where they come from (and why the corrections): with the slack matrix of the extended
//! characterisation partitioned as `G = [X *; U *]`, the first block column of `G^-1` as
//! `[Y'; V']` and `T = [I Y'; 0 V']`, one has `G T = [X I; U 0]`, so
//! `T' G T = [X I; S Y]` with `S = Y X + V U` — hence `V U = S - Y X` (printed `UV`), and the
//! congruence of `G + G' - Pcl` gives the blocks `X + X' - P`, `I + S' - J` and
//! `Y + Y' - H` (printed `Y + X' - H` in (B.7)); `T' Pcl T = [P J; J' H]` makes P and H
//! symmetric and J general (the print swaps the classes). The change of variables is
//! `R = Dk`, `L = Dk C2 X + Ck U`, `F = Y B2 Dk + V Bk`,
//! `Q = Y (A + B2 Dk C2) X + V Bk C2 X + Y B2 Ck U + V Ak U`.

use eha_control::analysis::GeneralisedPlant;
use nalgebra::DMatrix;

use crate::lmi::{Expr, LmiError, Mat, Objective, Problem, Scalar, Sym, SymBlocks};

/// Names of the constraints, as they appear in errors.
///
/// (B.6): the output part of the extended H2 characterisation, `W` bounding the output
/// Gramian term.
pub const LMI_B6: &str = "(B.6) W > C1 G (G + G' - P)^-1 G' C1'";
/// (B.7): the extended discrete Lyapunov inequality of the closed loop (after the congruence
/// with `T`).
pub const LMI_B7: &str = "(B.7) extended discrete Lyapunov inequality";
/// (B.8): no direct feedthrough from w to e1 in the closed loop.
pub const EQ_B8: &str = "(B.8) D11 + D12 R D21 = 0";
/// The bound `(B.6) <= kappa I` that keeps the certificate bounded (README, "Same answer on
/// every CPU").
pub const BOUND_B6: &str = "certificate bound (B.6) <= kappa I";
/// The bound `(B.7) <= kappa I`.
pub const BOUND_B7: &str = "certificate bound (B.7) <= kappa I";

/// The decision variables of (B.5)-(B.8).
#[derive(Debug, Clone, Copy)]
pub struct H2Variables {
    /// `P` (n x n, symmetric): (1,1) block of `T' Pcl T`.
    pub p: Sym,
    /// `H` (n x n, symmetric): (2,2) block of `T' Pcl T`.
    pub h: Sym,
    /// `W` (ne1 x ne1, symmetric): `trace(W)` (B.5) bounds the squared H2 norm.
    pub w: Sym,
    /// `X` (n x n): the (1,1) block of the slack matrix `G`.
    pub x: Mat,
    /// `Y` (n x n): from the first block column of `G^-1`.
    pub y: Mat,
    /// `S = Y X + V U` (n x n).
    pub s: Mat,
    /// `J` (n x n): off-diagonal block of `T' Pcl T`.
    pub j: Mat,
    /// `Q` (n x n): the change of variables for `Ak` (module doc).
    pub q: Mat,
    /// `L = Dk C2 X + Ck U` (nu x n).
    pub l: Mat,
    /// `F = Y B2 Dk + V Bk` (n x ny).
    pub f: Mat,
    /// `R = Dk` (nu x ny).
    pub r: Mat,
    /// The centring margin `t` (only in the centred problem, see [`build`]).
    pub margin: Option<Scalar>,
}

/// The problem (B.5)-(B.8) on `plant`; the equality (B.8) only when `with_b8` (when D12 or
/// D21 is zero it reduces to `D11 = 0`, checked beforehand).
///
/// `radius` in (0, 1] places every closed-loop pole inside the disc `|z| < radius`: the
/// blocks of (B.7) that stem from `Acl` (`A X + B2 L`, `A + B2 R C2`, `Q`, `Y A + F C2`) are
/// divided by it, i.e. (B.7) is written for `Acl / radius`. Then `trace(W)` bounds the squared
/// H2 norm of `(Acl / radius, Bcl, Ccl)`, whose impulse response `Ccl (Acl/radius)^(k-1) Bcl`
/// is the true one times `radius^-(k-1) >= 1`: still an upper bound on the true norm, and the
/// reconstruction is unchanged. `radius = 1` is (B.7) as printed.
///
/// `bound = Some(kappa)` adds `(B.6) <= kappa I` and `(B.7) <= kappa I`: every block of the
/// certificate, and so every variable, is bounded. Without it the infimum of (B.5) is
/// approached with Y, H growing without bound (the singular problem, all D = 0 on the
/// measurement side), the solver's iterates drift along that direction, and where they stop
/// depends on rounding: on one CPU's BLAS kernels clarabel reported `Solved` at an H2 bound
/// 40 % below the true infimum (a point the eigenvalue check then rejected), on another
/// `InsufficientProgress`. With the data scaled to order one ([`PlantScaling`](super::PlantScaling))
/// `kappa = 1e3` leaves the optimum within 1 % of the unbounded infimum for the shipped plants
/// and makes the located optimum agree to 1e-3 across kernels.
///
/// `centred`: the problem gets a scalar margin `t` with (B.6) `>= t I` and (B.7) `>= t I`
/// in place of `> 0`, and no objective; [`solve`](super::solve) maximises `t` under a bound
/// on `trace(W)`. (B.7)'s constant block `I` keeps `t <= 1`.
#[allow(non_snake_case)]
pub fn build(
    plant: &GeneralisedPlant,
    with_b8: bool,
    radius: f64,
    bound: Option<f64>,
    centred: bool,
) -> Result<(Problem, H2Variables), LmiError> {
    let n = plant.states();
    let (nu, ny, nz) = (
        plant.controls(),
        plant.measurements(),
        plant.performance_outputs(),
    );
    let nw = plant.exogenous_inputs();
    let (A, B1, B2) = (plant.a(), plant.b1(), plant.b2());
    let (C1, C2) = (plant.c1(), plant.c2());
    let (D11, D12, D21) = (plant.d11(), plant.d12(), plant.d21());

    let mut pb = Problem::new("H2 output feedback (B.5)-(B.8)");
    let v = H2Variables {
        p: pb.sym("P", n),
        h: pb.sym("H", n),
        w: pb.sym("W", nz),
        x: pb.mat("X", n, n),
        y: pb.mat("Y", n, n),
        s: pb.mat("S", n, n),
        j: pb.mat("J", n, n),
        q: pb.mat("Q", n, n),
        l: pb.mat("L", nu, n),
        f: pb.mat("F", n, ny),
        r: pb.mat("R", nu, ny),
        margin: None,
    };
    let v = H2Variables {
        margin: centred.then(|| pb.scalar("t")),
        ..v
    };
    // A diagonal block of size k, less t I_k in the centred problem.
    let diag = |e: Expr, k: usize| match v.margin {
        Some(t) => e - t.eye(k),
        None => e,
    };
    let I = DMatrix::<f64>::identity(n, n);
    let xx_p = v.x.expr().he() - v.p; // X + X' - P
    let s_j = &I + v.s.t() - v.j; // I + S' - J
    let yy_h = v.y.expr().he() - v.h; // Y + Y' - H

    // (B.6)
    let b6 = SymBlocks::new(3)
        .set(0, 0, diag(v.w.expr(), nz))
        .set(0, 1, C1 * v.x + D12 * v.l)
        .set(0, 2, C1 + D12 * v.r * C2)
        .set(1, 1, diag(xx_p.clone(), n))
        .set(1, 2, s_j.clone())
        .set(2, 2, diag(yy_h.clone(), n));
    if let Some(kappa) = bound {
        add_bound(&mut pb, BOUND_B6, &b6, kappa)?;
    }
    add_lmi(&mut pb, LMI_B6, b6, centred)?;

    // (B.7), with Acl scaled by 1 / radius.
    let k = 1.0 / radius;
    let b7 = SymBlocks::new(5)
        .set(0, 0, v.p)
        .set(0, 1, v.j)
        .set(0, 2, (A * v.x + B2 * v.l) * k)
        .set(0, 3, (A + B2 * v.r * C2) * k)
        .set(0, 4, B1 + B2 * v.r * D21)
        .set(1, 1, v.h)
        .set(1, 2, v.q * k)
        .set(1, 3, (v.y * A + v.f * C2) * k)
        .set(1, 4, v.y * B1 + v.f * D21)
        .set(2, 2, xx_p)
        .set(2, 3, s_j)
        .set(2, 4, Expr::zeros(n, nw))
        .set(3, 3, yy_h)
        .set(3, 4, Expr::zeros(n, nw))
        .set(4, 4, Expr::identity(nw));
    if let Some(kappa) = bound {
        add_bound(&mut pb, BOUND_B7, &b7, kappa)?;
    }
    let (b7, _) = b7.assemble(LMI_B7)?;
    let size = b7.rows();
    let b7 = match v.margin {
        Some(t) => b7 - t.eye(size),
        None => b7,
    };
    if centred {
        pb.ge0(LMI_B7, b7)?;
    } else {
        pb.gt0(LMI_B7, b7)?;
    }

    // (B.8)
    if with_b8 {
        pb.equal(EQ_B8, D11 + D12 * v.r * D21, Expr::zeros(nz, nw))?;
    }

    // (B.5): minimise trace(W), the squared H2 bound.
    if !centred {
        pb.minimize(Objective::trace(v.w))?;
    }
    Ok((pb, v))
}

/// `M > 0`, or `M >= 0` when the margin is explicit.
fn add_lmi(pb: &mut Problem, name: &str, m: SymBlocks, centred: bool) -> Result<(), LmiError> {
    if centred {
        pb.ge0(name, m)?;
    } else {
        pb.gt0(name, m)?;
    }
    Ok(())
}

/// `kappa I - M >= 0`.
fn add_bound(pb: &mut Problem, name: &str, m: &SymBlocks, kappa: f64) -> Result<(), LmiError> {
    let (m, _) = m.clone().assemble(name)?;
    let k = m.rows();
    pb.ge0(name, Expr::identity(k).scale(kappa) - m)?;
    Ok(())
}
