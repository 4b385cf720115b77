//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in lomonet. Messages name the offending field, file, row or column.
#[derive(Debug, thiserror::Error)]
pub enum LmnError {
    /// A value in a model file, weights file or configuration is invalid.
    #[error("invalid field `{field}`: {reason}")]
    InvalidField {
        /// Dotted path of the field, e.g. `partition.leaves[3].sigma[1]`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A training or prediction setting is invalid.
    #[error("invalid configuration `{field}`: {reason}")]
    Config {
        /// Name of the setting.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A data sample is unusable (wrong length, not finite).
    #[error("invalid data at row {row}, column `{column}`: {reason}")]
    Data {
        /// 0-based sample index inside the dataset.
        row: usize,
        /// Column (feature) name, or `<row>` for whole-row problems.
        column: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A CSV file is malformed.
    #[error("{path}: {reason}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming line and column.
        reason: String,
    },
    /// A model file is not valid JSON of the expected shape.
    #[error("cannot parse {what}: {source}")]
    Parse {
        /// What was parsed (file name or "model JSON").
        what: String,
        /// The serde error (it names line and column of the JSON).
        #[source]
        source: serde_json::Error,
    },
    /// A model or weights could not be written as JSON.
    #[error("cannot write {what} as JSON: {source}")]
    Serialize {
        /// What was written.
        what: String,
        /// The serde error.
        #[source]
        source: serde_json::Error,
    },
    /// The file format version is not supported.
    #[error("{what}: unsupported format_version {found} (this build reads version {supported})")]
    Version {
        /// What was read.
        what: String,
        /// Version found in the file.
        found: u32,
        /// Version this build supports.
        supported: u32,
    },
    /// A weights file does not belong to this model's partition.
    #[error(
        "weights fingerprint mismatch: weights are for partition {found:#018x}, model has {expected:#018x}"
    )]
    FingerprintMismatch {
        /// The model's fingerprint.
        expected: u64,
        /// The weights' fingerprint.
        found: u64,
    },
    /// Training could not proceed (e.g. too few samples).
    #[error("training failed: {0}")]
    Training(String),
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

impl LmnError {
    /// Shorthand for [`LmnError::InvalidField`].
    pub fn field(field: impl Into<String>, reason: impl Into<String>) -> Self {
        LmnError::InvalidField {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`LmnError::Config`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        LmnError::Config {
            field: field.into(),
            reason: reason.into(),
        }
    }
}
