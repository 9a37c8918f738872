//! The C ABI from C99 and C++17: `tests/c/step_compare.c` and `tests/c/step_compare.cpp` are
//! compiled with `-Wall -Wextra -Werror -pedantic` against `include/pkm.h` and linked with the
//! static library (C and C++) and the shared one (C); each steps the paper's adaptive TSM along
//! a moving reference with measured states around it, and its torques and final estimates must
//! equal the Rust controller's to the last bit. The programs also check the error paths, and
//! their messages must be the Rust errors' words.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use pkm_control::{Controller, JointState, Reference};
use pkm_model::{Robot, RobotDescription, Vector, NPARAM};
use pkm_traj::trajectory::{Trajectory, T2};

const CONFIG: &str = "controller = \"adaptive-tsm\"\nk1 = 1000.0\nxi = { m_p = 1.5, I_a = 0.015 }";
const TS: f64 = 1e-4;
const STEPS: usize = 3000;

/// The directory holding `libpkm_ffi.a` and `libpkm_ffi.so` of this build: this test's
/// `deps/`, where `cargo test` writes them (the profile directory above it holds those of the
/// last `cargo build`, possibly older).
fn lib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps dir");
    for dir in [deps, deps.parent().expect("profile dir")] {
        if dir.join("libpkm_ffi.a").exists() && dir.join("libpkm_ffi.so").exists() {
            return dir.to_path_buf();
        }
    }
    panic!("libpkm_ffi.a / libpkm_ffi.so not found next to {}", deps.display());
}

fn include_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../include")
}

fn source(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/c").join(name)
}

/// The libraries a Rust static library needs on Linux (`rustc --print native-static-libs`).
const NATIVE_LIBS: [&str; 6] = ["-lgcc_s", "-lutil", "-lrt", "-lpthread", "-lm", "-ldl"];

fn compile(compiler: &str, std: &str, src: &str, link: &str) -> PathBuf {
    compile_path(compiler, std, &source(src), link)
}

fn compile_path(compiler: &str, std: &str, src: &Path, link: &str) -> PathBuf {
    let name = src.file_name().unwrap().to_string_lossy().replace('.', "_");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{link}-{compiler}"));
    let lib = lib_dir();
    let mut cmd = Command::new(compiler);
    cmd.args([std, "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1"])
        .arg("-I")
        .arg(include_dir())
        .arg(src)
        .arg("-o")
        .arg(&out);
    if link == "static" {
        cmd.arg(lib.join("libpkm_ffi.a")).args(NATIVE_LIBS);
    } else {
        cmd.arg(format!("-L{}", lib.display()))
            .arg("-lpkm_ffi")
            .arg(format!("-Wl,-rpath,{}", lib.display()))
            .arg("-lm");
    }
    let res = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run the C/C++ compiler `{compiler}` ({e}): install gcc and g++"));
    assert!(
        res.status.success(),
        "{compiler} {} failed:\n{}",
        src.display(),
        String::from_utf8_lossy(&res.stderr)
    );
    out
}

fn veloce() -> Robot<4> {
    Robot::<4>::new(RobotDescription::veloce()).unwrap()
}

fn hex(v: f64) -> String {
    format!("{:016x}", v.to_bits())
}

/// The steps: the paper's T2 reference from t = 2.5 s (moving), the measurement offset from
/// it by a few milliradians, `Y_d` precomputed on even steps and left to the law on odd ones.
fn samples(robot: &Robot<4>) -> Vec<(f64, JointState<4>, Reference<4>)> {
    let t2 = T2 {
        a: 0.1,
        b: 0.1,
        c: 0.025,
        z0: -0.55,
        alpha_amp: std::f64::consts::FRAC_PI_4,
        omega: 2.0 * std::f64::consts::PI,
        ramp: 2.0,
    };
    (0..STEPS)
        .map(|k| {
            let t = 2.5 + k as f64 * TS;
            let (x, xd, xdd) = Trajectory::<4>::sample(&t2, t);
            let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).unwrap();
            let off = Vector::<4>::from_fn(|j, _| 2e-3 * (0.01 * k as f64 + 1.3 * j as f64).sin());
            let yd = (k % 2 == 0).then(|| robot.regressor(&kin, &qd, &qdd));
            let measured = JointState {
                q: kin.q + off,
                qd: qd + off * 20.0,
            };
            (
                t,
                measured,
                Reference {
                    q: kin.q,
                    qd,
                    qdd,
                    x,
                    yd,
                },
            )
        })
        .collect()
}

