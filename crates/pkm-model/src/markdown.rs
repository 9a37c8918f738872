//! Markdown tables, written one way everywhere in pkm (run reports, study and tune reports,
//! the identification report): every cell goes through [`cell`], so that a `|` inside a cell
//! (a header such as `max |τ| [N·m]`, a label a user chose) is escaped as `\|` and never
//! splits the row, and a line break never ends it.

use std::borrow::Cow;

/// One table cell: `|` escaped as `\|` (also inside code spans, where GitHub-flavoured
/// Markdown removes the backslash again), line breaks and surrounding spaces turned into
/// single spaces. An empty cell stays empty.
pub fn cell(text: &str) -> Cow<'_, str> {
    let t = text.trim();
    if !t.contains(['|', '\n', '\r']) {
        return Cow::Borrowed(t);
    }
    let mut s = String::with_capacity(t.len() + 4);
    let mut prev_escape = false;
    for c in t.chars() {
        match c {
            '|' if !prev_escape => s.push_str("\\|"),
            '\n' | '\r' => {
                if !s.ends_with(' ') {
                    s.push(' ');
                }
            }
            _ => s.push(c),
        }
        prev_escape = c == '\\' && !prev_escape;
    }
    Cow::Owned(s)
}

/// A table row `| a | b | … |` (with its line break) of escaped cells.
pub fn row<I, S>(cells: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let mut s = String::from("|");
    for c in cells {
        let c = cell(c.as_ref());
        if c.is_empty() {
            s.push_str(" |");
        } else {
            s.push(' ');
            s.push_str(&c);
            s.push_str(" |");
        }
    }
    s.push('\n');
    s
}

/// The delimiter row of a table of `columns` columns: `|---|---|…|` (with its line break).
pub fn rule(columns: usize) -> String {
    let mut s = String::from("|");
    s.push_str(&"---|".repeat(columns));
    s.push('\n');
    s
}

/// A header row and its delimiter row.
pub fn header<I, S>(cells: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let cells: Vec<S> = cells.into_iter().collect();
    let n = cells.len();
    let mut s = row(cells);
    s.push_str(&rule(n));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pipes_are_escaped_once_and_line_breaks_become_spaces() {
        assert_eq!(cell("max |τ| [N·m]"), "max \\|τ\\| [N·m]");
        assert_eq!(cell("already \\| escaped"), "already \\| escaped");
        assert_eq!(cell("a\\\\|b"), "a\\\\\\|b");
        assert_eq!(cell(" two\nlines "), "two lines");
        assert_eq!(cell("plain"), "plain");
        assert_eq!(row(["a", "b|c", ""]), "| a | b\\|c | |\n");
        assert_eq!(header(["x", "y"]), "| x | y |\n|---|---|\n");
    }
}
