//! A value refused before it is located in a file ([`Invalid`]), and the words of an OS
//! error: the leaf every check of the crate builds on.

/// A validation failure before it is located in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// Dotted key path, for display (`controllers."Adaptive TSM".k1`).
    pub key: String,
    /// Value.
    pub value: String,
    /// Allowed.
    pub allowed: String,
    /// The key path as segments (for locating its line); an index suffix such as `[2]` is
    /// part of the last segment.
    pub path: Vec<String>,
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "invalid value for `{}`: {} (allowed: {})",
            self.key, self.value, self.allowed
        )
    }
}

impl std::error::Error for Invalid {}

/// Joins key segments as a TOML dotted key, quoting those that are not bare keys.
pub fn dotted(path: &[&str]) -> String {
    path.iter()
        .map(|p| {
            let (name, index) = match p.find('[') {
                Some(i) => (&p[..i], &p[i..]),
                None => (*p, ""),
            };
            let bare = !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if bare {
                format!("{name}{index}")
            } else {
                format!("{name:?}{index}")
            }
        })
        .collect::<Vec<_>>()
        .join(".")
}

/// An [`Invalid`] for a dotted `key`.
pub fn inv(key: &str, value: impl std::fmt::Display, allowed: &str) -> Invalid {
    inv_path(&key.split('.').collect::<Vec<_>>(), value, allowed)
}

/// An [`Invalid`] for a key given as segments.
pub fn inv_path(path: &[&str], value: impl std::fmt::Display, allowed: &str) -> Invalid {
    Invalid {
        key: dotted(path),
        value: value.to_string(),
        allowed: allowed.into(),
        path: path.iter().map(|s| s.to_string()).collect(),
    }
}

/// An OS error in words, without the Rust debug form ("No such file or directory").
pub fn io_words(e: &std::io::Error) -> String {
    let s = e.to_string();
    // "No such file or directory (os error 2)" → keep the words
    match s.find(" (os error") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}
