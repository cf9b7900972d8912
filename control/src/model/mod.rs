//! Plant models of the EHA (docs/plant.md §2-§4): the friction law (D.4), the truth model the
//! simulated rig integrates (docs/plant.md §3) and the linear design models of Appendices C and D
//! (as printed with forward Euler, and as exact zero-order-hold discretisations).

pub mod design;
pub mod friction;
pub mod hpcs;
pub mod nonlinear_d;
pub mod truth;

pub use design::{AugmentedSof, DesignError, DiscreteModel};
pub use friction::{FrictionCoefficients, FrictionDrift, FrictionDriftError};
pub use truth::{PlantState, TruthConfig, TruthError, TruthPlant};
