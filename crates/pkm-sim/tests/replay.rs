//! The 3D replay: the page embeds exactly the runs' motion (decoded and compared with the CSV
//! series of the same run), its scene comes from the robot description (Veloce, Delta, a
//! user's TOML robot), user strings cannot inject markup, `outputs.replay = "none"` writes
//! nothing, and recording the motion does not allocate inside the run loop.

use std::collections::HashMap;
use std::path::Path;

use pkm_model::{Robot, RobotDescription, Vector};
use pkm_sim::experiment::run_scenario;
use pkm_sim::replay::{
    read_embedded, replay_html, scene_geometry, JointSource, MotionTrack, ReplayError, ReplayFormat, ReplayMeta,
    ReplayRun, DISPLAY_RATE_HZ, VIEWER_JS,
};
use pkm_sim::scenario::{self, Scenario};

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

fn short_s1(duration: f64, controllers: &[&str]) -> Scenario {
    let (mut sc, _) = scenario::load("paper-s1").unwrap();
    sc.duration = duration;
    sc.outputs.plots = false;
    sc.controllers.retain(|l, _| controllers.contains(&l.as_str()));
    assert_eq!(sc.controllers.len(), controllers.len());
    sc
}

/// The CSV series as columns by name.
fn read_csv(path: &Path) -> HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for line in lines {
        for (i, cell) in line.split(',').enumerate() {
            cols[i].push(cell.parse().unwrap_or(f64::NAN));
        }
    }
    names.into_iter().zip(cols).collect()
}

/// Equal up to the last bit (the header's JSON numbers are parsed by serde_json, which may
/// round the last bit differently; browsers parse them exactly).
fn same3(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 2.3e-16 * y.abs())
}

fn close_f32(decoded: f32, value: f64) -> bool {
    // f32 rounding of the value (half an ulp, relative 2^-24), nothing more
    (decoded as f64 - value).abs() <= value.abs() * 6.0e-8 + 1e-30
}

#[test]
fn embedded_motion_is_the_runs_motion_and_matches_the_csv_series() {
    let sc = short_s1(0.6, &["TSM", "Adaptive TSM"]);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let rep = run_scenario(&sc, None, None, &out, true).unwrap();
    let html = std::fs::read_to_string(out.join("replay.html")).unwrap();
    assert!(std::fs::read_to_string(out.join("report.md"))
        .unwrap()
        .contains("[replay.html](replay.html)"));
    let e = read_embedded(&html).unwrap();
    let h = &e.header;
    assert_eq!(h.title, "paper-s1");
    assert_eq!(h.runs.len(), 2);
    // 0.6 s at 100 Hz: frames at k = 0, 100, ..., 5900 of 6000 steps
    assert_eq!(h.frames, 60);
    assert!((h.rate_hz - DISPLAY_RATE_HZ).abs() < 1e-9, "{}", h.rate_hz);
    let t = e.block("t", None).unwrap();
    let xd = e.block("x_desired", None).unwrap();
    for (i, r) in rep.results.iter().enumerate() {
        let hr = &h.runs[i];
        assert_eq!(hr.label, r.label);
        assert_eq!(hr.law, r.law);
        assert!(hr.completed && hr.has_true_pose);
        assert_eq!(hr.joints, JointSource::Measured);
        let hm = hr.metrics.as_ref().unwrap();
        let m = r.metrics.as_ref().unwrap();
        assert!((hm.rmse_c_mm - m.rmse_c_mm).abs() <= 1e-15 * m.rmse_c_mm);
        assert_eq!(hm.samples, m.samples);
        let m = &r.motion;
        assert_eq!((m.len(), hr.frames), (60, 60));
        // exactly the recorded motion, to f32
        for (name, rec) in [
            ("x_measured", m.x_measured()),
            ("x_true", m.x_true()),
            ("q", m.q()),
            ("torque", m.torque()),
        ] {
            let dec = e.block(name, Some(i)).unwrap();
            assert_eq!(dec.len(), rec.len(), "{name}");
            for (a, b) in dec.iter().zip(rec) {
                assert_eq!(*a, *b as f32, "{name}");
            }
        }
        // and the same as the CSV series of that run (1 kHz records: every 10th row)
        let csv = read_csv(r.series.as_ref().unwrap());
        let ct = &csv["t"];
        let x_true = e.block("x_true", Some(i)).unwrap();
        let xm = e.block("x_measured", Some(i)).unwrap();
        let q = e.block("q", Some(i)).unwrap();
        let tau = e.block("torque", Some(i)).unwrap();
        let pose = ["x", "y", "z", "alpha"];
        for k in 0..60 {
            let row = ct.iter().position(|v| (v - t[k] as f64).abs() < 1e-6).unwrap();
            assert_eq!(row, 10 * k, "frame {k} is CSV row {row}");
            assert!(close_f32(t[k], ct[row]));
            for c in 0..4 {
                assert!(
                    close_f32(xd[4 * k + c], csv[&format!("Xd_{}", pose[c])][row]),
                    "X_d frame {k}"
                );
                assert!(
                    close_f32(xm[4 * k + c], csv[&format!("X_{}", pose[c])][row]),
                    "X frame {k}"
                );
                assert!(close_f32(q[4 * k + c], csv[&format!("q{}", c + 1)][row]), "q frame {k}");
                assert!(
                    close_f32(tau[4 * k + c], csv[&format!("tau{}", c + 1)][row]),
                    "tau frame {k}"
                );
                // the true pose is not in the CSV; it differs from the measured one by the
                // encoders' resolution only (micrometres, microradians)
                assert!((x_true[4 * k + c] - xm[4 * k + c]).abs() < 2e-4, "true pose frame {k}");
            }
        }
    }
}

