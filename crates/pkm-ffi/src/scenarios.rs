//! A scenario's controller configurations, for `pkm_controller_from_scenario`: the
//! `[controllers.*]` tables of a built-in scenario (the files of `scenarios/`, the same texts
//! `pkm simulate` runs) or of a scenario's TOML text, looked up by label or law name. Only the
//! controllers' tables are read: the C library does not link the simulator.

use pkm_control::ControllerConfig;

/// The built-in scenarios, by name: the files `pkm_sim::scenario::BUILTIN` holds (a test
/// checks that the two lists agree).
pub const BUILTIN: [(&str, &str); 4] = [
    ("paper-s1", include_str!("../../../scenarios/paper-s1.toml")),
    ("paper-s2", include_str!("../../../scenarios/paper-s2.toml")),
    ("pick-and-place", include_str!("../../../scenarios/pick-and-place.toml")),
    ("excitation", include_str!("../../../scenarios/excitation.toml")),
];

fn builtin_names() -> String {
    BUILTIN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// The configuration a scenario gives the controller `label` (a label of its
/// `[controllers.*]` tables, or a law name: the first controller of that law). `scenario` is
/// a built-in name or the TOML text of a scenario.
pub fn controller_config(scenario: &str, label: &str) -> Result<ControllerConfig, String> {
    let (name, text) = match BUILTIN.iter().find(|(n, _)| *n == scenario) {
        Some((n, t)) => (format!("scenario {n}"), *t),
        None if scenario.contains('=') || scenario.contains('\n') => ("the scenario".to_string(), scenario),
        None => {
            return Err(format!(
                "no built-in scenario `{scenario}` (allowed: {}, or the TOML text of a scenario)",
                builtin_names()
            ))
        }
    };
    let doc: toml::Table = toml::from_str(text).map_err(|e| format!("{name}: {}", e.message().trim()))?;
    let controllers = doc
        .get("controllers")
        .and_then(|c| c.as_table())
        .ok_or_else(|| format!("{name} has no [controllers.LABEL] table"))?;
    let by_label = controllers.get(label);
    let by_law = || {
        controllers
            .values()
            .find(|c| c.get("controller").and_then(|l| l.as_str()) == Some(label))
    };
    let table = by_label.or_else(by_law).ok_or_else(|| {
        format!(
            "no controller `{label}` in {name} (it has: {})",
            controllers.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    })?;
    let body = toml::to_string(table).map_err(|e| format!("{name}, controller `{label}`: {e}"))?;
    crate::parse_controller_config(&body).map_err(|e| format!("{name}, controller `{label}`: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_label_or_a_law_name_finds_the_scenarios_table() {
        let a = controller_config("paper-s1", "Adaptive TSM").unwrap();
        assert_eq!(a.law(), "adaptive-tsm");
        assert_eq!(controller_config("paper-s1", "adaptive-tsm").unwrap(), a);
        let e = controller_config("paper-s1", "nonesuch").unwrap_err();
        assert!(
            e.contains("no controller `nonesuch` in scenario paper-s1 (it has: TSM, Adaptive TSM"),
            "{e}"
        );
        let e = controller_config("nonesuch", "TSM").unwrap_err();
        assert!(e.contains("allowed: paper-s1, paper-s2"), "{e}");
        let text = "[controllers.Mine]\ncontroller = \"pd\"\nkp = 300.0\n";
        assert_eq!(controller_config(text, "Mine").unwrap().law(), "pd");
        let e = controller_config("[controllers.Mine]\ncontroller = \"pd\"\nkp = \"x\"\n", "Mine").unwrap_err();
        assert!(e.contains("`kp`"), "{e}");
    }
}
