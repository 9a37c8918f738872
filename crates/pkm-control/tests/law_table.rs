//! The law table (`laws!` in lib.rs) is the one list of the laws: every list derived from it
//! agrees with what the built controllers do, and every gain a law takes has its words and a
//! row in docs/controllers.md.

use pkm_control::{build, gains, ControllerConfig, ADAPTIVE_LAWS, LAW_NAMES};
use pkm_model::{Robot, RobotDescription};

fn veloce() -> Robot<4> {
    Robot::new(RobotDescription::veloce()).unwrap()
}

#[test]
fn the_adaptive_laws_are_those_whose_controllers_estimate() {
    let robot = veloce();
    let mut adaptive = Vec::new();
    for name in LAW_NAMES {
        let cfg = ControllerConfig::default_for(name).unwrap();
        assert_eq!(cfg.law(), name);
        let ctrl = build(&cfg, &robot, 1e-4).unwrap();
        assert_eq!(ctrl.law(), name, "the controller's LAW constant");
        assert_eq!(ctrl.estimates().is_some(), cfg.is_adaptive(), "{name}");
        if cfg.is_adaptive() {
            adaptive.push(name);
        }
    }
    assert_eq!(adaptive, ADAPTIVE_LAWS);
    assert_eq!(ADAPTIVE_LAWS, ["slotine-li", "adaptive-tsm"]);
}

#[test]
fn every_gain_of_every_law_has_words_and_a_row_in_the_docs() {
    let docs = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/controllers.md")).unwrap();
    let mut seen = 0;
    for name in LAW_NAMES {
        let cfg = ControllerConfig::default_for(name).unwrap();
        let toml::Value::Table(t) = toml::Value::try_from(&cfg).unwrap() else {
            panic!("{name}: not a table");
        };
        assert_eq!(t["controller"].as_str(), Some(name));
        for key in t.keys().filter(|k| *k != "controller") {
            seen += 1;
            let row = format!("| `{key}` |");
            assert!(docs.contains(&row), "docs/controllers.md has no row {row} ({name})");
            // booleans are switches, not gains with a meaning and a unit
            if !t[key].is_bool() {
                assert!(
                    gains::meaning(key).is_some(),
                    "{name}: gain `{key}` has no words in gains::meaning"
                );
            }
        }
    }
    assert!(seen > 20, "only {seen} gains seen");
}

#[cfg(feature = "toml")]
#[test]
fn a_configuration_parses_from_toml_and_its_errors_say_where() {
    let cfg = ControllerConfig::from_toml("controller = \"adaptive-tsm\"\nk1 = 900.0\n").unwrap();
    assert_eq!(cfg.law(), "adaptive-tsm");
    assert_ne!(cfg, ControllerConfig::default_for("adaptive-tsm").unwrap());
    // a syntax error has its line; a value of the wrong type names its key (the law's tag is
    // read first, so the parser no longer knows the line)
    let e = ControllerConfig::from_toml("controller = \"pd\"\n\nkp = = 3\n").unwrap_err();
    assert!(e.to_string().starts_with("controller configuration (line 3): "), "{e}");
    let e = ControllerConfig::from_toml("controller = \"adaptive-tsm\"\n\nk1 = \"big\"\n").unwrap_err();
    let words = e.to_string();
    assert!(
        words.contains("`k1`") && words.contains("got a string \"big\""),
        "{words}"
    );
    let e = ControllerConfig::from_toml("controller = \"nonesuch\"").unwrap_err();
    assert!(e.to_string().contains("nonesuch"), "{e}");
}