fn robot_toml_variant() -> RobotDescription {
    let mut d = RobotDescription::veloce();
    d.name = "my-veloce".into();
    d.rear_arm = 0.21;
    d.forearm = 0.55;
    d.legs[1].pivot = [0.0, 0.17, 0.01];
    d.legs[2].attach = [-0.065, 0.0, 0.0];
    if let pkm_model::PlateDescription::Screw { lead, h0 } = &mut d.plate {
        *lead = 0.12;
        *h0 = 0.045;
    }
    d
}

#[test]
fn scene_geometry_comes_from_the_robot_description() {
    // a user's TOML robot, referenced by a scenario file, changes the embedded scene
    let dir = tempfile::tempdir().unwrap();
    let desc = robot_toml_variant();
    std::fs::write(dir.path().join("my-veloce.toml"), pkm_sim::robot_file::to_toml(&desc)).unwrap();
    let mut sc = short_s1(0.1, &["PD"]);
    sc.robot = "my-veloce.toml".into();
    sc.outputs.csv = false;
    let out = dir.path().join("run");
    run_scenario(&sc, Some(dir.path()), None, &out, true).unwrap();
    let e = read_embedded(&std::fs::read_to_string(out.join("replay.html")).unwrap()).unwrap();
    let s = &e.header.scene;
    assert_eq!(s.name, "my-veloce");
    assert_eq!((s.dof, s.legs.len()), (4, 4));
    assert_eq!((s.rear_arm, s.forearm), (0.21, 0.55));
    assert!(same3(s.legs[1].pivot, [0.0, 0.17, 0.01]));
    assert!(same3(s.legs[2].attach, [-0.065, 0.0, 0.0]));
    assert_eq!(s.plate.kind, "screw");
    assert!((s.plate.k - 0.12 / (2.0 * std::f64::consts::PI)).abs() < 1e-15);
    assert_eq!(s.plate.h0, 0.045);
    let parts: Vec<&str> = s.legs.iter().map(|l| l.part.as_str()).collect();
    assert_eq!(parts, ["A", "B", "A", "B"]);
    // directions and actuator axes: e_i from the azimuths, axis = e_z × e_i
    for (i, l) in s.legs.iter().enumerate() {
        let b = (90.0 * i as f64).to_radians();
        assert!((l.dir[0] - b.cos()).abs() < 1e-15 && (l.dir[1] - b.sin()).abs() < 1e-15);
        assert!((l.axis[0] + b.sin()).abs() < 1e-15 && (l.axis[1] - b.cos()).abs() < 1e-15);
        assert_eq!(l.axis[2], 0.0);
    }
    // the drawn sizes follow the robot too: the base sits above the highest pivot
    assert!(s.display.base_z > 0.01);
    assert!((s.display.rod_spacing - (0.3f64 * 0.21).min(0.06)).abs() < 1e-15);
    // and the default Veloce differs
    let v = scene_geometry(&Robot::<4>::new(RobotDescription::veloce()).unwrap());
    assert_eq!((v.rear_arm, v.forearm), (0.2, 0.53));
    assert_ne!(v.legs[1].pivot, s.legs[1].pivot);
    assert_eq!(
        v.workspace_min,
        vec![-0.1525, -0.1525, -0.6, -std::f64::consts::FRAC_PI_2]
    );
}