fn stdin_text(samples: &[(f64, JointState<4>, Reference<4>)]) -> String {
    let mut s = format!("{}\n", samples.len());
    for (t, m, r) in samples {
        s.push_str(&hex(*t));
        for v in [&m.q, &m.qd, &r.q, &r.qd, &r.qdd, &r.x] {
            for x in v.iter() {
                s.push(' ');
                s.push_str(&hex(*x));
            }
        }
        match &r.yd {
            Some(y) => {
                s.push_str(" 1");
                for i in 0..4 {
                    for j in 0..NPARAM {
                        s.push(' ');
                        s.push_str(&hex(y[(i, j)]));
                    }
                }
            }
            None => s.push_str(" 0"),
        }
        s.push('\n');
    }
    s
}

/// What the Rust controller gives for the same steps: torque lines, then the estimates.
fn expected(robot: &Robot<4>, samples: &[(f64, JointState<4>, Reference<4>)]) -> (Vec<String>, String) {
    let config = pkm_ffi::parse_controller_config(CONFIG).unwrap();
    let mut law: Box<dyn Controller<4>> = pkm_control::build(&config, robot, TS).unwrap();
    let mut lines = Vec::new();
    for (t, m, r) in samples {
        let mut tau = Vector::<4>::zeros();
        law.step(*t, m, r, &mut tau).unwrap();
        lines.push(format!(
            "tau {}",
            tau.iter().map(|v| hex(*v)).collect::<Vec<_>>().join(" ")
        ));
    }
    let theta = law.estimates().unwrap();
    let est = format!("theta {}", theta.iter().map(|v| hex(*v)).collect::<Vec<_>>().join(" "));
    (lines, est)
}

fn run(program: &Path, input: &str) -> String {
    let mut child = Command::new(program)
        // cargo's own LD_LIBRARY_PATH would come before the program's rpath (and may hold an
        // older libpkm_ffi.so from a `cargo build`): point it at this build's libraries
        .env("LD_LIBRARY_PATH", lib_dir())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run the compiled program");
    // feed stdin from a second thread: the program writes its answers while it reads
    let mut stdin = child.stdin.take().unwrap();
    let input = input.to_string();
    let feeder = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    let fed = feeder.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{} failed:\n{}\n{stdout}",
        program.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    fed.expect("write the program's input");
    stdout
}

fn check_bitwise(stdout: &str, want: &(Vec<String>, String), program: &str) {
    let taus: Vec<&str> = stdout.lines().filter(|l| l.starts_with("tau")).collect();
    assert_eq!(taus.len(), STEPS, "{program}: one torque line per step");
    for (k, (got, exp)) in taus.iter().zip(&want.0).enumerate() {
        assert_eq!(*got, exp, "{program}: step {k} differs from the Rust controller");
    }
    let theta = stdout.lines().find(|l| l.starts_with("theta")).unwrap();
    assert_eq!(theta, want.1, "{program}: final estimates");
    assert!(stdout.contains("law adaptive-tsm"));
    assert!(stdout.contains("adaptive 1"));
    assert!(stdout.trim_end().ends_with("done"));
}

/// The message a C program printed for `what` (after the status name).
fn message<'a>(stdout: &'a str, what: &str) -> &'a str {
    let prefix = format!("error {what}: ");
    let line = stdout
        .lines()
        .find(|l| l.starts_with(&prefix))
        .unwrap_or_else(|| panic!("no line for `{what}` in:\n{stdout}"));
    line.split_once(": ").unwrap().1.split_once(": ").unwrap().1
}

