//! The errors of studies: located errors in a specification, the scenario and simulator
//! errors they wrap, and output failures.

use pkm_sim::run::SimError;
use pkm_sim::scenario::ScenarioError;

/// What can go wrong with a study. [`StudyError::is_input`] tells bad input (exit code 2,
/// nothing ran) from a failure while running or writing (exit code 1).
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A specification error, located at its file and line: an unknown key, a value out of
    /// range, a distribution that can produce invalid values, a key that names nothing in the
    /// base scenario.
    #[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Spec {
        /// The specification file.
        file: String,
        /// 1-based line of the entry, when known.
        line: Option<usize>,
        /// The specification key or the scenario key the error is about.
        key: String,
        /// What is wrong and what is allowed, on one line.
        message: String,
    },
    /// The base scenario could not be loaded or is invalid.
    #[error(transparent)]
    Scenario(Box<ScenarioError>),
    /// A run could not be prepared, or results could not be written.
    #[error(transparent)]
    Sim(Box<SimError>),
    /// A command-line option is invalid (`--shard`, `--jobs`, an output directory in use).
    #[error("{0}")]
    Options(String),
    /// A study would write more than its limit: refused before any run.
    #[error("the study would write about {} ({detail}), more than its limit of {} (outputs.max_gb); write less (outputs.summary, outputs.series) or raise the limit", pkm_sim::output::human_bytes(*estimate_bytes), pkm_sim::output::human_bytes(*limit_bytes))]
    TooLarge {
        /// Estimated bytes.
        estimate_bytes: u64,
        /// The limit (bytes).
        limit_bytes: u64,
        /// Where the bytes go.
        detail: String,
    },
    /// A file could not be read (a shard directory, a results file).
    #[error("{path}: {message}")]
    Read {
        /// Path.
        path: String,
        /// The OS or format error, in words.
        message: String,
    },
    /// Ctrl-C or SIGTERM while the study was being checked, before any run: nothing was
    /// written.
    #[error("interrupted while checking the study, before any run: nothing was written")]
    Interrupted,
    /// Files could not be written; the others were.
    #[error("could not write {}", failures.iter().map(|(p, m)| format!("{p}: {m}")).collect::<Vec<_>>().join("; "))]
    Write {
        /// `(path, OS error in words)`.
        failures: Vec<(String, String)>,
    },
}

impl StudyError {
    /// True for bad input (nothing was run or written); false for a failure while writing.
    pub fn is_input(&self) -> bool {
        match self {
            StudyError::Write { .. } | StudyError::Interrupted => false,
            StudyError::Sim(e) => e.is_input(),
            _ => true,
        }
    }

    /// A located specification error.
    pub fn spec(file: &str, line: Option<usize>, key: &str, message: impl Into<String>) -> Self {
        StudyError::Spec {
            file: file.to_string(),
            line,
            key: key.to_string(),
            message: message.into(),
        }
    }
}

impl From<ScenarioError> for StudyError {
    fn from(e: ScenarioError) -> Self {
        StudyError::Scenario(Box::new(e))
    }
}

impl From<SimError> for StudyError {
    fn from(e: SimError) -> Self {
        StudyError::Sim(Box::new(e))
    }
}

/// Converts a simulator write failure into a list of `(path, message)`.
pub(crate) fn write_failures(e: SimError) -> Vec<(String, String)> {
    match e {
        SimError::Write { failures, .. } => failures,
        other => vec![("(output)".into(), other.to_string())],
    }
}
