//! Configuration: every law parses from TOML (`controller = "…"` plus its gains), defaults
//! round-trip, unknown fields are rejected, and `build` rejects out-of-range gains with an
//! error that names the field and the allowed range.

mod common;

use std::collections::BTreeMap;

use common::{veloce, TS};
use pkm_control::gains::ParamMap;
use pkm_control::{
    build, AdaptiveTsmGains, AugmentedPdGains, ComputedTorqueGains, ConfigError, ControllerConfig, Diag, PdGains,
    PidGains, SlotineLiGains, StandardTsmGains, TsmGains, LAW_NAMES,
};
use pkm_model::{Robot, RobotDescription};

fn parse(doc: &str) -> ControllerConfig {
    toml::from_str::<ControllerConfig>(doc).unwrap_or_else(|e| panic!("{doc}\n→ {e}"))
}

#[test]
fn every_law_parses_from_toml_with_all_its_gains() {
    let cases: Vec<(&str, ControllerConfig)> = vec![
        (
            "controller = \"pd\"\nkp = [1000, 1100, 1200, 1300]\nkd = 15.5\ngravity_compensation = true",
            ControllerConfig::Pd(PdGains {
                kp: Diag::PerJoint(vec![1000.0, 1100.0, 1200.0, 1300.0]),
                kd: Diag::Scalar(15.5),
                gravity_compensation: true,
            }),
        ),
        (
            "controller = \"pid\"\nkp = 2500\nki = 1e4\nkd = 25\nintegral_limit = 2.0\ntorque_limit = 100",
            ControllerConfig::Pid(PidGains {
                kp: Diag::Scalar(2500.0),
                ki: Diag::Scalar(1e4),
                kd: Diag::Scalar(25.0),
                integral_limit: Diag::Scalar(2.0),
                torque_limit: 100.0,
            }),
        ),
        (
            "controller = \"computed-torque\"\nkp = 4e4\nkd = 400\ntheta = [1.2, 2e-4, 0.013, 0.062]",
            ControllerConfig::ComputedTorque(ComputedTorqueGains {
                kp: Diag::Scalar(4e4),
                kd: Diag::Scalar(400.0),
                theta: Some([1.2, 2e-4, 0.013, 0.062]),
            }),
        ),
        (
            "controller = \"augmented-pd\"\nkp = 3000\nkd = [30, 30, 30, 30]",
            ControllerConfig::AugmentedPd(AugmentedPdGains {
                kp: Diag::Scalar(3000.0),
                kd: Diag::PerJoint(vec![30.0; 4]),
                theta: None,
            }),
        ),
        (
            "controller = \"slotine-li\"\nlambda = 40\nkd = 25\n[gamma_a]\nm_p = 2.0\nm_a_r_Ga = 0.01\n[initial]\nm_p = 0.5\n[bounds]\nm_p = [0.0, 5.0]",
            ControllerConfig::SlotineLi(SlotineLiGains {
                lambda: Diag::Scalar(40.0),
                kd: Diag::Scalar(25.0),
                gamma_a: ParamMap {
                    m_p: Some(2.0),
                    ma_rga: Some(0.01),
                    ..Default::default()
                },
                initial: ParamMap {
                    m_p: Some(0.5),
                    ..Default::default()
                },
                bounds: ParamMap {
                    m_p: Some([0.0, 5.0]),
                    ..Default::default()
                },
            }),
        ),
        (
            "controller = \"standard-tsm\"\nbeta = 8\nr = 0.6\nrho_s = 20\neta = 4\ne_floor = 1e-6",
            ControllerConfig::StandardTsm(StandardTsmGains {
                beta: Diag::Scalar(8.0),
                r: 0.6,
                rho_s: Diag::Scalar(20.0),
                eta: Diag::Scalar(4.0),
                e_floor: 1e-6,
                theta: None,
            }),
        ),
        (
            "controller = \"tsm\"\nbeta = 0.004\ngamma = 1.25\nrho = 0.75\nk1 = 1000\nk2 = [35, 35, 40, 40]",
            ControllerConfig::Tsm(TsmGains {
                k2: Diag::PerJoint(vec![35.0, 35.0, 40.0, 40.0]),
                ..TsmGains::default()
            }),
        ),
        (
            "controller = \"adaptive-tsm\"\nbeta = 0.004\ngamma = 1.25\nrho = 0.75\nk1 = 1000\nk2 = 35\nk3 = 20\nk4 = 1\n\
             [xi]\nm_p = 1.5\nI_a = 0.015\nI_p = 1e-4\n[initial]\nI_p = 2e-4\n[bounds]\nm_p = [0.0, 3.0]\nI_a = [0.0, 0.05]",
            ControllerConfig::AdaptiveTsm(AdaptiveTsmGains {
                xi: ParamMap {
                    m_p: Some(1.5),
                    i_p: Some(1e-4),
                    i_a: Some(0.015),
                    ma_rga: None,
                },
                initial: ParamMap {
                    i_p: Some(2e-4),
                    ..Default::default()
                },
                bounds: ParamMap {
                    m_p: Some([0.0, 3.0]),
                    i_a: Some([0.0, 0.05]),
                    ..Default::default()
                },
                ..AdaptiveTsmGains::default()
            }),
        ),
    ];
    assert_eq!(cases.len(), LAW_NAMES.len());
    let robot = veloce();
    for (doc, want) in cases {
        let got = parse(doc);
        assert_eq!(got, want, "{doc}");
        let ctrl = build(&got, &robot, TS).unwrap_or_else(|e| panic!("{doc}\n→ {e}"));
        assert_eq!(ctrl.law(), got.law());
    }
}

