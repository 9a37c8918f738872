//! Checks of generated Markdown tables with a Markdown parser (pulldown-cmark, GitHub-flavoured
//! tables): every table pkm writes must parse as a table, and every row must have as many cells
//! as its delimiter row has columns. A header with an unescaped `|` in a cell has more cells
//! than its delimiter row, so the parser does not see a table at all (it renders as text); a
//! body row with an extra `|` is cut or padded silently. Both are caught here.

use pulldown_cmark::{Event, Options, Parser, Tag};

/// The cells of one table row of Markdown source, split on unescaped `|` (as GitHub-flavoured
/// Markdown splits them, code spans included), without the optional outer pipes.
fn cells(line: &str) -> usize {
    let line = line.trim();
    let mut seps = Vec::new();
    let mut escaped = false;
    for (i, c) in line.char_indices() {
        if c == '|' && !escaped {
            seps.push(i);
        }
        escaped = c == '\\' && !escaped;
    }
    let mut n = seps.len() + 1;
    if seps.first() == Some(&0) {
        n -= 1;
    }
    if seps.last().is_some_and(|&i| i + 1 == line.len()) && line.len() > 1 {
        n -= 1;
    }
    n
}

/// True for a delimiter row such as `|---|:---:|`.
fn is_delimiter_row(line: &str) -> bool {
    let t = line.trim();
    t.contains('-')
        && t.contains('|')
        && t.chars().all(|c| matches!(c, '|' | '-' | ':' | ' '))
        && t.trim_matches('|')
            .split('|')
            .all(|c| !c.trim().trim_matches(':').is_empty())
}

/// Checks every table of `md`: it parses as a table, and each of its rows (header and body)
/// has as many cells as the table has columns. Returns the number of tables, or every problem
/// found (with the line and the row), one per line.
pub fn check_tables(md: &str) -> Result<usize, String> {
    let mut problems = Vec::new();
    let mut tables = 0usize;
    let mut columns = 0usize;
    let line_of = |offset: usize| md[..offset].matches('\n').count() + 1;
    for (event, range) in Parser::new_ext(md, Options::ENABLE_TABLES).into_offset_iter() {
        match event {
            Event::Start(Tag::Table(align)) => {
                tables += 1;
                columns = align.len();
            }
            Event::Start(Tag::TableHead) | Event::Start(Tag::TableRow) => {
                let row = md[range.clone()].lines().next().unwrap_or("");
                let n = cells(row);
                if n != columns {
                    problems.push(format!(
                        "line {}: {n} cells in a table of {columns} columns: {row}",
                        line_of(range.start)
                    ));
                }
            }
            _ => {}
        }
    }
    let delimiters: Vec<usize> = md
        .lines()
        .enumerate()
        .filter(|(_, l)| is_delimiter_row(l))
        .map(|(i, _)| i + 1)
        .collect();
    if delimiters.len() != tables {
        problems.push(format!(
            "{} delimiter rows (lines {:?}) but {tables} tables parsed: a header whose cell count differs from its delimiter row is not a table",
            delimiters.len(),
            delimiters
        ));
    }
    if problems.is_empty() {
        Ok(tables)
    } else {
        Err(problems.join("\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unescaped_pipes_are_found_and_escaped_ones_pass() {
        let good = "| a | max \\|τ\\| [N·m] |\n|---|---|\n| 1 | 2 |\n";
        assert_eq!(check_tables(good), Ok(1));
        // the header of the report before the fix: 14 cells against 12 columns, no table
        let bad_head = "| a | max |τ| [N·m] |\n|---|---|\n| 1 | 2 |\n";
        assert!(check_tables(bad_head).unwrap_err().contains("0 tables parsed"));
        // a body row with a cell too many is silently cut by a renderer
        let bad_row = "| a | b |\n|---|---|\n| 1 | 2 | 3 |\n";
        assert!(check_tables(bad_row).unwrap_err().contains("line 3: 3 cells"));
        let short_row = "| a | b |\n|---|---|\n| 1 |\n";
        assert!(check_tables(short_row).unwrap_err().contains("1 cells"));
        assert_eq!(check_tables("no table | here\n"), Ok(0));
        assert_eq!(cells("| `x\\|y` | |"), 2);
    }
}