#[test]
fn c99_program_with_the_static_library_matches_rust_to_the_last_bit() {
    let robot = veloce();
    let s = samples(&robot);
    let want = expected(&robot, &s);
    let exe = compile("cc", "-std=c99", "step_compare.c", "static");
    let out = run(&exe, &stdin_text(&s));
    check_bitwise(&out, &want, "C99, static");

    // the error messages are the Rust errors, in the same words
    let unknown = pkm_model::ModelError::Invalid {
        field: "robot".into(),
        value: "nonesuch".into(),
        allowed: RobotDescription::BUILTIN_NAMES.into(),
    };
    assert_eq!(message(&out, "unknown robot"), unknown.to_string());
    let gain = pkm_ffi::parse_controller_config("controller = \"adaptive-tsm\"\nk1 = -1.0").unwrap();
    let gain_err = pkm_control::build(&gain, &robot, TS).err().unwrap().to_string();
    assert_eq!(message(&out, "negative gain"), gain_err);
    let law_err = pkm_ffi::parse_controller_config("controller = \"nonesuch\"").unwrap_err();
    assert_eq!(message(&out, "unknown law"), law_err);
    assert!(law_err.contains("nonesuch"), "{law_err}");
    let ik_err = robot
        .ik(&Vector::<4>::new(1.0, 0.0, -0.55, 0.0))
        .unwrap_err()
        .to_string();
    assert_eq!(message(&out, "unreachable pose"), ik_err);
    assert_eq!(message(&out, "step with NaN q"), "non-finite input: measured q");
    assert!(message(&out, "step with n = 3").contains("the robot has 4 joints"));
    assert!(message(&out, "step with null q").contains("`q` is a null pointer"));
    for what in [
        "null robot name",
        "bad robot toml",
        "zero sample time",
        "null robot",
        "ik with n = 3",
        "step with null controller",
        "step with NaN t",
        "estimates, len 3",
    ] {
        assert!(!message(&out, what).is_empty(), "{what}");
    }
}

#[test]
fn c99_program_with_the_shared_library_matches_rust_to_the_last_bit() {
    let robot = veloce();
    let s = samples(&robot);
    let want = expected(&robot, &s);
    let exe = compile("cc", "-std=c99", "step_compare.c", "shared");
    check_bitwise(&run(&exe, &stdin_text(&s)), &want, "C99, shared");
}

#[test]
fn cpp17_program_matches_rust_to_the_last_bit() {
    let robot = veloce();
    let s = samples(&robot);
    let want = expected(&robot, &s);
    let exe = compile("c++", "-std=c++17", "step_compare.cpp", "static");
    let out = run(&exe, &stdin_text(&s));
    check_bitwise(&out, &want, "C++17, static");
    assert!(out.contains("error NaN reference: PKM_STATUS_NON_FINITE: non-finite input: reference"));
}

/// The example controller process (`examples/c/pkm_controller.c`, run against `pkm plant
/// serve` by `examples/c/run-against-plant.sh`) compiles without a warning against the header
/// and links; running it needs the machine's real time, so it is not run here.
#[test]
fn the_example_controller_process_compiles_without_warnings() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/c/pkm_controller.c");
    let exe = compile_path("cc", "-std=c99", &src, "static");
    let out = Command::new(&exe).args(["127.0.0.1", "1", "-1"]).output().unwrap();
    // a negative duration is refused with the usage line, exit code 2, before any network use
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("usage:"));
}

/// `libpkm_ffi.so` has a SONAME (`build.rs`), read from its ELF dynamic section by `readelf`
/// (binutils, beside the C compiler these tests need anyway).
#[test]
fn the_shared_library_has_a_soname() {
    let so = lib_dir().join("libpkm_ffi.so");
    let out = Command::new("readelf")
        .arg("-d")
        .arg(&so)
        .output()
        .unwrap_or_else(|e| panic!("cannot run readelf ({e}): install binutils"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let soname = text
        .lines()
        .find(|l| l.contains("(SONAME)"))
        .unwrap_or_else(|| panic!("no SONAME in {}:\n{text}", so.display()));
    assert!(soname.contains("[libpkm_ffi.so]"), "{soname}");
}