#[test]
fn a_delta_replay_has_three_legs_and_a_rigid_plate() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"
name = "delta-short"
robot = "delta"
duration = 0.3
[plant.friction]
viscous = 0.001
coulomb = 0.002
[trajectory]
kind = "t2"
a = 0.03
b = 0.03
c = 0.01
z0 = -0.25
alpha_amp_deg = 0.0
ramp = 1.0
[outputs]
plots = false
[controllers."Computed torque"]
controller = "computed-torque"
"#;
    let sc = scenario::load_str(text, "delta.toml").unwrap();
    let out = dir.path().join("run");
    let rep = run_scenario(&sc, None, None, &out, true).unwrap();
    assert!(rep.all_completed());
    let e = read_embedded(&std::fs::read_to_string(out.join("replay.html")).unwrap()).unwrap();
    let s = &e.header.scene;
    assert_eq!((s.name.as_str(), s.dof, s.legs.len()), ("delta", 3, 3));
    assert_eq!((s.plate.kind.as_str(), s.plate.k, s.plate.h0), ("rigid", 0.0, 0.0));
    let d = RobotDescription::delta();
    for (l, ld) in s.legs.iter().zip(&d.legs) {
        assert!(same3(l.pivot, ld.pivot), "{:?} {:?}", l.pivot, ld.pivot);
        assert!(same3(l.attach, ld.attach));
        assert_eq!(l.part, "A");
    }
    assert_eq!(e.header.frames, 30);
    assert_eq!(e.block("q", Some(0)).unwrap().len(), 3 * 30);
}

#[test]
fn labels_and_names_cannot_inject_markup() {
    let evil = "</script><img src=x onerror=alert(1)><!--";
    let mut sc = short_s1(0.05, &["PD"]);
    let c = sc.controllers.shift_remove("PD").unwrap();
    sc.controllers.insert(evil.to_string(), c);
    sc.name = "s1 <b>bold</b> & \"quoted\" 'x'".into();
    sc.description = "</SCRIPT><svg onload=alert(2)> \u{2028}".into();
    sc.outputs.csv = false;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    run_scenario(&sc, None, None, &out, true).unwrap();
    let html = std::fs::read_to_string(out.join("replay.html")).unwrap();
    let lower = html.to_ascii_lowercase();
    // exactly the page's own three script elements close
    assert_eq!(lower.matches("</script").count(), 3, "a label closed a script element");
    assert_eq!(lower.matches("<script").count(), 3);
    assert!(!lower.contains("<img") && !lower.contains("<svg") && !lower.contains("<b>"));
    assert!(
        !html.contains("<!--<") && html.matches("<!--").count() == 1,
        "only the licence comment"
    );
    assert!(
        html.contains("<title>s1 &lt;b&gt;bold&lt;/b&gt; &amp; &quot;quoted&quot; &#39;x&#39; — pkm replay</title>")
    );
    // the strings survive intact as data
    let e = read_embedded(&html).unwrap();
    assert_eq!(e.header.runs[0].label, evil);
    assert_eq!(e.header.title, sc.name);
    assert_eq!(e.header.description, sc.description);
    // the viewer itself cannot end its element either
    assert!(!VIEWER_JS.to_ascii_lowercase().contains("</script") && !VIEWER_JS.contains("<!--"));
}

