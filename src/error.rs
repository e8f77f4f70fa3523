//! The one error type of the crate: I/O and user input.
//!
//! Numerical outcomes (a solver that does not converge, a failed statistical
//! check) are values in report structs, not errors. Every variant's message
//! names what is wrong, where, and how to fix it.

use std::fmt;
use std::path::PathBuf;

/// Everything that can go wrong on input or output.
#[derive(Debug)]
pub enum Error {
    /// A file could not be read or written.
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A scene file or a built-in scene's parameter is invalid.
    Scene {
        /// The scene file, or `builtin:NAME`.
        file: String,
        /// The field, e.g. `quad[2].origin` or `materials.white.albedo`.
        field: String,
        /// What is wrong and what would be valid.
        reason: String,
    },
    /// A command-line option or configuration value is invalid.
    InvalidConfig {
        /// The option or field, e.g. `--patches`.
        field: String,
        /// What is wrong and what would be valid.
        reason: String,
    },
    /// The requested work cannot be done as asked (too large for memory,
    /// a divergent series, a singular system).
    Refused {
        /// A full explanation with the numbers behind it and the fix.
        reason: String,
    },
    /// Writing an EXR image failed.
    Exr {
        /// The file involved.
        path: PathBuf,
        /// The exr crate's message.
        message: String,
    },
    /// A result about to be written holds NaN or an infinity: a computation
    /// went out of range although the inputs passed their checks. Exit
    /// status 1 (a check failed), not 2: the input was accepted.
    NonFinite {
        /// The file that would have been written.
        path: PathBuf,
        /// What holds the value, e.g. `pixel (3, 7) of bounce_2.exr`.
        what: String,
    },
    /// Encoding JSON or PNG failed.
    Encode {
        /// The file involved.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// An invalid configuration value.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The exit status of a command that ends with this error: 1 for a
    /// non-finite result (a check of the output failed), 2 for bad input
    /// and everything else (CONTRACT.md "Commands").
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::NonFinite { .. } => 1,
            _ => 2,
        }
    }

    /// A refusal with its explanation.
    pub fn refused(reason: impl Into<String>) -> Self {
        Error::Refused {
            reason: reason.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Io { path, source } => write!(f, "{}: {}", path.display(), source),
            Error::Scene {
                file,
                field,
                reason,
            } => write!(f, "{file}: field `{field}`: {reason}"),
            Error::InvalidConfig { field, reason } => write!(f, "{field}: {reason}"),
            Error::Refused { reason } => write!(f, "refused: {reason}"),
            Error::Exr { path, message } => {
                write!(f, "{}: writing EXR failed: {message}", path.display())
            }
            Error::NonFinite { path, what } => write!(
                f,
                "{}: {what} is not finite (NaN or infinite), so the file was not written; the inputs passed their range checks, so this is a bug: please report the scene and the command",
                path.display()
            ),
            Error::Encode { path, message } => {
                write!(f, "{}: encoding failed: {message}", path.display())
            }
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The valid word closest to `word` by edit distance, if reasonably close:
/// the suggestion of every "unknown key" message (scene files, BSDF parameters, built-ins).
pub fn nearest<'v>(word: &str, valid: &[&'v str]) -> Option<&'v str> {
    valid
        .iter()
        .map(|v| (levenshtein(word, v), *v))
        .filter(|(d, v)| *d <= 2.max(v.len() / 3))
        .min_by_key(|(d, _)| *d)
        .map(|(_, v)| v)
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}
