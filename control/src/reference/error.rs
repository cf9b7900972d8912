//! Why a reference could not be built. Built once, outside the loop, so `String`s are fine here.

use thiserror::Error;

/// A reference refused at construction, naming what is wrong and where.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReferenceError {
    #[error("reference parameter `{field}` = {value}: expected {expected}")]
    /// A scalar parameter of a reference is out of range (e.g. a negative amplitude).
    InvalidParameter {
        /// Parameter name as in the config's `[reference]` table (e.g. `"amplitude"`, `"freq_hz"`).
        field: &'static str,
        /// The value given, in the parameter's unit ([m], [Hz], [s], or dimensionless for `scale`).
        value: f64,
        /// What is accepted, in words.
        expected: &'static str,
    },

    #[error("quasi-step {index}: `{field}` = {value}: expected {expected}")]
    /// A step of a quasi-step train is refused.
    InvalidStep {
        /// Index (from 0) of the step in the list given.
        index: usize,
        /// Which part of the step: its `"time"` [s] or its `"level"` [m].
        field: &'static str,
        /// The value given, [s] or [m].
        value: f64,
        /// What is accepted, in words.
        expected: &'static str,
    },

    #[error(
        "quasi-step {index}: starts at {time} s, before the previous ramp ends at {earliest} s \
         (steps must be in time order and at least one ramp apart)"
    )]
    /// A quasi-step starts before the ramp of the previous step has ended.
    StepOverlap {
        /// Index (from 0) of the offending step.
        index: usize,
        /// Its start time [s].
        time: f64,
        /// Earliest start accepted: the previous step's time plus the ramp duration [s].
        earliest: f64,
    },

    #[error("CSV: no header line (expected a header naming the columns t,r[,dr][,d2r])")]
    /// A reference table (CSV) has no header line.
    MissingHeader,

    #[error("CSV line {line}: unknown column `{column}` (expected t, r, dr, d2r)")]
    /// The header names a column the table does not know.
    UnknownColumn {
        /// Line number of the header (1-based, counting every line).
        line: usize,
        /// The unknown column name, as written.
        column: String,
    },

    #[error("CSV line {line}: column `{column}` appears twice")]
    /// The header names a column twice.
    DuplicateColumn {
        /// Line number of the header (1-based, counting every line).
        line: usize,
        /// The repeated column (`t`, `r`, `dr` or `d2r`).
        column: &'static str,
    },

    #[error("CSV line {line}: missing column `{column}` (t and r are required)")]
    /// The header lacks a required column.
    MissingColumn {
        /// Line number of the header (1-based, counting every line).
        line: usize,
        /// The missing column (`t` or `r`).
        column: &'static str,
    },

    #[error("CSV line {line}: {found} fields, expected {expected} (as in the header)")]
    /// A data row of the CSV has a different number of fields than the header.
    FieldCount {
        /// Line number in the file (1-based, counting every line).
        line: usize,
        /// Number of comma-separated fields in that row.
        found: usize,
        /// Number of columns named in the header.
        expected: usize,
    },

    #[error("CSV line {line}, column `{column}`: cannot read `{text}` as a number")]
    /// A CSV field is not a number.
    Parse {
        /// Line number in the file (1-based, counting every line).
        line: usize,
        /// The column (`t`, `r`, `dr` or `d2r`).
        column: &'static str,
        /// The text that could not be parsed.
        text: String,
    },

    #[error("CSV line {line}, column `{column}`: value {value} is not finite")]
    /// A CSV field parses to NaN or infinity.
    NonFinite {
        /// Line number in the file (1-based, counting every line).
        line: usize,
        /// The column (`t`, `r`, `dr` or `d2r`).
        column: &'static str,
        /// The value read.
        value: f64,
    },

    #[error(
        "CSV line {line}, column `t`: time {time} s is not after the previous row's {previous} s \
         (times must increase strictly)"
    )]
    /// The times of the CSV do not increase strictly.
    NonMonotonicTime {
        /// Line number in the file (1-based, counting every line).
        line: usize,
        /// Time on that line [s].
        time: f64,
        /// Time of the previous data row [s], which this one does not exceed.
        previous: f64,
    },

    #[error("CSV: {found} data rows, expected at least {needed}")]
    /// The table has too few data rows to interpolate.
    TooFewRows {
        /// Number of data rows read.
        found: usize,
        /// Smallest number of data rows accepted (2).
        needed: usize,
    },
}
