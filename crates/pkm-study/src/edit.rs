//! Dotted-path edits of a scenario's TOML: `plant.payload.mass`,
//! `controllers."Adaptive TSM".xi.m_p`. The path is parsed with TOML's own key syntax, the
//! value is set in the document with `toml_edit` (formatting and comments kept), and the
//! edited text is parsed again by the scenario loader, so that every value a study sets is
//! checked as a scenario value.

use toml_edit::{DocumentMut, Item, Key};

use crate::error::EditError;

/// A dotted key path into a scenario.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct KeyPath {
    /// The path as written in the specification.
    pub text: String,
    /// Its segments (quotes removed).
    pub segments: Vec<String>,
}

impl KeyPath {
    /// Parses `a.b."c d".e` with TOML's dotted-key syntax.
    pub fn parse(text: &str) -> Result<Self, EditError> {
        let keys = Key::parse(text.trim()).map_err(|e| EditError::NotAPath {
            text: text.to_string(),
            reason: one_line(&e.to_string()),
        })?;
        if keys.is_empty() {
            return Err(EditError::Empty);
        }
        Ok(Self {
            text: text.trim().to_string(),
            segments: keys.iter().map(|k| k.get().to_string()).collect(),
        })
    }

    /// The path below a prefix (`controllers."Adaptive TSM"` + `k1`).
    pub fn under(prefix: &[&str], rel: &KeyPath) -> Self {
        let mut segments: Vec<String> = prefix.iter().map(|s| s.to_string()).collect();
        segments.extend(rel.segments.iter().cloned());
        let refs: Vec<&str> = segments.iter().map(|s| s.as_str()).collect();
        Self {
            text: pkm_sim::scenario::dotted(&refs),
            segments,
        }
    }
}

impl std::fmt::Display for KeyPath {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

fn one_line(s: &str) -> String {
    s.lines()
        .map(|l| l.trim())
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// The item at `path`, if present.
pub fn get<'a>(doc: &'a DocumentMut, path: &KeyPath) -> Option<&'a Item> {
    let mut item = doc.as_item();
    for seg in &path.segments {
        item = item.as_table_like()?.get(seg)?;
    }
    Some(item)
}

/// The number at `path` (an integer or a float), if present.
pub fn get_number(doc: &DocumentMut, path: &KeyPath) -> Option<f64> {
    let v = get(doc, path)?.as_value()?;
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// Sets `path` to `value`. Every table on the way must exist (a misspelt controller label or
/// section is an error naming what exists); the last key may be new (the scenario loader then
/// says whether it is a known field). An existing value keeps its comment and layout.
pub fn set(doc: &mut DocumentMut, path: &KeyPath, value: &toml::Value) -> Result<(), EditError> {
    set_value(doc, path, to_edit_value(value))
}

/// As [`set`], with a `toml_edit` value (the edit behind every dotted-key change of a
/// scenario: a study's points, a tuning's gains, `pkm.Scenario.set` in Python).
pub fn set_value(doc: &mut DocumentMut, path: &KeyPath, mut value: toml_edit::Value) -> Result<(), EditError> {
    let (last, parents) = path.segments.split_last().expect("a non-empty path");
    let mut item = doc.as_item_mut();
    let mut walked: Vec<&str> = Vec::new();
    for seg in parents {
        let at = pkm_sim::scenario::dotted(&walked);
        let Some(tbl) = item.as_table_like_mut() else {
            return Err(EditError::NotATable {
                at,
                path: path.text.clone(),
            });
        };
        if tbl.get(seg).is_none() {
            return Err(EditError::NoSuchKey {
                at,
                key: seg.clone(),
                known: tbl.iter().map(|(k, _)| k.to_string()).collect(),
            });
        }
        walked.push(seg);
        item = tbl.get_mut(seg).expect("checked above");
    }
    let Some(tbl) = item.as_table_like_mut() else {
        return Err(EditError::NotATable {
            at: pkm_sim::scenario::dotted(&walked),
            path: path.text.clone(),
        });
    };
    if let Some(old) = tbl.get(last).and_then(|i| i.as_value()) {
        *value.decor_mut() = old.decor().clone();
    }
    tbl.insert(last, Item::Value(value));
    Ok(())
}

/// A `toml` value as a `toml_edit` inline value.
pub fn to_edit_value(v: &toml::Value) -> toml_edit::Value {
    match v {
        toml::Value::String(s) => s.as_str().into(),
        toml::Value::Integer(i) => (*i).into(),
        toml::Value::Float(f) => (*f).into(),
        toml::Value::Boolean(b) => (*b).into(),
        toml::Value::Datetime(d) => d
            .to_string()
            .parse::<toml_edit::Value>()
            .unwrap_or_else(|_| d.to_string().into()),
        toml::Value::Array(a) => {
            let mut arr = toml_edit::Array::new();
            for x in a {
                arr.push(to_edit_value(x));
            }
            toml_edit::Value::Array(arr)
        }
        toml::Value::Table(t) => {
            let mut tbl = toml_edit::InlineTable::new();
            for (k, x) in t {
                tbl.insert(k, to_edit_value(x));
            }
            toml_edit::Value::InlineTable(tbl)
        }
    }
}

/// A value as a CSV cell and a column label: numbers in their shortest round-trip form,
/// strings as they are, anything else as inline TOML.
pub fn cell(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => crate::fmt::fmt_num(*f),
        toml::Value::Boolean(b) => b.to_string(),
        other => to_edit_value(other).to_string().trim().to_string(),
    }
}

