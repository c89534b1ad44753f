//! The top-level error type, composing the member crates' errors.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in ddpkit's top level (problem files, built-in problems, CLI).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Problem construction or solver settings.
    #[error(transparent)]
    Problem(#[from] ddpkit_ocp::ProblemError),
    /// Rigid-body model or URDF.
    #[error(transparent)]
    Rbd(#[from] ddpkit_rbd::RbdError),
    /// Model parameters of the AD layer (e.g. a time step ≤ 0).
    #[error(transparent)]
    Ad(#[from] ddpkit_ad::AdError),
    /// A field of a problem specification has an invalid value.
    #[error("field '{field}': {message}")]
    Field {
        /// The field.
        field: &'static str,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A problem file could not be read.
    #[error("cannot read problem file '{path}': {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// A problem file is not valid TOML or has a field of the wrong type or value.
    #[error("{path}: {message}")]
    ProblemFile {
        /// The file.
        path: PathBuf,
        /// What is wrong, with line and column where known.
        message: String,
    },
    /// An error of a problem file's problem after command-line flags changed it (`bench
    /// FILE.toml --horizon 400`, `mpc FILE.toml --duration 30`): the file and the flags are
    /// named, since either may hold the value at fault.
    #[error("{path} with {overrides}: {message}")]
    ProblemFileWithOverrides {
        /// The file.
        path: PathBuf,
        /// The flags that changed its problem, as given (`--horizon 400`).
        overrides: String,
        /// What is wrong.
        message: String,
    },
    /// An output file (plot, JSON, CSV) could not be written.
    #[error("cannot write '{path}': {message}")]
    Output {
        /// The file or folder.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// An unknown problem or solver name.
    #[error("unknown {kind} '{name}'; expected one of: {expected}")]
    UnknownName {
        /// "problem" or "solver".
        kind: &'static str,
        /// The name given.
        name: String,
        /// The accepted names.
        expected: String,
    },
}

impl Error {
    /// This error, raised while building or solving the problem of the file `path`, naming
    /// that file: a problem, model or field error ([`Problem`](Self::Problem),
    /// [`Rbd`](Self::Rbd), [`Ad`](Self::Ad), [`Field`](Self::Field)) becomes
    /// [`ProblemFile`](Self::ProblemFile) with the same message; the others name their file
    /// already (or none applies) and are returned as they are. The CLI applies it to `solve` and
    /// `mpc FILE.toml`, and [`crate::bench::run_request`] to `bench FILE.toml`.
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            Error::Problem(_) | Error::Rbd(_) | Error::Ad(_) | Error::Field { .. } => {
                Error::ProblemFile {
                    path: path.to_path_buf(),
                    message: self.to_string(),
                }
            }
            other => other,
        }
    }

    /// [`in_file`](Self::in_file) when `overrides` is empty; otherwise the same errors become
    /// [`ProblemFileWithOverrides`](Self::ProblemFileWithOverrides), naming the file and the
    /// flags (`overrides`, each as given: `--horizon 400`) that changed its problem. Before
    /// session 20 an override dropped the file's name, also from the errors of the file's own
    /// settings (`max_workspace_bytes`).
    pub fn in_file_with(self, path: &Path, overrides: &[String]) -> Self {
        if overrides.is_empty() {
            return self.in_file(path);
        }
        match self {
            Error::Problem(_) | Error::Rbd(_) | Error::Ad(_) | Error::Field { .. } => {
                Error::ProblemFileWithOverrides {
                    path: path.to_path_buf(),
                    overrides: overrides.join(" "),
                    message: self.to_string(),
                }
            }
            other => other,
        }
    }
}

/// `message` with its control characters other than tabs written as Rust escapes (`\u{0}`,
/// `\u{1b}`, a line feed as `\u{a}`): a NUL, a terminal escape sequence or a line break in a
/// file's string value (a URDF path, say) is echoed visibly, on the error's one line, rather
/// than sent to the terminal.
pub fn printable(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    for c in message.chars() {
        if c.is_control() && c != '\t' {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        } else {
            out.push(c);
        }
    }
    out
}

/// The longest error line the command line prints, in characters ([`shortened`]).
pub const MAX_MESSAGE_CHARS: usize = 2000;

/// `message` cut to at most about `max_chars` characters: when longer, its first two thirds
/// and its last third with `… [N characters left out] …` between them, so that both what was
/// wrong (the start) and what was expected (the end) stay. A problem file with a 5 MB value
/// on one line, or a URDF with 100,000 links, otherwise gave a 5 MB error line.
pub fn shortened(message: &str, max_chars: usize) -> String {
    let count = message.chars().count();
    if count <= max_chars {
        return message.to_string();
    }
    let head = max_chars * 2 / 3;
    let tail = max_chars - head;
    let start: String = message.chars().take(head).collect();
    let end: String = message.chars().skip(count - tail).collect();
    format!(
        "{start} … [{} characters left out] … {end}",
        count - head - tail
    )
}