#[test]
fn defaults_round_trip_and_the_bare_name_means_defaults() {
    let robot = veloce();
    for name in LAW_NAMES {
        let d = ControllerConfig::default_for(name).unwrap();
        assert_eq!(d.law(), name);
        let text = toml::to_string(&d).unwrap();
        assert!(text.starts_with(&format!("controller = \"{name}\"")), "{text}");
        assert_eq!(parse(&text), d, "{text}");
        assert_eq!(parse(&format!("controller = \"{name}\"")), d);
        d.validate(&robot).unwrap();
        assert_eq!(build(&d, &robot, TS).unwrap().law(), name);
    }
}

#[test]
fn table_ii_values_are_the_tsm_defaults() {
    let t = TsmGains::default();
    assert_eq!(
        (t.beta, t.gamma, t.rho, t.k1, t.k2),
        (
            Diag::Scalar(0.004),
            1.25,
            0.75,
            Diag::Scalar(1000.0),
            Diag::Scalar(35.0)
        )
    );
    let a = AdaptiveTsmGains::default();
    assert_eq!(
        (a.beta, a.gamma, a.rho, a.k1, a.k2),
        (
            Diag::Scalar(0.004),
            1.25,
            0.75,
            Diag::Scalar(1000.0),
            Diag::Scalar(35.0)
        )
    );
    assert_eq!((a.k3, a.k4), (Diag::Scalar(20.0), Diag::Scalar(1.0)));
    assert_eq!(
        a.xi,
        ParamMap {
            m_p: Some(1.5),
            i_a: Some(0.015),
            ..Default::default()
        }
    );
    assert_eq!(a.initial, ParamMap::default());
}

#[test]
fn scenario_tables_of_named_controllers_parse() {
    let doc = r#"
[controllers.tsm]
controller = "tsm"
beta = 0.004
gamma = 1.25
rho = 0.75
k1 = 1000
k2 = 35

[controllers.atsm]
controller = "adaptive-tsm"
k3 = 20
k4 = 1
xi = { m_p = 1.5, I_a = 0.015 }

[controllers.atsm.bounds]
m_p = [0.0, 5.0]
"#;
    let parsed: BTreeMap<String, BTreeMap<String, ControllerConfig>> = toml::from_str(doc).unwrap();
    let c = &parsed["controllers"];
    assert_eq!(c["tsm"], ControllerConfig::default_for("tsm").unwrap());
    match &c["atsm"] {
        ControllerConfig::AdaptiveTsm(g) => {
            assert_eq!(g.xi, AdaptiveTsmGains::default().xi);
            assert_eq!(g.bounds.m_p, Some([0.0, 5.0]));
        }
        other => panic!("{other:?}"),
    }
}

