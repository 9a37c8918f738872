//! Gain tuning (placeholder while the crate is assembled).
use serde::{Deserialize, Serialize};
/// Tuning specification.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneSpec {
    /// The controller.
    pub controller: String,
}
