//! The columns of a recording: names, JSON types and units, shared by the CSV header check,
//! the MCAP JSON schema and the sidecar. `Row` is the read-side mirror of [`TickRecord`].

use serde::{Deserialize, Deserializer};

use crate::telemetry::TickRecord;

/// How a column is typed in the JSON schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// An integer (`integer` in the schema).
    Integer,
    /// A float; NaN (missing) is `null` in JSON and `NaN` in CSV.
    Number,
    /// `true` or `false`.
    Bool,
}

/// Name, type and meaning (with unit) of every column, in the order `TickRecord` serialises.
pub const COLUMNS: &[(&str, Kind, &str)] = &[
    ("k", Kind::Integer, "period index of the run"),
    (
        "t",
        Kind::Number,
        "scheduled time of the period since the start of the run [s]",
    ),
    ("r", Kind::Number, "reference position [m]"),
    ("dr", Kind::Number, "reference velocity [m/s]"),
    (
        "y",
        Kind::Number,
        "measured position [m]; null/NaN: missing sample",
    ),
    (
        "sample_seq",
        Kind::Integer,
        "sequence number of the rig sample used",
    ),
    ("x_hat", Kind::Number, "EKF position estimate [m]"),
    ("v_hat", Kind::Number, "EKF velocity estimate [m/s]"),
    ("a_hat", Kind::Number, "EKF acceleration estimate [m/s^2]"),
    (
        "x_true",
        Kind::Number,
        "true position from the simulator [m]; null/NaN on a real rig",
    ),
    (
        "v_true",
        Kind::Number,
        "true velocity from the simulator [m/s]",
    ),
    (
        "p1",
        Kind::Number,
        "chamber 1 pressure from the simulator [Pa]",
    ),
    (
        "p2",
        Kind::Number,
        "chamber 2 pressure from the simulator [Pa]",
    ),
    ("u_raw", Kind::Number, "controller output before limits [V]"),
    ("u", Kind::Number, "pump command written [V]"),
    (
        "e",
        Kind::Number,
        "tracking error r - x_true (r - y on a real rig) [m]",
    ),
    (
        "saturated",
        Kind::Bool,
        "the command hit the saturation limit",
    ),
    (
        "controller",
        Kind::Integer,
        "bank id of the controller (names in the metadata)",
    ),
    (
        "switched",
        Kind::Bool,
        "a controller switch happened at the start of this period",
    ),
];

/// Column names in order.
pub fn names() -> impl Iterator<Item = &'static str> {
    COLUMNS.iter().map(|c| c.0)
}

/// A float that may be written as `null` (JSON's NaN).
fn num<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One record as read back from CSV or JSON.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Row {
    k: u64,
    #[serde(deserialize_with = "num")]
    t: f64,
    #[serde(deserialize_with = "num")]
    r: f64,
    #[serde(deserialize_with = "num")]
    dr: f64,
    #[serde(deserialize_with = "num")]
    y: f64,
    sample_seq: u64,
    #[serde(deserialize_with = "num")]
    x_hat: f64,
    #[serde(deserialize_with = "num")]
    v_hat: f64,
    #[serde(deserialize_with = "num")]
    a_hat: f64,
    #[serde(deserialize_with = "num")]
    x_true: f64,
    #[serde(deserialize_with = "num")]
    v_true: f64,
    #[serde(deserialize_with = "num")]
    p1: f64,
    #[serde(deserialize_with = "num")]
    p2: f64,
    #[serde(deserialize_with = "num")]
    u_raw: f64,
    #[serde(deserialize_with = "num")]
    u: f64,
    #[serde(deserialize_with = "num")]
    e: f64,
    saturated: bool,
    controller: u8,
    switched: bool,
}

impl From<Row> for TickRecord {
    /// Spelled out without `..Default::default()`: a new `TickRecord` field fails to compile
    /// here until the recording format knows it.
    fn from(w: Row) -> Self {
        TickRecord {
            k: w.k,
            t: w.t,
            r: w.r,
            dr: w.dr,
            y: w.y,
            sample_seq: w.sample_seq,
            x_hat: w.x_hat,
            v_hat: w.v_hat,
            a_hat: w.a_hat,
            x_true: w.x_true,
            v_true: w.v_true,
            p1: w.p1,
            p2: w.p2,
            u_raw: w.u_raw,
            u: w.u,
            e: w.e,
            saturated: w.saturated,
            controller: w.controller,
            switched: w.switched,
            // Wall-clock figures are not part of the recording (as in the run CSV).
            lateness_ns: 0,
            compute_ns: 0,
        }
    }
}

/// The JSON schema (draft 2020-12) of one MCAP message.
pub fn json_schema() -> serde_json::Value {
    let mut properties = serde_json::Map::new();
    for &(name, kind, description) in COLUMNS {
        let ty = match kind {
            Kind::Integer => serde_json::json!("integer"),
            Kind::Number => serde_json::json!(["number", "null"]),
            Kind::Bool => serde_json::json!("boolean"),
        };
        properties.insert(
            name.to_string(),
            serde_json::json!({ "type": ty, "description": description }),
        );
    }
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": super::SCHEMA_NAME,
        "description": "One control period of ehad, as in the recording's CSV.",
        "type": "object",
        "properties": properties,
        "required": names().collect::<Vec<_>>(),
        "additionalProperties": false,
    })
}