/// Every ```toml block of the controller guide parses and builds.
#[test]
fn the_guides_toml_examples_parse_and_build() {
    let guide = include_str!("../../../docs/controllers.md");
    let robot = veloce();
    let mut blocks = 0;
    let mut rest = guide;
    while let Some(start) = rest.find("```toml\n") {
        let body = &rest[start + 8..];
        let end = body.find("```").expect("closed code block");
        let text = &body[..end];
        rest = &body[end + 3..];
        blocks += 1;
        let parsed: BTreeMap<String, BTreeMap<String, ControllerConfig>> =
            toml::from_str(text).unwrap_or_else(|e| panic!("guide block {blocks}:\n{text}\n→ {e}"));
        for (name, cfg) in &parsed["controllers"] {
            build(cfg, &robot, TS).unwrap_or_else(|e| panic!("guide controller {name}: {e}"));
        }
    }
    assert!(blocks >= 2, "the guide shows TOML examples");
}

#[test]
fn unknown_fields_and_names_are_rejected() {
    for name in LAW_NAMES {
        let err = toml::from_str::<ControllerConfig>(&format!("controller = \"{name}\"\nbogus_gain = 1")).unwrap_err();
        assert!(err.to_string().contains("unknown field `bogus_gain`"), "{name}: {err}");
    }
    // A typo of a gain, and an unknown parameter name in a ParamMap.
    let err = toml::from_str::<ControllerConfig>("controller = \"tsm\"\nK1 = 1000").unwrap_err();
    assert!(err.to_string().contains("unknown field `K1`"), "{err}");
    let err =
        toml::from_str::<ControllerConfig>("controller = \"adaptive-tsm\"\n[xi]\nm_p = 1.5\nI_A = 0.015").unwrap_err();
    assert!(
        err.to_string().contains("unknown field `I_A`") && err.to_string().contains("m_a_r_Ga"),
        "{err}"
    );
    // Unknown law, missing tag.
    let err = toml::from_str::<ControllerConfig>("controller = \"sliding\"").unwrap_err();
    assert!(
        err.to_string().contains("unknown variant `sliding`") && err.to_string().contains("adaptive-tsm"),
        "{err}"
    );
    let err = toml::from_str::<ControllerConfig>("k1 = 1000").unwrap_err();
    assert!(err.to_string().contains("missing field `controller`"), "{err}");
    // A value of the wrong type.
    assert!(toml::from_str::<ControllerConfig>("controller = \"tsm\"\nk1 = \"high\"").is_err());
    assert!(toml::from_str::<ControllerConfig>("controller = \"tsm\"\ngamma = [1.25]").is_err());
    // By name, for the factory's callers.
    match ControllerConfig::default_for("sliding") {
        Err(ConfigError::UnknownLaw { name, allowed }) => {
            assert_eq!(name, "sliding");
            for n in LAW_NAMES {
                assert!(allowed.contains(n));
            }
        }
        other => panic!("{other:?}"),
    }
}

