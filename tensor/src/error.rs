//! Errors of the tensor core. Every message names the op and the shapes or parameters at fault.

use std::fmt;

/// An error raised by a tensor op or kernel: bad shapes, bad parameters, bad data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Error {
    /// Two operands whose shapes do not fit together.
    ShapeMismatch {
        /// The op that was called, e.g. `"add"` or `"matmul"`.
        op: &'static str,
        /// Shape of the first operand.
        lhs: Vec<usize>,
        /// Shape of the second operand.
        rhs: Vec<usize>,
        /// What was expected, in words.
        why: String,
    },
    /// One operand's shape or a parameter is invalid for the op.
    Invalid {
        /// The op that was called.
        op: &'static str,
        /// What is wrong, naming the shapes and parameters.
        msg: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(op: &'static str, msg: impl Into<String>) -> Self {
        Error::Invalid {
            op,
            msg: msg.into(),
        }
    }
    /// Shorthand for [`Error::ShapeMismatch`].
    pub fn mismatch(
        op: &'static str,
        lhs: &[usize],
        rhs: &[usize],
        why: impl Into<String>,
    ) -> Self {
        Error::ShapeMismatch {
            op,
            lhs: lhs.to_vec(),
            rhs: rhs.to_vec(),
            why: why.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::ShapeMismatch { op, lhs, rhs, why } => {
                write!(f, "{op}: shapes {lhs:?} and {rhs:?} do not fit: {why}")
            }
            Error::Invalid { op, msg } => write!(f, "{op}: {msg}"),
        }
    }
}

impl std::error::Error for Error {}

/// Result type of the tensor core.
pub type Result<T> = std::result::Result<T, Error>;

/// Returns `Err(Error::Invalid)` from the enclosing function unless `cond` holds.
#[macro_export]
macro_rules! ensure {
    ($cond:expr, $op:expr, $($fmt:tt)+) => {
        if !$cond {
            return Err($crate::Error::invalid($op, format!($($fmt)+)));
        }
    };
}
