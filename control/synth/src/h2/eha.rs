//! The H2 model-reference problem of Appendix B built for the EHA.
//!
//! Plant: the linear EHA model (states position, velocity, acceleration; input volts; output
//! position in metres), Appendix C (viscous friction eta, stable apart from the integrator) or
//! the linear part of Appendix D (friction slope a2 < 0: an unstable acceleration pole).
//!
//! Reference model (our choice, the thesis has none for the EHA): first order with unit DC
//! gain, `xr' = -a xr + a w`, `yr = xr`, so that w is the commanded position (m) and yr the
//! position the loop should follow. Its bandwidth `a` is *matched to the pump's speed*: a
//! step of size `h` in w makes yr move at `a h` at most, so [`EhaH2Plant::matched_to_pump`]
//! takes `a = v_max / h` (v_max = Dp Kv u_max / Ap = 0.137 m/s); with the 0.01 m steps of
//! Ch. 4 that is 13.7 rad/s, and such a step asks the pump for exactly its full speed.
//!
//! Generalised plant, as (B.2) for the HPCS: `xg = [x, v, a, xr]`,
//! `e2 = yr - y = xr - x` (the measurement), `e1 = [xr - x; rho u]` with the control weight
//! `rho` (m/V). `rho = 0` gives the thesis's pure tracking error (e1 = e2, all D = 0, the
//! singular problem), whose optimum asks for hundreds of volts; `rho > 0` adds `D12 = [0; rho]`
//! and tempers the gains ([`DEFAULT_CONTROL_WEIGHT`], used by
//! [`EhaH2Plant::matched_to_pump`]). Discretised by the exact zero-order hold at `ts`.

use eha_control::EhaParams;
use eha_control::analysis::GeneralisedPlant;
use eha_control::model::design::{appendix_c_continuous, appendix_d_continuous, zoh_dyn};
use nalgebra::DMatrix;

use super::error::SynthError;

/// Weight of u in e1 (m/V) used by [`EhaH2Plant::matched_to_pump`]: one volt costs as much as
/// 0.1 mm of tracking error. Without it (`rho = 0`) the H2 optimum asks for 298 V (Appendix C)
/// or 381 V (Appendix D) on a 0.01 m step; with it the peaks are 7.7 V and 9.3 V, inside the
/// +/-10 V the amplifier delivers (Ts = 1 ms, decay rate 5/s, see the tests).
pub const DEFAULT_CONTROL_WEIGHT: f64 = 1e-4;

/// Which linear EHA model the design uses (docs/plant.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum EhaDesignModel {
    /// Appendix C (C.5)-(C.7), with the V0/2 reading.
    #[default]
    AppendixC,
    /// The linear part of Appendix D (D.7)/(D.10) (a2 = -1450 N s/m: unstable a-pole).
    AppendixD,
}

/// The EHA H2 model-reference problem (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EhaH2Plant {
    /// The linear EHA model the generalised plant is built from.
    pub model: EhaDesignModel,
    /// Reference model pole `a` (rad/s).
    pub reference_bandwidth: f64,
    /// Weight `rho` of u in e1 (m/V); 0 for the pure tracking error.
    pub control_weight: f64,
    /// Sampling period (s).
    pub ts: f64,
}

impl EhaH2Plant {
    /// The reference bandwidth that makes a step of `step` metres ask for the pump's full
    /// speed, `a = params.max_speed() / step`; Appendix C model and the
    /// [`DEFAULT_CONTROL_WEIGHT`].
    pub fn matched_to_pump(params: &EhaParams, step: f64, ts: f64) -> Result<Self, SynthError> {
        params
            .validate()
            .map_err(eha_control::model::DesignError::from)?;
        if !(step.is_finite() && step > 0.0) {
            return Err(SynthError::InvalidArgument {
                field: "step",
                value: step.to_string(),
                accepted: "a finite step size > 0 m",
            });
        }
        let spec = Self {
            model: EhaDesignModel::AppendixC,
            reference_bandwidth: params.max_speed() / step,
            control_weight: DEFAULT_CONTROL_WEIGHT,
            ts,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |field, value: f64, accepted| {
            Err(SynthError::InvalidArgument {
                field,
                value: value.to_string(),
                accepted,
            })
        };
        if !(self.reference_bandwidth.is_finite() && self.reference_bandwidth > 0.0) {
            return bad(
                "reference_bandwidth",
                self.reference_bandwidth,
                "a finite reference-model pole > 0 rad/s",
            );
        }
        if !(self.control_weight.is_finite() && self.control_weight >= 0.0) {
            return bad(
                "control_weight",
                self.control_weight,
                "a finite weight >= 0 m/V",
            );
        }
        if !(self.ts.is_finite() && self.ts > 0.0) {
            return bad("ts", self.ts, "a finite sampling period > 0 s");
        }
        Ok(())
    }
}

/// The discrete generalised plant of the EHA problem `spec` with parameters `params`.
pub fn eha_generalised_zoh(
    params: &EhaParams,
    spec: &EhaH2Plant,
) -> Result<GeneralisedPlant, SynthError> {
    spec.validate()?;
    let model = match spec.model {
        EhaDesignModel::AppendixC => appendix_c_continuous(params)?,
        EhaDesignModel::AppendixD => appendix_d_continuous(params)?,
    };
    let a_ref = spec.reference_bandwidth;
    // Continuous generalised plant: xg = [x, v, a, xr], inputs [w, u].
    let mut ag = DMatrix::zeros(4, 4);
    ag.view_mut((0, 0), (3, 3)).copy_from(&model.a);
    ag[(3, 3)] = -a_ref;
    let mut bg = DMatrix::zeros(4, 2);
    bg[(3, 0)] = a_ref; // Br: xr' = -a xr + a w
    bg.view_mut((0, 1), (3, 1)).copy_from(&model.b);
    let (ad, bd) = zoh_dyn(&ag, &bg, spec.ts)?;
    // e2 = yr - y = xr - C x.
    let mut c2 = DMatrix::zeros(1, 4);
    c2.view_mut((0, 0), (1, 3)).copy_from(&(-model.c));
    c2[(0, 3)] = 1.0;
    let weighted = spec.control_weight > 0.0;
    let p1 = if weighted { 2 } else { 1 };
    let mut c1 = DMatrix::zeros(p1, 4);
    c1.row_mut(0).copy_from(&c2.row(0));
    let mut d12 = DMatrix::zeros(p1, 1);
    if weighted {
        d12[(1, 0)] = spec.control_weight;
    }
    Ok(GeneralisedPlant::new(
        ad,
        bd.columns(0, 1).into_owned(),
        bd.columns(1, 1).into_owned(),
        c1,
        c2,
        DMatrix::zeros(p1, 1),
        d12,
        DMatrix::zeros(1, 1),
        spec.ts,
    )?)
}
