//! Joint logs: positions and applied torques at a fixed rate, parsed from CSV text.
//!
//! One format serves pkm's own series (`series-LABEL.csv` of `pkm simulate`) and a real
//! robot's logs:
//!
//! * the first line that is neither empty nor a `#` comment is the header: comma-separated
//!   column names;
//! * the columns `t` (s), `q1` … `qN` (rad, at the actuated joints) and `tau1` … `tauN` (N·m,
//!   the torque applied at the joints) must be present, by these exact names, in any order;
//!   other columns are ignored (pkm's series have many more; note that there `qd1` … is the
//!   *desired* position, not a velocity);
//! * every following non-empty, non-comment line is one sample with as many fields as the
//!   header, the needed ones finite numbers;
//! * `t` increases at a fixed rate: every step within 1 % of the median step.
//!
//! Every problem is one [`LogError`] naming the file, the 1-based line and column, the column
//! name, the value and what is allowed.

use pkm_model::Vector;

/// A parsed joint log.
#[derive(Clone, Debug, PartialEq)]
pub struct JointLog<const N: usize> {
    /// Where it came from (file name, for messages).
    pub origin: String,
    /// Sample times (s), uniformly spaced.
    pub t: Vec<f64>,
    /// Joint positions (rad).
    pub q: Vec<Vector<N>>,
    /// Applied joint torques (N·m).
    pub tau: Vec<Vector<N>>,
    /// Line number (1-based) of each sample in the source, for messages.
    pub lines: Vec<usize>,
}

impl<const N: usize> JointLog<N> {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The sample period (s): the mean step.
    pub fn period(&self) -> f64 {
        match self.t.len() {
            0 | 1 => f64::NAN,
            n => (self.t[n - 1] - self.t[0]) / (n - 1) as f64,
        }
    }

    /// The sample rate (Hz).
    pub fn rate_hz(&self) -> f64 {
        1.0 / self.period()
    }
}

