//! Where a key is in a TOML text: the line numbers of the located errors.

/// A text on one line: its non-empty lines, trimmed, joined by "; ".
pub(crate) fn one_line(s: &str) -> String {
    s.lines()
        .map(|l| l.trim())
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Line (1-based) of a dotted key path in a TOML text, if present.
pub fn locate(text: &str, key: &str) -> Option<usize> {
    locate_path(text, &key.split('.').collect::<Vec<_>>())
}

/// Line (1-based) of a key path given as segments (labels may contain dots or spaces), if
/// present. The deepest segment found is used: a key missing from the file (a default) is
/// located at its table.
pub fn locate_path(text: &str, path: &[&str]) -> Option<usize> {
    let doc = text.parse::<toml_edit::ImDocument<String>>().ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut span = None;
    for part in path {
        let part = part.split('[').next().unwrap_or(part);
        let Some(tbl) = item.as_table_like() else { break };
        let Some((k, it)) = tbl.get_key_value(part) else { break };
        span = k.span().or_else(|| it.span()).or(span);
        item = it;
    }
    let offset = span?.start;
    Some(line_col(text, offset).0)
}

pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

/// For a parse error at `span` whose message names a key in backticks (`unknown field `foo``),
/// the position of that key inside the table the error points at.
pub(crate) fn key_in_error_table(text: &str, span: std::ops::Range<usize>, message: &str) -> Option<usize> {
    let doc = text.parse::<toml_edit::ImDocument<String>>().ok()?;
    let names: Vec<&str> = message.split('`').skip(1).step_by(2).collect();
    fn walk<'a>(item: &'a toml_edit::Item, out: &mut Vec<&'a dyn toml_edit::TableLike>) {
        if let Some(t) = item.as_table_like() {
            out.push(t);
            for (_, it) in t.iter() {
                walk(it, out);
            }
        } else if let Some(a) = item.as_array_of_tables() {
            for t in a.iter() {
                out.push(t);
                for (_, it) in t.iter() {
                    walk(it, out);
                }
            }
        }
    }
    let mut tables = Vec::new();
    walk(doc.as_item(), &mut tables);
    for name in names {
        let mut hits = Vec::new();
        for t in &tables {
            if let Some((k, _)) = t.get_key_value(name) {
                if let Some(ks) = k.span() {
                    hits.push(ks.start);
                }
            }
        }
        // the key after the error's table header and closest to it
        if let Some(best) = hits.iter().filter(|&&h| h >= span.start).min() {
            return Some(*best);
        }
        if hits.len() == 1 {
            return Some(hits[0]);
        }
    }
    None
}
