//! Why a reference could not be built. Built once, outside the loop, so `String`s are fine here.

use thiserror::Error;

/// A reference refused at construction, naming what is wrong and where.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReferenceError {
    #[error("reference parameter `{field}` = {value}: expected {expected}")]
    InvalidParameter {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },

    #[error("quasi-step {index}: `{field}` = {value}: expected {expected}")]
    InvalidStep {
        index: usize,
        field: &'static str,
        value: f64,
        expected: &'static str,
    },

    #[error(
        "quasi-step {index}: starts at {time} s, before the previous ramp ends at {earliest} s \
         (steps must be in time order and at least one ramp apart)"
    )]
    StepOverlap {
        index: usize,
        time: f64,
        earliest: f64,
    },

    #[error("CSV: no header line (expected a header naming the columns t,r[,dr][,d2r])")]
    MissingHeader,

    #[error("CSV line {line}: unknown column `{column}` (expected t, r, dr, d2r)")]
    UnknownColumn { line: usize, column: String },

    #[error("CSV line {line}: column `{column}` appears twice")]
    DuplicateColumn { line: usize, column: &'static str },

    #[error("CSV line {line}: missing column `{column}` (t and r are required)")]
    MissingColumn { line: usize, column: &'static str },

    #[error("CSV line {line}: {found} fields, expected {expected} (as in the header)")]
    FieldCount {
        line: usize,
        found: usize,
        expected: usize,
    },

    #[error("CSV line {line}, column `{column}`: cannot read `{text}` as a number")]
    Parse {
        line: usize,
        column: &'static str,
        text: String,
    },

    #[error("CSV line {line}, column `{column}`: value {value} is not finite")]
    NonFinite {
        line: usize,
        column: &'static str,
        value: f64,
    },

    #[error(
        "CSV line {line}, column `t`: time {time} s is not after the previous row's {previous} s \
         (times must increase strictly)"
    )]
    NonMonotonicTime {
        line: usize,
        time: f64,
        previous: f64,
    },

    #[error("CSV: {found} data rows, expected at least {needed}")]
    TooFewRows { found: usize, needed: usize },
}
