//! The `[meta]` table of a gains file: provenance and the independently verified figures.

use eha_config::{GainsMeta, SolverRecord, Verified};

/// Tool name and version written into every gains file.
pub const TOOL: &str = concat!("eha-synth ", env!("CARGO_PKG_VERSION"));

/// A meta table for a design at `ts` for the plant `plant_hash`.
pub(crate) fn meta(
    method: &str,
    plant_hash: String,
    model: &str,
    ts: f64,
    weights: toml::Table,
    solver: Option<SolverRecord>,
    verified: Verified,
) -> GainsMeta {
    GainsMeta {
        method: method.into(),
        plant_hash,
        model: model.into(),
        ts,
        weights,
        solver,
        verified,
        tool: TOOL.into(),
        created: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
    }
}

/// A TOML table from `(key, value)` pairs.
pub(crate) fn table<const N: usize>(pairs: [(&str, toml::Value); N]) -> toml::Table {
    pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
}

pub(crate) fn solver_record(
    status: impl std::fmt::Debug,
    iterations: u32,
    primal_residual: f64,
    dual_residual: f64,
) -> SolverRecord {
    SolverRecord {
        status: format!("{status:?}"),
        iterations,
        primal_residual,
        dual_residual,
    }
}