/// A log that cannot be used; every variant names the file and, where there is one, the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LogError {
    /// No header line.
    #[error("{file}: no header line (a log starts with the column names, e.g. `{required}`)")]
    NoHeader {
        /// File.
        file: String,
        /// The required columns.
        required: String,
    },
    /// A required column is missing from the header.
    #[error("{file}:{line}: missing column `{name}` (a log of this {dof}-joint robot needs {required})")]
    MissingColumn {
        /// File.
        file: String,
        /// Header line.
        line: usize,
        /// The missing column.
        name: String,
        /// Number of joints.
        dof: usize,
        /// The required columns.
        required: String,
    },
    /// A required column appears twice.
    #[error("{file}:{line}: column {column} `{name}` appears twice in the header")]
    DuplicateColumn {
        /// File.
        file: String,
        /// Header line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Name.
        name: String,
    },
    /// The header names a joint beyond the robot's (a log of another robot).
    #[error("{file}:{line}: column {column} `{name}`: a joint the robot does not have (allowed: a log of a {dof}-joint robot, with q1 to q{dof} and tau1 to tau{dof})")]
    ExtraJoint {
        /// File.
        file: String,
        /// Header line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Name.
        name: String,
        /// Number of joints of the robot.
        dof: usize,
    },
    /// A sample line has the wrong number of fields.
    #[error("{file}:{line}: {found} fields (allowed: {expected}, as many as the header)")]
    FieldCount {
        /// File.
        file: String,
        /// Line.
        line: usize,
        /// Fields found.
        found: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// A value that is not allowed.
    #[error("{file}:{line}: column {column} `{name}`: {value} (allowed: {allowed})")]
    Value {
        /// File.
        file: String,
        /// Line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Column name.
        name: String,
        /// The value as written (quoted) or computed.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// Fewer than two samples.
    #[error("{file}: {samples} sample(s) (allowed: at least 2 lines of data after the header)")]
    TooShort {
        /// File.
        file: String,
        /// Samples found.
        samples: usize,
    },
}

/// The column names a log of an `N`-joint robot needs.
pub fn required_columns<const N: usize>() -> Vec<String> {
    let mut v = vec!["t".to_string()];
    v.extend((1..=N).map(|i| format!("q{i}")));
    v.extend((1..=N).map(|i| format!("tau{i}")));
    v
}

fn is_skipped(line: &str) -> bool {
    let l = line.trim();
    l.is_empty() || l.starts_with('#')
}

/// Parses a log of an `N`-joint robot; `origin` names the source in errors. A UTF-8 byte
/// order mark at the start of the text (what some spreadsheet programs write) is skipped.
pub fn parse_log<const N: usize>(text: &str, origin: &str) -> Result<JointLog<N>, LogError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let required = required_columns::<N>();
    let req_list = required.join(", ");
    let file = || origin.to_string();
    let mut lines = text.lines().enumerate().filter(|(_, l)| !is_skipped(l));
    let Some((hline, header)) = lines.next() else {
        return Err(LogError::NoHeader {
            file: file(),
            required: req_list,
        });
    };
    let hline = hline + 1;
    let names: Vec<&str> = header.split(',').map(|s| s.trim()).collect();
    // slot[k] = position of column k of the file among the required ones
    let mut slot: Vec<Option<usize>> = vec![None; names.len()];
    let mut found: Vec<Option<usize>> = vec![None; required.len()];
    for (c, name) in names.iter().enumerate() {
        if let Some(r) = required.iter().position(|x| x == name) {
            if found[r].is_some() {
                return Err(LogError::DuplicateColumn {
                    file: file(),
                    line: hline,
                    column: c + 1,
                    name: name.to_string(),
                });
            }
            found[r] = Some(c);
            slot[c] = Some(r);
        }
    }
    let extra = [format!("q{}", N + 1), format!("tau{}", N + 1)];
    if let Some(c) = names.iter().position(|n| extra.iter().any(|x| x == n)) {
        return Err(LogError::ExtraJoint {
            file: file(),
            line: hline,
            column: c + 1,
            name: names[c].to_string(),
            dof: N,
        });
    }
    if let Some(r) = found.iter().position(|f| f.is_none()) {
        return Err(LogError::MissingColumn {
            file: file(),
            line: hline,
            name: required[r].clone(),
            dof: N,
            required: req_list,
        });
    }
    let mut log = JointLog {
        origin: file(),
        t: Vec::new(),
        q: Vec::new(),
        tau: Vec::new(),
        lines: Vec::new(),
    };
    let mut row = vec![0.0; required.len()];
    for (ln, line) in lines {
        let ln = ln + 1;
        let count = line.bytes().filter(|b| *b == b',').count() + 1;
        if count != names.len() {
            return Err(LogError::FieldCount {
                file: file(),
                line: ln,
                found: count,
                expected: names.len(),
            });
        }
        for (c, field) in line.split(',').enumerate() {
            let Some(Some(r)) = slot.get(c) else { continue };
            let f = field.trim();
            let v: f64 = f.parse().map_err(|_| LogError::Value {
                file: file(),
                line: ln,
                column: c + 1,
                name: names[c].to_string(),
                value: format!("`{f}`"),
                allowed: "a finite number".into(),
            })?;
            if !v.is_finite() {
                return Err(LogError::Value {
                    file: file(),
                    line: ln,
                    column: c + 1,
                    name: names[c].to_string(),
                    value: format!("`{f}`"),
                    allowed: "a finite number".into(),
                });
            }
            row[*r] = v;
        }
        log.t.push(row[0]);
        log.q.push(Vector::<N>::from_column_slice(&row[1..=N]));
        log.tau.push(Vector::<N>::from_column_slice(&row[N + 1..=2 * N]));
        log.lines.push(ln);
    }
    let n = log.len();
    if n < 2 {
        return Err(LogError::TooShort {
            file: file(),
            samples: n,
        });
    }
    check_rate(&log, found[0].expect("checked") + 1)?;
    Ok(log)
}