/// Parses `doc`, builds for `robot`, and expects an `Invalid` error on `field` whose allowed
/// range mentions `allowed`.
fn rejects<const N: usize>(robot: &Robot<N>, doc: &str, field: &str, allowed: &str) {
    let cfg = parse(doc);
    let err = match build(&cfg, robot, TS) {
        Ok(_) => panic!("accepted: {doc}"),
        Err(e) => e,
    };
    match &err {
        ConfigError::Invalid {
            field: f, allowed: a, ..
        } => {
            assert_eq!(f, field, "{doc}\n→ {err}");
            assert!(a.contains(allowed), "{doc}\n→ {err}");
        }
        other => panic!("{doc}\n→ {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains(field) && msg.contains(allowed),
        "message names the field and the range: {msg}"
    );
    assert_eq!(cfg.validate(robot), Err(err));
}

#[test]
fn build_rejects_out_of_range_exponents_with_the_field_and_range() {
    let robot = veloce();
    for law in ["tsm", "adaptive-tsm"] {
        for g in ["1.0", "2.0", "0.5", "2.5", "-1.25", "nan", "inf"] {
            rejects(
                &robot,
                &format!("controller = \"{law}\"\ngamma = {g}"),
                "gamma",
                "(1, 2)",
            );
        }
        for r in ["0.0", "1.0", "1.5", "-0.5", "nan"] {
            rejects(&robot, &format!("controller = \"{law}\"\nrho = {r}"), "rho", "(0, 1)");
        }
        for b in ["0.0", "-0.004", "[0.004, 0.004, 0.0, 0.004]"] {
            rejects(&robot, &format!("controller = \"{law}\"\nbeta = {b}"), "beta", "> 0");
        }
        rejects(&robot, &format!("controller = \"{law}\"\nk1 = -1000"), "k1", "> 0");
        rejects(&robot, &format!("controller = \"{law}\"\nk2 = 0"), "k2", "> 0");
        rejects(
            &robot,
            &format!("controller = \"{law}\"\nk1 = [1000, 1000, 1000]"),
            "k1",
            "4 values",
        );
    }
    for r in ["0.0", "1.0", "-0.2"] {
        rejects(
            &robot,
            &format!("controller = \"standard-tsm\"\nr = {r}"),
            "r",
            "(0, 1)",
        );
    }
}

#[test]
fn build_rejects_negative_gains_and_wrong_vector_lengths() {
    let robot = veloce();
    let cases = [
        ("controller = \"pd\"\nkp = -1", "kp", "≥ 0"),
        ("controller = \"pd\"\nkd = [20, 20, -20, 20]", "kd", "≥ 0"),
        ("controller = \"pd\"\nkp = [1, 2, 3]", "kp", "4 values"),
        ("controller = \"pid\"\nki = -1", "ki", "≥ 0"),
        ("controller = \"pid\"\nintegral_limit = -5", "integral_limit", "≥ 0"),
        ("controller = \"pid\"\ntorque_limit = 0", "torque_limit", "> 0"),
        ("controller = \"pid\"\nkd = [1, 2, 3, 4, 5]", "kd", "4 values"),
        ("controller = \"computed-torque\"\nkp = -1e4", "kp", "≥ 0"),
        (
            "controller = \"computed-torque\"\ntheta = [1.159, nan, 0.0129, 0.0621]",
            "theta",
            "finite",
        ),
        ("controller = \"augmented-pd\"\nkd = -20", "kd", "≥ 0"),
        ("controller = \"slotine-li\"\nlambda = 0", "lambda", "> 0"),
        ("controller = \"slotine-li\"\nkd = [20, 20, 20]", "kd", "4 values"),
        (
            "controller = \"slotine-li\"\n[gamma_a]\nm_p = -5",
            "slotine-li.gamma_a.m_p",
            "≥ 0",
        ),
        ("controller = \"standard-tsm\"\neta = 0", "eta", "> 0"),
        ("controller = \"standard-tsm\"\nrho_s = -2", "rho_s", "≥ 0"),
        ("controller = \"standard-tsm\"\nbeta = -10", "beta", "> 0"),
        ("controller = \"standard-tsm\"\ne_floor = 0", "e_floor", "> 0"),
        ("controller = \"adaptive-tsm\"\nk3 = -20", "k3", "> 0"),
        ("controller = \"adaptive-tsm\"\nk4 = [1, 1, 1, 1, 1]", "k4", "4 values"),
        (
            "controller = \"adaptive-tsm\"\n[xi]\nI_a = -0.015",
            "adaptive-tsm.xi.I_a",
            "≥ 0",
        ),
        (
            "controller = \"adaptive-tsm\"\n[xi]\nm_p = 0",
            "adaptive-tsm.xi",
            "at least one",
        ),
        (
            "controller = \"adaptive-tsm\"\n[initial]\nm_p = 2.0\n[bounds]\nm_p = [0.0, 1.5]",
            "adaptive-tsm.initial.m_p",
            "within bounds",
        ),
        (
            "controller = \"adaptive-tsm\"\n[bounds]\nI_a = [0.05, 0.0]",
            "adaptive-tsm.bounds.I_a",
            "lower ≤ upper",
        ),
        (
            "controller = \"adaptive-tsm\"\n[initial]\nm_p = inf",
            "adaptive-tsm.initial.m_p",
            "finite",
        ),
    ];
    for (doc, field, allowed) in cases {
        rejects(&robot, doc, field, allowed);
    }
}

#[test]
fn a_bad_entry_of_a_gain_list_is_named_by_its_joint_from_1() {
    let robot = veloce();
    for (doc, want) in [
        ("controller = \"pd\"\nkd = [20, 20, -20, 20]", "-20 at joint 3"),
        (
            "controller = \"tsm\"\nbeta = [0.004, 0.0, 0.004, 0.004]",
            "0 at joint 2",
        ),
        ("controller = \"adaptive-tsm\"\nk3 = [20, 20, 20, -1]", "-1 at joint 4"),
        (
            "controller = \"computed-torque\"\ntheta = [1.159, nan, 0.0129, 0.0621]",
            "NaN for I_p",
        ),
    ] {
        let err = build(&parse(doc), &robot, TS).err().expect("rejected");
        let msg = err.to_string();
        assert!(msg.contains(want), "{doc}\n→ {msg}");
        assert!(
            !msg.contains("[0]") && !msg.contains("[1]") && !msg.contains("[2]"),
            "{msg}"
        );
    }
}

/// A gain of the wrong type says which key and what it found (serde's own message for the
/// scalar-or-list gains was "data did not match any variant of untagged enum Diag").
#[test]
fn a_wrongly_typed_gain_names_its_key_and_what_it_found() {
    for (doc, key, found) in [
        ("controller = \"tsm\"\nk1 = \"high\"", "`k1`", "got a string \"high\""),
        ("controller = \"adaptive-tsm\"\nk2 = true", "`k2`", "got a boolean"),
        ("controller = \"pd\"\nkp = { a = 1 }", "`kp`", "got a table"),
        (
            "controller = \"pid\"\nki = [1, 2, \"x\", 4]",
            "`ki`",
            "joint 3 of the list: expected a number, got a string \"x\"",
        ),
        (
            "controller = \"slotine-li\"\nlambda = \"fast\"",
            "`lambda`",
            "got a string",
        ),
        ("controller = \"tsm\"\ngamma = [1.25]", "`gamma`", "expected f64"),
        (
            "controller = \"standard-tsm\"\ntheta = \"nominal\"",
            "`theta`",
            "string",
        ),
        ("controller = \"adaptive-tsm\"\n[xi]\nm_p = \"x\"", "`xi`", "string"),
    ] {
        let msg = toml::from_str::<ControllerConfig>(doc).unwrap_err().to_string();
        assert!(msg.contains(key) && msg.contains(found), "{doc}\n→ {msg}");
        assert!(!msg.contains("untagged enum"), "{msg}");
        if key != "`gamma`" && key != "`theta`" && key != "`xi`" {
            assert!(msg.contains("expected a number"), "{msg}");
        }
    }
}

/// Slotine-Li's adaptation gain Γ_a was configured under `xi`, the name of the adaptive TSM's Ξ;
/// the old key is an error that names the new one.
#[test]
fn slotine_li_xi_is_rejected_naming_gamma_a() {
    let msg = toml::from_str::<ControllerConfig>("controller = \"slotine-li\"\nxi = { m_p = 5.0, I_a = 0.05 }")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("`xi`") && msg.contains("`gamma_a`"), "{msg}");
    let g = match toml::from_str::<ControllerConfig>("controller = \"slotine-li\"\ngamma_a = { m_p = 5.0, I_a = 0.05 }")
        .unwrap()
    {
        ControllerConfig::SlotineLi(g) => g,
        other => panic!("{other:?}"),
    };
    assert_eq!(g, SlotineLiGains::default());
    // and it round-trips under the new name
    let text = toml::to_string(&ControllerConfig::SlotineLi(g.clone())).unwrap();
    assert!(text.contains("gamma_a") && !text.contains("xi"), "{text}");
    assert_eq!(
        toml::from_str::<ControllerConfig>(&text).unwrap(),
        ControllerConfig::SlotineLi(g)
    );
}

