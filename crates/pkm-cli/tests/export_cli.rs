//! `pkm export fmu`: the archive's layout and description, and bad input refused with exit 2
//! and no file left behind. (The FMUs themselves are tested in pkm-fmu and, loaded by FMPy,
//! in pkm-py's tests.)

use std::io::Read;
use std::process::Command;

fn pkm(args: &[&str], dir: &std::path::Path) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn an_fmu_holds_its_description_binary_and_scenario() {
    let d = tempfile::tempdir().unwrap();
    let lib = d.path().join("libpkm_fmu.so");
    std::fs::write(&lib, b"\x7fELF stand-in: the archive layout does not depend on it").unwrap();
    let (code, out, err) = pkm(
        &[
            "export",
            "fmu",
            "--scenario",
            "paper-s2",
            "--controller",
            "TSM",
            "--duration",
            "0.5",
            "-o",
            "tsm.fmu",
            "--library",
            lib.to_str().unwrap(),
        ],
        d.path(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("wrote tsm.fmu") && out.contains("model identifier pkm_controller"),
        "{out}"
    );
    let f = std::fs::File::open(d.path().join("tsm.fmu")).unwrap();
    let mut z = zip::ZipArchive::new(f).unwrap();
    let mut names: Vec<String> = z.file_names().map(String::from).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "binaries/x86_64-linux/pkm_controller.so",
            "modelDescription.xml",
            "resources/fmu.toml",
            "resources/scenario.toml"
        ]
    );
    let mut xml = String::new();
    z.by_name("modelDescription.xml")
        .unwrap()
        .read_to_string(&mut xml)
        .unwrap();
    assert!(
        xml.contains(r#"fmiVersion="3.0""#) && xml.contains(r#"stopTime="0.5""#),
        "{xml}"
    );
    assert!(
        xml.contains(r#"name="k2""#) && !xml.contains("theta_hat_"),
        "TSM has gains, no estimates"
    );
    let mut sc = String::new();
    z.by_name("resources/scenario.toml")
        .unwrap()
        .read_to_string(&mut sc)
        .unwrap();
    assert!(sc.contains("mass = 0.5"), "paper-s2's payload is in the FMU's scenario");
    let mut bin = Vec::new();
    z.by_name("binaries/x86_64-linux/pkm_controller.so")
        .unwrap()
        .read_to_end(&mut bin)
        .unwrap();
    assert_eq!(bin, std::fs::read(&lib).unwrap());
    // the default name, for the plant
    let (code, out, err) = pkm(
        &[
            "export",
            "fmu",
            "--scenario",
            "paper-s1",
            "--plant",
            "--duration",
            "0.1",
            "--library",
            lib.to_str().unwrap(),
        ],
        d.path(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(d.path().join("paper-s1-plant.fmu").exists(), "{out}");
}

#[test]
fn bad_input_is_exit_2_and_leaves_no_file() {
    let d = tempfile::tempdir().unwrap();
    let lib = d.path().join("lib.so");
    std::fs::write(&lib, b"x").unwrap();
    let l = lib.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (
            &["--scenario", "paper-s1", "--controller", "nope", "--library", l],
            "no controller `nope`",
        ),
        (&["--scenario", "nonesuch", "--plant", "--library", l], "nonesuch"),
        (
            &["--scenario", "paper-s1", "--plant", "--duration", "-1", "--library", l],
            "--duration -1",
        ),
        (
            &["--scenario", "paper-s1", "--plant", "--library", "/nonexistent/lib.so"],
            "does not exist",
        ),
        (
            &["--scenario", "paper-s1", "--plant", "-o", "x.zip", "--library", l],
            "ends in .fmu",
        ),
    ];
    for (args, words) in cases {
        let mut a = vec!["export", "fmu"];
        a.extend_from_slice(args);
        let (code, _, err) = pkm(&a, d.path());
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(words) && err.lines().count() == 1, "{args:?}: {err}");
    }
    let left: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 1, "only the stand-in library: {left:?}");
    // neither --controller nor --plant
    let (code, _, _) = pkm(&["export", "fmu", "--scenario", "paper-s1"], d.path());
    assert_eq!(code, 2);
}
