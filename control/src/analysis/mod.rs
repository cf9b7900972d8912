//! Linear analysis used to verify synthesis results independently of the synthesis, and the
//! baseline designs (LQR, Ziegler-Nichols). Pure nalgebra on `DMatrix<f64>`, for systems of a
//! few to about a dozen states; nothing here runs in the real-time loop.
//!
//! - [`DiscreteSystem`]: a validated `(A, B, C, D, Ts)`;
//! - stability, H2 norm from the Gramian ([`h2_norm`], two Lyapunov solvers),
//!   H-infinity norm two ways ([`hinf_norm_sweep`], [`hinf_norm_hamiltonian`]),
//!   frequency response and -3 dB bandwidth;
//! - [`dare`] / [`dlqr`] and the Ziegler-Nichols rules from the [`ultimate_gain`];
//! - closed loops of a generalised plant with an output-feedback controller (B.4) and of the
//!   PI+FF static output feedback (C.14).

mod error;
pub mod frequency;
pub mod hinf;
pub mod interconnection;
pub mod lyapunov;
pub mod riccati;
pub mod system;
pub mod tuning;

pub use error::AnalysisError;
pub use frequency::{
    BodePoint, bandwidth, bode, frequency_response, frequency_responses, log_frequencies,
    sigma_max, sigma_max_response,
};
pub use hinf::{
    ContinuousRealisation, HinfNorm, bilinear_to_continuous, hinf_norm_hamiltonian,
    hinf_norm_hamiltonian_with, hinf_norm_sweep, hinf_norm_sweep_with,
};
pub use interconnection::{
    ClosedLoopTrace, GeneralisedPlant, OutputFeedbackController, closed_loop, pi_ff_closed_loop,
    pi_ff_error_closed_loop, simulate,
};
pub use lyapunov::{
    LyapunovMethod, controllability_gramian, dlyap, dlyap_with, h2_norm, observability_gramian,
};
pub use riccati::{DareSolution, dare, dlqr};
pub use system::DiscreteSystem;
pub use tuning::{UltimateGain, ZnPi, ZnPid, ultimate_gain, ultimate_gain_of_model};
