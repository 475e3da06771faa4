//! The library's error type.

use thiserror::Error;

/// Everything that can go wrong in the compute library.
///
/// Each variant names the offending field and what was expected, so that the CLI can report
/// bad input precisely (the file name is added by the I/O layer, which knows it).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A value given by the caller is out of its valid range.
    #[error("invalid {field}: expected {expected}, got {got}")]
    InvalidValue {
        /// The name of the field or argument, e.g. `spacing[2]`.
        field: String,
        /// What a valid value looks like.
        expected: String,
        /// What was given, formatted.
        got: String,
    },
    /// Two sizes that must agree do not.
    #[error("size mismatch for {what}: expected {expected}, got {got}")]
    SizeMismatch {
        /// What was measured, e.g. `volume data`.
        what: String,
        /// The expected count.
        expected: usize,
        /// The count found.
        got: usize,
    },
    /// A size or a setting passes a [`crate::limits::Limits`] bound, or its memory cannot be
    /// had.
    #[error("{field}: {message}")]
    TooLarge {
        /// The field, e.g. `DimSize` or `detector`.
        field: String,
        /// The size and the bound it passes.
        message: String,
    },
    /// The work was cancelled through its [`crate::Cancel`] token before it finished.
    #[error("cancelled")]
    Cancelled,
}

impl Error {
    /// Shorthand for [`Error::InvalidValue`].
    pub fn invalid(
        field: impl Into<String>,
        expected: impl Into<String>,
        got: impl std::fmt::Debug,
    ) -> Self {
        Error::InvalidValue {
            field: field.into(),
            expected: expected.into(),
            got: format!("{got:?}"),
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
