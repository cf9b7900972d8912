//! The independent check of a reconstructed controller, on the unscaled plant, with
//! eha-control's analysis (no LMI quantity is reused).

use eha_control::analysis::{GeneralisedPlant, OutputFeedbackController, closed_loop, h2_norm};

use super::error::SynthError;
use crate::lmi::SolveStatus;

/// Relative slack of the lower-bound and pole-radius checks (rounding only).
const ROUNDING: f64 = 1e-9;

/// `x < limit`, false when either is NaN.
fn is_below(x: f64, limit: f64) -> bool {
    x.partial_cmp(&limit).is_some_and(|o| o.is_lt())
}

/// `x <= limit`, false when either is NaN.
fn is_at_most(x: f64, limit: f64) -> bool {
    x.partial_cmp(&limit).is_some_and(|o| o.is_le())
}

/// What the synthesis claims about its controller.
pub struct Claims {
    pub h2_bound: f64,
    pub lower_bound: f64,
    pub pole_radius: f64,
    pub bound_tolerance: f64,
    pub status: SolveStatus,
}

/// The verified figures.
pub struct Verified {
    pub spectral_radius: f64,
    pub h2_norm: f64,
}

/// Closed loop (B.4) Schur stable with every pole inside `pole_radius`, and
/// `lower_bound <= ||T||_2 <= h2_bound (1 + bound_tolerance)` with `||T||_2` from the
/// controllability Gramian.
pub fn verify(
    plant: &GeneralisedPlant,
    controller: &OutputFeedbackController,
    claims: &Claims,
) -> Result<Verified, SynthError> {
    let cl = closed_loop(plant, controller)?;
    let spectral_radius = cl.spectral_radius()?;
    if !is_below(spectral_radius, 1.0) {
        return Err(SynthError::ClosedLoopUnstable {
            spectral_radius,
            status: claims.status,
        });
    }
    if !is_at_most(spectral_radius, claims.pole_radius * (1.0 + ROUNDING)) {
        return Err(SynthError::PoleRadiusNotMet {
            spectral_radius,
            radius: claims.pole_radius,
            status: claims.status,
        });
    }
    let h2 = h2_norm(&cl)?;
    if !is_at_most(h2, claims.h2_bound * (1.0 + claims.bound_tolerance)) {
        return Err(SynthError::BoundNotMet {
            verified: h2,
            bound: claims.h2_bound,
            tolerance: claims.bound_tolerance,
            status: claims.status,
        });
    }
    if h2 < claims.lower_bound * (1.0 - ROUNDING) {
        return Err(SynthError::BelowLowerBound {
            verified: h2,
            lower_bound: claims.lower_bound,
        });
    }
    Ok(Verified {
        spectral_radius,
        h2_norm: h2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_control::model::hpcs::generalised_zoh;
    use nalgebra::DMatrix;

    fn claims(h2_bound: f64, lower_bound: f64, pole_radius: f64) -> Claims {
        Claims {
            h2_bound,
            lower_bound,
            pole_radius,
            bound_tolerance: 1e-6,
            status: SolveStatus::Solved,
        }
    }

    /// Each check fails when its claim is false (u = k e2 on the HPCS at 30 ms; numpy: k = 1
    /// gives H2 0.01762216715140531, k = 2 spectral radius 1.012064678547584).
    #[test]
    fn every_check_can_fail() {
        let plant = generalised_zoh(0.03).unwrap();
        let gain =
            |k: f64| OutputFeedbackController::static_gain(DMatrix::from_element(1, 1, k)).unwrap();
        let h2 = 0.01762216715140531;
        let ok = verify(&plant, &gain(1.0), &claims(h2 * 1.000_000_1, 0.0, 1.0)).unwrap();
        assert!((ok.h2_norm - h2).abs() < 1e-12);
        assert!(matches!(
            verify(&plant, &gain(2.0), &claims(1.0, 0.0, 1.0)),
            Err(SynthError::ClosedLoopUnstable { spectral_radius, .. })
                if (spectral_radius - 1.012064678547584).abs() < 1e-9
        ));
        assert!(matches!(
            verify(&plant, &gain(1.0), &claims(0.99 * h2, 0.0, 1.0)),
            Err(SynthError::BoundNotMet { .. })
        ));
        assert!(matches!(
            verify(&plant, &gain(1.0), &claims(f64::NAN, 0.0, 1.0)),
            Err(SynthError::BoundNotMet { .. })
        ));
        assert!(matches!(
            verify(&plant, &gain(1.0), &claims(1.0, 1.01 * h2, 1.0)),
            Err(SynthError::BelowLowerBound { .. })
        ));
        assert!(matches!(
            verify(
                &plant,
                &gain(1.0),
                &claims(1.0, 0.0, 0.5 * ok.spectral_radius)
            ),
            Err(SynthError::PoleRadiusNotMet { .. })
        ));
    }
}
