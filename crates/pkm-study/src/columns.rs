//! The columns of `results.csv`: the fixed ones every file starts with, and those of a run's
//! outcome (after `id`, `wall_s` last), with an index to read records by column name. Units
//! are in the names (`_mm`, `_deg`, `_Nm`, `_s`, `_pct`).

use std::collections::HashMap;

/// The columns every `results.csv` starts with.
pub const FIXED_COLUMNS: [&str; 5] = ["point", "sweep", "draw", "replication", "seed"];

const METRIC_FIELDS: [&str; 7] = [
    "span_start_s",
    "span_end_s",
    "samples",
    "rmse_c_mm",
    "rmse_r_deg",
    "rmse_q_deg",
    "rmse_q_per_joint_deg",
];
const METRIC_FIELDS_AFTER: [&str; 8] = [
    "e_tau_Nm",
    "rmse_c_true_mm",
    "rmse_r_true_deg",
    "max_c_mm",
    "max_r_deg",
    "max_q_deg",
    "max_tau_Nm",
    "torque_tv_Nm",
];

pub(crate) fn metric_names(dof: usize, prefix: &str) -> Vec<String> {
    let mut v: Vec<String> = METRIC_FIELDS.iter().map(|f| format!("{prefix}{f}")).collect();
    for j in 1..=dof {
        v.push(format!("{prefix}rmse_q{j}_deg"));
    }
    v.extend(METRIC_FIELDS_AFTER.iter().map(|f| format!("{prefix}{f}")));
    v
}

/// The columns of a run's outcome, after `id`, in order (`wall_s` last).
pub fn result_columns(dof: usize) -> Vec<String> {
    let mut v: Vec<String> = ["label", "law", "status", "status_detail", "t_end_s"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    v.extend(metric_names(dof, ""));
    v.extend(metric_names(dof, "steady_"));
    for p in pkm_model::PARAM_NAMES {
        v.push(format!("final_{p}"));
        v.push(format!("settle_{p}_s"));
        v.push(format!("ripple_{p}_pct"));
    }
    v.extend(
        [
            "torque_share",
            "torque_first_s",
            "speed_share",
            "speed_first_s",
            "wall_s",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    v
}

/// A run's outcome as cells (aligned with [`result_columns`]).
pub type Record = Vec<String>;

/// A cached index of the result columns, for reading many rows.
pub struct Columns {
    index: HashMap<String, usize>,
}

impl Columns {
    /// The index for a robot with `dof` joints.
    pub fn new(dof: usize) -> Self {
        Self {
            index: result_columns(dof)
                .into_iter()
                .enumerate()
                .map(|(i, c)| (c, i))
                .collect(),
        }
    }

    /// The position of a column.
    pub fn get(&self, column: &str) -> Option<usize> {
        self.index.get(column).copied()
    }

    /// The number in a record's column.
    pub fn num(&self, rec: &Record, column: &str) -> Option<f64> {
        self.get(column)
            .and_then(|i| rec.get(i))
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|v| v.is_finite())
    }

    /// The text in a record's column.
    pub fn text<'a>(&self, rec: &'a Record, column: &str) -> &'a str {
        self.get(column)
            .and_then(|i| rec.get(i))
            .map(|s| s.as_str())
            .unwrap_or("")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_outcome_columns_follow_the_robot_and_are_found_by_name() {
        let three = result_columns(3);
        let four = result_columns(4);
        assert_eq!(four.len(), three.len() + 2, "one joint column per window");
        assert_eq!(three.last().map(|s| s.as_str()), Some("wall_s"));
        assert!(four.contains(&"rmse_q4_deg".to_string()) && !three.contains(&"rmse_q4_deg".to_string()));
        assert!(four.contains(&"steady_rmse_c_mm".to_string()));
        let mut seen = std::collections::HashSet::new();
        assert!(four.iter().all(|c| seen.insert(c.clone())), "no column twice");
        assert!(FIXED_COLUMNS.iter().all(|c| !four.iter().any(|r| r == c)));
        let cols = Columns::new(4);
        let mut rec: Record = vec![String::new(); four.len()];
        let at = four.iter().position(|c| c == "rmse_c_mm").unwrap();
        rec[at] = "1.5".into();
        assert_eq!(cols.get("rmse_c_mm"), Some(at));
        assert_eq!(cols.num(&rec, "rmse_c_mm"), Some(1.5));
        assert_eq!(cols.num(&rec, "rmse_q_deg"), None);
        assert_eq!(cols.text(&rec, "no_such_column"), "");
    }
}
