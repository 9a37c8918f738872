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

/// A scenario error's key and its message without a file and line (those of a generated
/// scenario's text, not of the specification).
pub(crate) fn scenario_message(e: &ScenarioError) -> (Option<String>, String) {
    match e {
        ScenarioError::Invalid {
            key, value, allowed, ..
        } => (
            Some(key.clone()),
            format!("invalid value for `{key}`: {value} (allowed: {allowed})"),
        ),
        ScenarioError::Parse { message, .. } => (None, message.clone()),
        other => (None, other.to_string()),
    }
}

/// Converts a simulator write failure into a list of `(path, message)`.
pub(crate) fn write_failures(e: SimError) -> Vec<(String, String)> {
    match e {
        SimError::Write { failures, .. } => failures,
        other => vec![("(output)".into(), other.to_string())],
    }
}

/// Why a dotted-key edit of a scenario ([`crate::edit`]) was refused. The message is one line
/// that names the key and what the scenario has there.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EditError {
    /// The text is not a dotted key path in TOML's syntax.
    #[error(
        "`{text}` is not a dotted key path ({reason}); quote segments with spaces: controllers.\"Adaptive TSM\".k1"
    )]
    NotAPath {
        /// The text as given.
        text: String,
        /// The TOML parser's reason, on one line.
        reason: String,
    },
    /// An empty key path.
    #[error("an empty key path")]
    Empty,
    /// A table on the way is missing.
    #[error("{} has no `{key}` (it has: {})", table_words(at), if known.is_empty() { "nothing".to_string() } else { known.join(", ") })]
    NoSuchKey {
        /// The dotted path of the table that was searched (empty: the scenario itself).
        at: String,
        /// The missing key.
        key: String,
        /// The keys that table has (what is allowed there).
        known: Vec<String>,
    },
    /// A part of the path holds a value where a table is needed.
    #[error("{} is a value, not a table: `{path}` names nothing", table_words(at))]
    NotATable {
        /// The dotted path of the value (empty: the scenario itself).
        at: String,
        /// The whole path asked for.
        path: String,
    },
}

/// "the scenario" for the top, else the dotted path in backquotes.
fn table_words(at: &str) -> String {
    if at.is_empty() {
        "the scenario".to_string()
    } else {
        format!("`{at}`")
    }
}