/// The times of a log: increasing at a fixed rate (every step within 1 % of the median one);
/// `tcol` is the time's column, for the error.
fn check_rate<const N: usize>(log: &JointLog<N>, tcol: usize) -> Result<(), LogError> {
    let n = log.len();
    // the reference step is the median one, so that one gap cannot hide behind the mean
    let mut steps: Vec<f64> = log.t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let h = steps[steps.len() / 2];
    for k in 1..n {
        let step = log.t[k] - log.t[k - 1];
        if !(step > 0.0) || (step - h).abs() > 0.01 * h {
            return Err(LogError::Value {
                file: log.origin.clone(),
                line: log.lines[k],
                column: tcol,
                name: "t".into(),
                value: format!("{} (a step of {step:.4e} s after {})", log.t[k], log.t[k - 1]),
                allowed: format!("increasing times at a fixed rate: steps within 1 % of the median step {h:.4e} s"),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "# a comment\n\
        t,q1,q2,q3,tau1,tau2,tau3,extra\n\
        0.000,0.1,0.2,0.3,1,2,3,x\n\
        \n\
        0.001,0.11,0.21,0.31,1.5,2.5,3.5,\n\
        0.002,0.12,0.22,0.32,1.25,2.25,3.25,y\n";

    #[test]
    fn a_log_parses_by_column_name_and_ignores_other_columns_and_comments() {
        let log = parse_log::<3>(GOOD, "good.csv").unwrap();
        assert_eq!(log.len(), 3);
        assert_eq!(log.q[1], Vector::<3>::new(0.11, 0.21, 0.31));
        assert_eq!(log.tau[2], Vector::<3>::new(1.25, 2.25, 3.25));
        assert_eq!(log.lines, vec![3, 5, 6]);
        assert!((log.rate_hz() - 1000.0).abs() < 1e-9);
        // columns in another order
        let text = "tau2,q1,t,tau1,q2\n1,2,0,3,4\n5,6,0.5,7,8\n";
        let log = parse_log::<2>(text, "x").unwrap();
        assert_eq!(log.q[1], Vector::<2>::new(6.0, 8.0));
        assert_eq!(log.tau[0], Vector::<2>::new(3.0, 1.0));
        assert_eq!(log.t, vec![0.0, 0.5]);
    }

    #[test]
    fn a_value_error_names_file_line_column_name_and_value() {
        let bad = GOOD.replace("0.11,", "0.1x,");
        let e = parse_log::<3>(&bad, "log.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "log.csv:5: column 2 `q1`: `0.1x` (allowed: a finite number)"
        );
        let bad = GOOD.replace("1.25,", "NaN,");
        let e = parse_log::<3>(&bad, "log.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "log.csv:6: column 5 `tau1`: `NaN` (allowed: a finite number)"
        );
        let bad = GOOD.replace("0.21,", "");
        let e = parse_log::<3>(&bad, "log.csv").unwrap_err();
        assert_eq!(e.to_string(), "log.csv:5: 7 fields (allowed: 8, as many as the header)");
        // an empty needed cell
        let bad = GOOD.replace(",0.22,", ",,");
        let e = parse_log::<3>(&bad, "log.csv").unwrap_err();
        assert_eq!(e.to_string(), "log.csv:6: column 3 `q2`: `` (allowed: a finite number)");
    }

    #[test]
    fn a_missing_or_doubled_column_is_named() {
        let e = parse_log::<4>(GOOD, "log.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "log.csv:2: missing column `q4` (a log of this 4-joint robot needs t, q1, q2, q3, q4, tau1, tau2, tau3, tau4)"
        );
        let e = parse_log::<1>("t,q1,tau1,q1\n0,0,0,0\n", "d.csv").unwrap_err();
        assert_eq!(e.to_string(), "d.csv:1: column 4 `q1` appears twice in the header");
        let e = parse_log::<2>(GOOD, "log.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "log.csv:2: column 4 `q3`: a joint the robot does not have (allowed: a log of a 2-joint robot, with q1 to q2 and tau1 to tau2)"
        );
        let e = parse_log::<1>("# only a comment\n\n", "e.csv").unwrap_err();
        assert!(matches!(e, LogError::NoHeader { .. }), "{e}");
        let e = parse_log::<1>("t,q1,tau1\n0,0,0\n", "f.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.csv: 1 sample(s) (allowed: at least 2 lines of data after the header)"
        );
    }

    #[test]
    fn a_byte_order_mark_before_the_header_is_skipped() {
        let with_bom = format!("\u{feff}{GOOD}");
        assert_eq!(
            parse_log::<3>(&with_bom, "bom.csv").unwrap(),
            parse_log::<3>(GOOD, "bom.csv").unwrap()
        );
        // on a header that is the first line, too
        let log = parse_log::<1>("\u{feff}t,q1,tau1\n0,0,0\n0.5,1,2\n", "bom.csv").unwrap();
        assert_eq!(log.t, vec![0.0, 0.5]);
        // a mark anywhere else is part of a name or value, as before
        let e = parse_log::<1>("t,\u{feff}q1,tau1\n0,0,0\n0.5,1,2\n", "bom.csv").unwrap_err();
        assert!(matches!(e, LogError::MissingColumn { .. }), "{e}");
    }

    #[test]
    fn times_must_increase_at_a_fixed_rate() {
        let text = "t,q1,tau1\n0,0,0\n0.001,0,0\n0.003,0,0\n0.004,0,0\n";
        let e = parse_log::<1>(text, "g.csv").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("g.csv:4: column 1 `t`: 0.003 (a step of 2.0000e-3 s after 0.001)"),
            "{msg}"
        );
        let text = "q1,tau1,t\n0,0,0\n0,0,0\n0,0,0.002\n";
        let msg = parse_log::<1>(text, "h.csv").unwrap_err().to_string();
        assert!(
            msg.starts_with("h.csv:3: column 3 `t`: 0 (a step of 0.0000e0 s after 0)"),
            "{msg}"
        );
    }
}
