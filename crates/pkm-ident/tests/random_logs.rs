//! Random identify logs through the library's whole path (`parse_log`, `preprocess`,
//! `identify`, the report and the snippet): columns missing, doubled or shuffled, a byte order
//! mark, NaN and infinite cells, constant, tiny and huge values, few rows, irregular times,
//! random settings (cut-off, order, decimation, torque delay, trim, window, hold-out,
//! offsets). Whatever the input: no panic, an error in words or an identification none of
//! whose reported numbers is NaN. The inputs are bounded (at most 1,500 rows of 4 joints), so
//! every case takes a bounded time.

use pkm_ident::report::{markdown, snippet_toml, ReportContext};
use pkm_ident::{identify, parse_log, preprocess, FrictionModel, Identification, Preprocessing, Settings};
use pkm_model::{Robot, RobotDescription, Vector};
use proptest::prelude::*;

/// How a column's values are made.
#[derive(Clone, Debug)]
enum Values {
    /// A smooth motion about the home pose (positions) or a smooth torque.
    Smooth { amp: f64, freq: f64 },
    /// One value throughout.
    Constant(f64),
    /// Pseudo-random numbers of a magnitude (tiny to huge).
    Noise { scale: f64 },
    /// Smooth, with a non-finite or unparsable cell somewhere.
    Poisoned { at: usize, cell: &'static str },
}

fn values() -> impl Strategy<Value = Values> {
    prop_oneof![
        30 => (0.0f64..0.2, 0.1f64..4.0).prop_map(|(amp, freq)| Values::Smooth { amp, freq }),
        1 => prop_oneof![Just(0.0), Just(1e-300), Just(-2.0), Just(1e300)].prop_map(Values::Constant),
        1 => prop_oneof![Just(1e-12), Just(1e-6), Just(1.0), Just(1e6), Just(1e200)].prop_map(|scale| Values::Noise { scale }),
        1 => (0usize..1500, prop_oneof![Just("NaN"), Just("inf"), Just("-inf"), Just("1e999"), Just(""), Just("x")])
            .prop_map(|(at, cell)| Values::Poisoned { at, cell }),
    ]
}

#[derive(Clone, Debug)]
struct Case {
    rows: usize,
    rate: f64,
    jitter: Option<(usize, f64)>,
    columns: Vec<(usize, Values)>,
    drop_column: Option<usize>,
    double_column: Option<usize>,
    bom: bool,
    seed: u64,
    cutoff: f64,
    order: usize,
    decimate: Option<usize>,
    torque_delay: f64,
    trim: Option<f64>,
    window: Option<[f64; 2]>,
    holdout: f64,
    friction: u8,
    offsets: bool,
}

fn case() -> impl Strategy<Value = Case> {
    (
        (
            prop_oneof![1 => 0usize..40, 6 => 40usize..1500],
            prop_oneof![2 => Just(100.0), 8 => Just(1000.0), 2 => Just(250.0), 1 => Just(1e-3), 1 => Just(1e6)],
            proptest::option::weighted(0.1, (0usize..1500, -1.0f64..2.0)),
            proptest::collection::vec(values(), 9),
            proptest::option::weighted(0.05, 0usize..9),
            proptest::option::weighted(0.05, 0usize..9),
            any::<bool>(),
            any::<u64>(),
            proptest::bool::weighted(0.1),
        ),
        (
            prop_oneof![3 => Just(20.0), 1 => 0.01f64..200.0],
            prop_oneof![4 => 1usize..9, 1 => 0usize..14],
            proptest::option::weighted(0.2, 0usize..40),
            prop_oneof![4 => Just(0.0), 4 => 0.0f64..0.01, 1 => 0.0f64..0.3, 1 => Just(11.0)],
            proptest::option::weighted(0.2, 0.0f64..2.0),
            proptest::option::weighted(0.2, (-1.0f64..3.0, -1.0f64..3.0).prop_map(|(a, b)| [a, b])),
            prop_oneof![Just(0.25), 0.0f64..0.95],
            0u8..3,
            any::<bool>(),
        ),
    )
        .prop_map(
            |(
                (rows, rate, jitter, cols, drop_column, double_column, bom, seed, still),
                (cutoff, order, decimate, torque_delay, trim, window, holdout, friction, offsets),
            )| Case {
                rows,
                rate,
                jitter,
                columns: cols
                    .into_iter()
                    .enumerate()
                    .map(|(j, v)| match v {
                        // a robot at rest: its positions constant (torques as drawn)
                        _ if still && (1..=4).contains(&j) => (j, Values::Smooth { amp: 0.0, freq: 1.0 }),
                        v => (j, v),
                    })
                    .collect(),
                drop_column,
                double_column,
                bom,
                seed,
                cutoff,
                order,
                decimate,
                torque_delay,
                trim,
                window,
                holdout,
                friction,
                offsets,
            },
        )
}

const NAMES: [&str; 9] = ["t", "q1", "q2", "q3", "q4", "tau1", "tau2", "tau3", "tau4"];

fn csv(c: &Case, q_home: &Vector<4>) -> String {
    let mut s = c.seed | 1;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let mut header: Vec<usize> = (0..9).filter(|j| Some(*j) != c.drop_column).collect();
    if let Some(d) = c.double_column {
        header.push(d);
    }
    // shuffle deterministically
    for i in (1..header.len()).rev() {
        let j = ((next() + 1.0) * 0.5 * (i + 1) as f64) as usize % (i + 1);
        header.swap(i, j);
    }
    let mut text = String::new();
    if c.bom {
        text.push('\u{feff}');
    }
    text.push_str("# random log\n");
    text.push_str(&header.iter().map(|&j| NAMES[j]).collect::<Vec<_>>().join(","));
    text.push_str(",extra\n");
    for k in 0..c.rows {
        let mut t = k as f64 / c.rate;
        if let Some((at, dt)) = c.jitter {
            if k >= at {
                t += dt / c.rate;
            }
        }
        let cells: Vec<String> = header
            .iter()
            .map(|&j| {
                if j == 0 {
                    return format!("{t}");
                }
                let base = if (1..=4).contains(&j) { q_home[j - 1] } else { -2.0 };
                let v = match &c.columns[j].1 {
                    Values::Smooth { amp, freq } => {
                        base + amp * (2.0 * std::f64::consts::PI * freq * t + j as f64).sin()
                    }
                    Values::Constant(v) => *v,
                    Values::Noise { scale } => base + scale * next(),
                    Values::Poisoned { at, cell } => {
                        if k == *at {
                            return cell.to_string();
                        }
                        base + 0.05 * (6.0 * t + j as f64).sin()
                    }
                };
                format!("{v}")
            })
            .collect();
        text.push_str(&cells.join(","));
        text.push_str(",0\n");
    }
    text
}

/// Every number an identification reports: none may be NaN (an infinite condition number is
/// the documented value of a rank-deficient log).
fn assert_no_nan(id: &Identification) {
    let mut nums: Vec<(String, f64)> = Vec::new();
    for e in &id.estimates {
        nums.push((format!("{} value", e.name), e.value));
        nums.push((format!("{} std error", e.name), e.std_error));
        nums.push((format!("{} undetermined", e.name), e.undetermined));
        nums.push((format!("{} excitation", e.name), e.excitation.share()));
        nums.push((format!("{} relative std error", e.name), e.relative_std_error_percent()));
    }
    for (j, v) in id.theta.iter().enumerate() {
        nums.push((format!("theta[{j}]"), *v));
    }
    for v in id.viscous.iter().chain(&id.coulomb).chain(&id.offsets).flatten() {
        nums.push(("friction/offset".into(), *v));
    }
    for d in &id.detected_offsets {
        nums.push(("detected offset".into(), d.value));
        nums.push(("detected offset se".into(), d.std_error));
    }
    nums.push(("condition number".into(), id.condition_number));
    nums.push(("autocorrelation".into(), id.residual_autocorrelation));
    for v in id
        .singular_values
        .iter()
        .chain(&id.joint_residual_std)
        .chain(&id.joint_weights)
    {
        nums.push(("svd/weights".into(), *v));
    }
    let stats = [
        Some(&id.estimation),
        id.validation.as_ref(),
        id.validation_nominal.as_ref(),
    ];
    for s in stats.into_iter().flatten() {
        nums.push(("rmse all".into(), s.rmse_all));
        nums.push(("relative %".into(), s.relative_percent));
        for v in s.rmse.iter().chain(&s.rms_torque) {
            nums.push(("rmse".into(), *v));
        }
    }
    for (what, v) in &nums {
        assert!(!v.is_nan(), "{what} is NaN: {id:#?}");
    }
    for e in &id.estimates {
        assert!(e.value.is_finite() && e.std_error.is_finite(), "{}: {e:?}", e.name);
        assert_eq!(e.determined, e.why_not.is_none());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn random_logs_give_an_error_in_words_or_numbers_without_nan(c in case()) {
        let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        let (kin, _, _) = robot
            .inverse_models(&robot.home, &Vector::<4>::zeros(), &Vector::<4>::zeros())
            .unwrap();
        let text = csv(&c, &kin.q);
        let pre = Preprocessing {
            cutoff_hz: c.cutoff,
            order: c.order,
            decimate: c.decimate,
            torque_delay_s: c.torque_delay,
            trim_s: c.trim,
            window: c.window,
            coulomb_smoothing: 1e-3,
        };
        let settings = Settings {
            friction: [FrictionModel::None, FrictionModel::Viscous, FrictionModel::ViscousCoulomb][c.friction as usize],
            holdout: c.holdout,
            offsets: c.offsets,
            ..Settings::default()
        };
        let log = match parse_log::<4>(&text, "random.csv") {
            Ok(log) => log,
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("random.csv"), "{msg}");
                prop_assert!(!msg.contains('\n'), "{msg}");
                return Ok(());
            }
        };
        let sig = match preprocess(&log, &pre) {
            Ok(s) => s,
            Err(e) => {
                prop_assert!(!e.to_string().is_empty());
                return Ok(());
            }
        };
        for v in sig.q.iter().chain(&sig.qd).chain(&sig.qdd).chain(&sig.tau) {
            // a filter overflow (1e300 torques) is refused downstream, never a NaN upstream
            // that passes unseen: check that identify refuses what is not finite
            if v.iter().any(|x| !x.is_finite()) {
                prop_assert!(identify(&robot, &sig, &settings).is_err());
                return Ok(());
            }
        }
        match identify(&robot, &sig, &settings) {
            Ok(id) => {
                assert_no_nan(&id);
                let ctx = ReportContext {
                    log: "random.csv".into(),
                    robot: "veloce".into(),
                    log_samples: log.len(),
                    log_rate_hz: log.rate_hz(),
                    log_span: [log.t[0], *log.t.last().unwrap()],
                    kept_samples: sig.len(),
                    decimation: sig.decimation,
                    preprocessing: pre.clone(),
                    settings: settings.clone(),
                    torque_delay_note: "random".into(),
                    comparisons: Vec::new(),
                };
                let snippet = snippet_toml(&id, &ctx);
                prop_assert!(!snippet.contains("NaN"), "{snippet}");
                // an unusable snippet has no line that is not a comment
                if !id.usable {
                    prop_assert!(snippet.lines().all(|l| l.starts_with('#')), "{snippet}");
                }
                let md = markdown(&id, &ctx, &[]);
                prop_assert!(!md.contains("NaN"), "{md}");
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(!msg.is_empty() && !msg.contains('\n'), "{msg}");
            }
        }
    }
}
