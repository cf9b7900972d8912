//! Designs for the HPCS of Appendix B: the H2 model-reference controller.

use eha_config::{Gains, GainsFile, HpcsConfig, Verified};
use eha_control::model::hpcs::{generalised_continuous_of, simulate_test_input};

use super::meta::{meta, solver_record, table};
use super::{Method, Options, ToolError};
use crate::h2::{H2Settings, h2_model_reference};

pub(crate) fn synthesise(
    config: &HpcsConfig,
    method: Method,
    options: &Options,
) -> Result<GainsFile, ToolError> {
    let err = |e: &dyn std::fmt::Display| ToolError::new(method, e);
    if method != Method::H2 {
        return Err(err(
            &"the HPCS configuration supports only --method h2 (the other methods design the EHA)",
        ));
    }
    if options.euler {
        return Err(err(&"--euler: the HPCS design uses the exact ZOH only"));
    }
    let ts = config.hpcs.ts;
    let plant = generalised_continuous_of(&config.params())
        .zoh(ts)
        .map_err(|e| err(&e))?;
    let settings = H2Settings {
        decay_rate: options.decay_rate,
        ..H2Settings::default()
    };
    let d = h2_model_reference(&plant, &settings).map_err(|e| err(&e))?;
    // (B.9) through the synthesised closed loop, on the design model.
    let trace = simulate_test_input(&plant, &d.controller().map_err(|e| err(&e))?, 6.0)
        .map_err(|e| err(&e))?;
    let h2 = super::eha::h2_gains(&plant, &d).map_err(|e| err(&e))?;
    let mut weights = table([
        ("strategy", d.strategy.to_string().into()),
        ("strategies_failed", (d.retries.len() as i64).into()),
    ]);
    if let Some(sigma) = options.decay_rate {
        weights.insert("decay_rate".into(), sigma.into());
    }
    let s = &d.solver;
    Ok(GainsFile {
        schema: eha_config::GAINS_SCHEMA,
        meta: meta(
            "h2_model_reference",
            config.plant_hash(),
            "zoh",
            ts,
            weights,
            Some(solver_record(s.status, s.iterations, s.r_prim, s.r_dual)),
            Verified {
                spectral_radius: Some(d.spectral_radius),
                h2_norm: Some(d.h2_verified),
                h2_lower_bound: Some(d.lower_bound),
                test_tracking_error: Some(trace.relative_tracking_error()),
                ..Verified::default()
            },
        ),
        gains: Gains::H2(h2),
    })
}