/// The number a value holds, if it is one.
pub fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_segments_and_edits_keep_the_rest_of_the_text() {
        let p = KeyPath::parse("controllers.\"Adaptive TSM\".xi.m_p").unwrap();
        assert_eq!(p.segments, ["controllers", "Adaptive TSM", "xi", "m_p"]);
        let text = "# a comment\n[controllers.\"Adaptive TSM\"]\nk1 = 1000.0 # gain\nxi = { m_p = 1.5, I_a = 0.015 }\n";
        let mut doc: DocumentMut = text.parse().unwrap();
        set(&mut doc, &p, &toml::Value::Float(3.0)).unwrap();
        let out = doc.to_string();
        assert!(
            out.contains("# a comment") && out.contains("k1 = 1000.0 # gain"),
            "{out}"
        );
        assert!(out.contains("m_p = 3.0"), "{out}");
        assert_eq!(get_number(&doc, &p), Some(3.0));
        let err = set(
            &mut doc,
            &KeyPath::parse("controllers.TSM.k1").unwrap(),
            &toml::Value::Float(1.0),
        )
        .unwrap_err();
        assert_eq!(
            err,
            EditError::NoSuchKey {
                at: "controllers".into(),
                key: "TSM".into(),
                known: vec!["Adaptive TSM".into()]
            }
        );
        assert_eq!(err.to_string(), "`controllers` has no `TSM` (it has: Adaptive TSM)");
        let err = set(
            &mut doc,
            &KeyPath::parse("controllers.\"Adaptive TSM\".k1.x").unwrap(),
            &toml::Value::Float(1.0),
        )
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "`controllers.\"Adaptive TSM\".k1` is a value, not a table: `controllers.\"Adaptive TSM\".k1.x` names nothing"
        );
        let err = set(
            &mut doc,
            &KeyPath::parse("sensors.noise_std").unwrap(),
            &toml::Value::Float(1.0),
        )
        .unwrap_err();
        assert_eq!(err.to_string(), "the scenario has no `sensors` (it has: controllers)");
        let err = KeyPath::parse("a..b").unwrap_err();
        assert!(
            matches!(&err, EditError::NotAPath { text, .. } if text == "a..b"),
            "{err:?}"
        );
        assert!(!err.to_string().contains('\n'), "one line: {err}");
        assert!(KeyPath::parse("controllers.Adaptive TSM.k1").is_err());
        assert_eq!(
            KeyPath::under(&["controllers", "Adaptive TSM"], &KeyPath::parse("xi.m_p").unwrap()).text,
            "controllers.\"Adaptive TSM\".xi.m_p"
        );
    }
}