#[test]
fn per_joint_lengths_follow_the_robot() {
    // The 3-leg Delta takes 3 values per joint vector, not 4.
    let delta = Robot::<3>::new(RobotDescription::delta()).unwrap();
    rejects(
        &delta,
        "controller = \"tsm\"\nk1 = [1000, 1000, 1000, 1000]",
        "k1",
        "3 values",
    );
    build(&parse("controller = \"tsm\"\nk1 = [1000, 1000, 1000]"), &delta, TS).unwrap();
    for name in LAW_NAMES {
        build(&ControllerConfig::default_for(name).unwrap(), &delta, TS).unwrap();
    }
}

#[test]
fn build_rejects_a_bad_sample_time() {
    let robot = veloce();
    let cfg = ControllerConfig::default_for("adaptive-tsm").unwrap();
    for ts in [0.0, -1e-4, f64::NAN, f64::INFINITY] {
        match build(&cfg, &robot, ts) {
            Err(ConfigError::Invalid { field, .. }) => assert_eq!(field, "sample_time"),
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("accepted T_s = {ts}"),
        }
    }
}

#[test]
fn the_adapted_set_follows_the_adaptation_gains() {
    let c = ControllerConfig::default_for("pd").unwrap();
    assert_eq!(c.adapted(), [false; 4]);
    let a = ControllerConfig::default_for("adaptive-tsm").unwrap();
    assert!(a.adapted().iter().any(|&b| b));
}