#[test]
fn replay_none_writes_no_page_and_no_link() {
    let mut sc = short_s1(0.05, &["PD"]);
    sc.outputs.replay = ReplayFormat::None;
    sc.outputs.csv = false;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    run_scenario(&sc, None, None, &out, true).unwrap();
    assert!(!out.join("replay.html").exists());
    assert!(!std::fs::read_to_string(out.join("report.md"))
        .unwrap()
        .contains("replay"));
    // the setting round-trips through the scenario file, and a wrong value names the key
    let text = sc.to_toml();
    assert!(text.contains("replay = \"none\""));
    assert_eq!(
        scenario::load_str(&text, "x.toml").unwrap().outputs.replay,
        ReplayFormat::None
    );
    let bad = text.replace("replay = \"none\"", "replay = \"svg\"");
    let err = scenario::load_str(&bad, "x.toml").unwrap_err().to_string();
    assert!(
        err.contains("x.toml") && err.contains("svg") && err.contains("html"),
        "{err}"
    );
    assert_eq!("html".parse::<ReplayFormat>(), Ok(ReplayFormat::Html));
    assert!("svg"
        .parse::<ReplayFormat>()
        .unwrap_err()
        .contains("allowed: html, none"));
}

fn track(robot: &Robot<4>, frames: usize, dt: f64, shift: f64) -> MotionTrack {
    let mut m = MotionTrack::new(robot, JointSource::True, frames);
    for k in 0..frames {
        let x = robot.home + Vector::<4>::new(0.01 * (k as f64 * 0.1).sin() + shift, 0.0, 0.0, 0.1);
        let q = robot.ik(&x).unwrap();
        m.push(k as f64 * dt, &x, None, &x, &q, &Vector::<4>::repeat(k as f64));
    }
    m
}

#[test]
fn library_replays_check_their_runs() {
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let meta = ReplayMeta {
        title: "lib",
        description: "",
        source: "test",
    };
    let a = track(&robot, 20, 0.01, 0.0);
    // a shorter run on the same grid is fine (a run that stopped early)
    let b = track(&robot, 12, 0.01, 0.0);
    let html = replay_html(
        &meta,
        &robot.description,
        &[ReplayRun::new("a", "pd", &a), ReplayRun::new("b", "pd", &b)],
    )
    .unwrap();
    let e = read_embedded(&html).unwrap();
    assert_eq!(e.header.frames, 20);
    assert_eq!(e.header.runs[1].frames, 12);
    assert!(!e.header.runs[0].has_true_pose);
    assert!(e.block("x_true", Some(0)).unwrap().iter().all(|v| v.is_nan()));
    assert_eq!(e.header.runs[0].joints, JointSource::True);
    assert_eq!(e.block("torque", Some(0)).unwrap()[4 * 19], 19.0);
    // another time grid, another reference, another robot, no run: typed errors
    let c = track(&robot, 20, 0.02, 0.0);
    let err = replay_html(
        &meta,
        &robot.description,
        &[ReplayRun::new("a", "pd", &a), ReplayRun::new("c", "pd", &c)],
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            ReplayError::Grid {
                what: "t",
                frame: 1,
                ..
            }
        ),
        "{err}"
    );
    let d = track(&robot, 20, 0.01, 0.001);
    let err = replay_html(
        &meta,
        &robot.description,
        &[ReplayRun::new("a", "pd", &a), ReplayRun::new("d", "pd", &d)],
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            ReplayError::Grid {
                what: "X_d",
                frame: 0,
                ..
            }
        ),
        "{err}"
    );
    let other = robot_toml_variant();
    let err = replay_html(&meta, &other, &[ReplayRun::new("a", "pd", &a)]).unwrap_err();
    assert!(matches!(err, ReplayError::OtherRobot { .. }), "{err}");
    assert_eq!(
        replay_html(&meta, &robot.description, &[]).unwrap_err(),
        ReplayError::NoRuns
    );
    let mut broken = robot.description.clone();
    broken.forearm = -1.0;
    assert!(matches!(
        replay_html(&meta, &broken, &[ReplayRun::new("a", "pd", &a)]).unwrap_err(),
        ReplayError::Robot(_)
    ));
}

#[test]
fn recording_the_motion_allocates_nothing_within_its_capacity() {
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let mut m = MotionTrack::new(&robot, JointSource::Measured, 1000);
    let x = robot.home;
    let q = robot.ik(&x).unwrap();
    let n = pkm_testkit::allocations(|| {
        for k in 0..1000 {
            m.push(k as f64 * 0.01, &x, Some(&x), &x, &q, &q);
        }
    });
    assert_eq!(n, 0, "{n} allocations for 1000 frames");
    assert_eq!(m.len(), 1000);
    // the counter counts: one more frame than the capacity allocates
    assert!(pkm_testkit::allocations(|| m.push(10.0, &x, Some(&x), &x, &q, &q)) > 0);
}
