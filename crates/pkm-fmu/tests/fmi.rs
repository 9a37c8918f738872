//! The FMUs through their C functions, as an importer calls them: a controller and a plant
//! co-simulated reproduce `pkm simulate` bit for bit; a gain set as a parameter is the same
//! edit of the scenario; bad use is an error status with a logged message.

// The FMI functions are a C ABI: calling them is `unsafe`, as an importer does.
#![allow(unsafe_code)]

use std::ffi::{c_char, c_void, CStr, CString};
use std::path::Path;
use std::sync::Mutex;

use pkm_fmu::fmi::*;
use pkm_fmu::spec::{Causality, FmuKind, FmuSpec, FMU_TOML, SCENARIO_TOML};
use pkm_sim::run::{Prepared, RunControl};
use pkm_sim::scenario::{load, Scenario};

static LOGS: Mutex<Vec<String>> = Mutex::new(Vec::new());

unsafe extern "C" fn logger(_env: *mut c_void, status: i32, category: *const c_char, message: *const c_char) {
    let c = unsafe { CStr::from_ptr(category) }.to_string_lossy().into_owned();
    let m = unsafe { CStr::from_ptr(message) }.to_string_lossy().into_owned();
    LOGS.lock().unwrap().push(format!("[{status} {c}] {m}"));
}

fn last_log() -> String {
    LOGS.lock().unwrap().last().cloned().unwrap_or_default()
}

fn scenario(duration: f64) -> Scenario {
    let (mut sc, _) = load("paper-s1").unwrap();
    sc.duration = duration;
    sc
}

struct Fmu {
    inst: *mut c_void,
    spec: FmuSpec,
    _dir: tempfile::TempDir,
}

fn write_resources(spec: &FmuSpec, dir: &Path) {
    std::fs::write(dir.join(FMU_TOML), spec.kind_toml()).unwrap();
    std::fs::write(dir.join(SCENARIO_TOML), &spec.scenario_toml).unwrap();
}

fn instantiate(spec: FmuSpec) -> Fmu {
    let dir = tempfile::tempdir().unwrap();
    write_resources(&spec, dir.path());
    let res = CString::new(format!("{}/", dir.path().display())).unwrap();
    let token = CString::new(spec.token()).unwrap();
    let inst = unsafe {
        fmi3InstantiateCoSimulation(
            c"test".as_ptr(),
            token.as_ptr(),
            res.as_ptr(),
            false,
            false,
            false,
            false,
            std::ptr::null(),
            0,
            std::ptr::null_mut(),
            Some(logger),
            std::ptr::null(),
        )
    };
    assert!(!inst.is_null(), "instantiation failed: {}", last_log());
    Fmu { inst, spec, _dir: dir }
}

fn vr(spec: &FmuSpec, name: &str) -> u32 {
    let inst = pkm_fmu::model::Instance::new(spec.clone()).unwrap();
    inst.variables()
        .iter()
        .find(|v| v.name == name)
        .unwrap_or_else(|| panic!("no variable {name}"))
        .vr
}

fn get(f: &Fmu, vrs: &[u32]) -> Vec<f64> {
    let mut out = vec![0.0; vrs.len()];
    let st = unsafe { fmi3GetFloat64(f.inst, vrs.as_ptr(), vrs.len(), out.as_mut_ptr(), out.len()) };
    assert_eq!(st, FMI3_OK, "{}", last_log());
    out
}

fn set(f: &Fmu, vrs: &[u32], vals: &[f64]) -> i32 {
    unsafe { fmi3SetFloat64(f.inst, vrs.as_ptr(), vrs.len(), vals.as_ptr(), vals.len()) }
}

fn init(f: &Fmu) {
    assert_eq!(
        unsafe { fmi3EnterInitializationMode(f.inst, false, 0.0, 0.0, false, 0.0) },
        FMI3_OK,
        "{}",
        last_log()
    );
    assert_eq!(unsafe { fmi3ExitInitializationMode(f.inst) }, FMI3_OK, "{}", last_log());
}

fn step(f: &Fmu, t: f64, h: f64) -> i32 {
    let (mut a, mut b, mut c, mut last) = (true, true, true, 0.0);
    unsafe { fmi3DoStep(f.inst, t, h, true, &mut a, &mut b, &mut c, &mut last) }
}

/// The co-simulation loop of docs/fmi.md: per step, controller then plant. Returns the
/// applied torques and the estimates at every step.
fn cosimulate(ctrl: &Fmu, plant: &Fmu, steps: usize) -> (Vec<[f64; 4]>, Vec<[f64; 4]>) {
    let ts = ctrl.spec.ts();
    let q_meas: Vec<u32> = (1..=4).map(|i| vr(&plant.spec, &format!("q_meas_{i}"))).collect();
    let applied: Vec<u32> = (1..=4).map(|i| vr(&plant.spec, &format!("tau_applied_{i}"))).collect();
    let ctrl_in: Vec<u32> = (1..=4).map(|i| vr(&ctrl.spec, &format!("q_meas_{i}"))).collect();
    let tau: Vec<u32> = (1..=4).map(|i| vr(&ctrl.spec, &format!("tau_{i}"))).collect();
    let plant_in: Vec<u32> = (1..=4).map(|i| vr(&plant.spec, &format!("tau_{i}"))).collect();
    let est: Vec<u32> = ["m_p", "I_p", "I_a", "m_a_r_Ga"]
        .iter()
        .map(|n| vr(&ctrl.spec, &format!("theta_hat_{n}")))
        .collect();
    let (mut taus, mut ests) = (Vec::new(), Vec::new());
    for k in 0..steps {
        let t = k as f64 * ts;
        let q = get(plant, &q_meas);
        assert_eq!(set(ctrl, &ctrl_in, &q), FMI3_OK);
        assert_eq!(step(ctrl, t, ts), FMI3_OK, "{}", last_log());
        let u = get(ctrl, &tau);
        assert_eq!(set(plant, &plant_in, &u), FMI3_OK);
        assert_eq!(step(plant, t, ts), FMI3_OK, "{}", last_log());
        let a = get(plant, &applied);
        taus.push([a[0], a[1], a[2], a[3]]);
        let e = get(ctrl, &est);
        ests.push([e[0], e[1], e[2], e[3]]);
    }
    (taus, ests)
}

fn simulate(sc: &Scenario, label: &str) -> pkm_sim::run::SeriesData {
    let robot = pkm_sim::run::load_robot(sc, None).unwrap();
    let pkm_model::AnyRobot::Four(r) = robot else {
        panic!("veloce has 4 joints")
    };
    let p = Prepared::new(*r, sc, None).unwrap();
    let cfg = sc.controllers[label].clone();
    let res = p
        .run_with(
            label,
            &cfg,
            &RunControl {
                keep_series: true,
                ..RunControl::default()
            },
        )
        .unwrap();
    assert!(res.status.is_completed());
    res.series_data.unwrap()
}

fn free(f: Fmu) {
    unsafe { fmi3FreeInstance(f.inst) };
}

#[test]
fn controller_and_plant_fmus_reproduce_pkm_simulate_bit_for_bit() {
    let sc = scenario(0.15);
    let label = "Adaptive TSM";
    let ctrl = instantiate(FmuSpec::new(FmuKind::Controller { label: label.into() }, &sc, None).unwrap());
    let plant = instantiate(FmuSpec::new(FmuKind::Plant, &sc, None).unwrap());
    init(&ctrl);
    init(&plant);
    let steps = (sc.duration * sc.control_rate).round() as usize;
    let (taus, ests) = cosimulate(&ctrl, &plant, steps);
    let series = simulate(&sc, label);
    let every = sc.record_every();
    assert_eq!(series.len(), steps / every);
    for (row, k) in (0..steps).step_by(every).enumerate() {
        assert_eq!(&series.tau[row * 4..row * 4 + 4], &taus[k][..], "torques at step {k}");
        let th = series.theta.as_ref().unwrap();
        assert_eq!(&th[row * 4..row * 4 + 4], &ests[k][..], "estimates at step {k}");
    }
    assert!(ests[steps - 1][0] != 0.0, "the estimate of m_p moved");
    // past the reference's end: an error naming it
    let t_end = steps as f64 / sc.control_rate;
    assert_eq!(step(&ctrl, t_end, 1e-4), FMI3_ERROR);
    assert!(last_log().contains("reference ends at"), "{}", last_log());
    free(ctrl);
    free(plant);
}

#[test]
fn a_gain_set_as_a_parameter_is_the_same_edit_of_the_scenario() {
    let mut sc = scenario(0.05);
    let label = "Adaptive TSM";
    let ctrl = instantiate(FmuSpec::new(FmuKind::Controller { label: label.into() }, &sc, None).unwrap());
    let plant = instantiate(FmuSpec::new(FmuKind::Plant, &sc, None).unwrap());
    let k1 = vr(&ctrl.spec, "k1");
    let mass = vr(&plant.spec, "payload_mass");
    assert_eq!(set(&ctrl, &[k1], &[600.0]), FMI3_OK);
    assert_eq!(set(&plant, &[mass], &[0.25]), FMI3_OK);
    init(&ctrl);
    init(&plant);
    // parameters are fixed after initialization
    assert_eq!(set(&ctrl, &[k1], &[700.0]), FMI3_ERROR);
    assert!(last_log().contains("fixed parameter"), "{}", last_log());
    unsafe { fmi3Reset(ctrl.inst) };
    assert_eq!(set(&ctrl, &[k1], &[600.0]), FMI3_OK);
    init(&ctrl);
    let steps = (sc.duration * sc.control_rate).round() as usize;
    let (taus, _) = cosimulate(&ctrl, &plant, steps);
    let toml = sc.to_toml();
    let edited = toml.replacen("k1 = 1000.0\nk2 = 35.0\nk3", "k1 = 600.0\nk2 = 35.0\nk3", 1);
    assert_ne!(toml, edited, "the adaptive TSM's k1 is in the scenario's TOML");
    sc = pkm_sim::scenario::load_str(&edited, "edited").unwrap();
    sc.plant.payload.mass = 0.25;
    let series = simulate(&sc, label);
    let every = sc.record_every();
    for (row, k) in (0..steps).step_by(every).enumerate() {
        assert_eq!(&series.tau[row * 4..row * 4 + 4], &taus[k][..], "torques at step {k}");
    }
    // and differs from the unedited run
    let plain = simulate(&scenario(0.05), label);
    assert_ne!(plain.tau, series.tau);
    free(ctrl);
    free(plant);
}

#[test]
fn bad_use_is_an_error_status_with_a_logged_message_never_a_crash() {
    let sc = scenario(0.01);
    let spec = FmuSpec::new(FmuKind::Controller { label: "TSM".into() }, &sc, None).unwrap();
    let ctrl = instantiate(spec.clone());
    let q1 = vr(&spec, "q_meas_1");
    // a value reference the FMU does not have
    let mut out = [0.0];
    assert_eq!(
        unsafe { fmi3GetFloat64(ctrl.inst, [9999u32].as_ptr(), 1, out.as_mut_ptr(), 1) },
        FMI3_ERROR
    );
    assert!(last_log().contains("value reference 9999"), "{}", last_log());
    // null arrays
    assert_eq!(
        unsafe { fmi3GetFloat64(ctrl.inst, std::ptr::null(), 1, out.as_mut_ptr(), 1) },
        FMI3_ERROR
    );
    assert!(last_log().contains("null"), "{}", last_log());
    // a step before initialization
    assert_eq!(step(&ctrl, 0.0, 1e-4), FMI3_ERROR);
    assert!(last_log().contains("fmi3DoStep in state"), "{}", last_log());
    unsafe { fmi3Reset(ctrl.inst) };
    // NaN input
    assert_eq!(set(&ctrl, &[q1], &[f64::NAN]), FMI3_ERROR);
    assert!(last_log().contains("q_meas_1 = NaN"), "{}", last_log());
    unsafe { fmi3Reset(ctrl.inst) };
    // an output cannot be set
    let tau1 = vr(&spec, "tau_1");
    assert_eq!(set(&ctrl, &[tau1], &[1.0]), FMI3_ERROR);
    unsafe { fmi3Reset(ctrl.inst) };
    init(&ctrl);
    // a step size other than the control period, a skipped step
    assert_eq!(step(&ctrl, 0.0, 1e-3), FMI3_ERROR);
    assert!(last_log().contains("communicationStepSize = 0.001"), "{}", last_log());
    unsafe { fmi3Reset(ctrl.inst) };
    init(&ctrl);
    assert_eq!(step(&ctrl, 0.0, 1e-4), FMI3_OK);
    assert_eq!(step(&ctrl, 5e-4, 1e-4), FMI3_ERROR);
    assert!(last_log().contains("cannot be skipped"), "{}", last_log());
    // after an error the instance refuses steps until reset
    assert_eq!(step(&ctrl, 1e-4, 1e-4), FMI3_ERROR);
    unsafe { fmi3Reset(ctrl.inst) };
    init(&ctrl);
    assert_eq!(step(&ctrl, 0.0, 1e-4), FMI3_OK);
    // other types, unsupported functions
    let mut i = [0i32];
    assert_eq!(
        unsafe { fmi3GetInt32(ctrl.inst, [1u32].as_ptr(), 1, i.as_mut_ptr(), 1) },
        FMI3_ERROR
    );
    assert!(last_log().contains("no Int32 variables"), "{}", last_log());
    assert_eq!(
        unsafe { fmi3GetInt32(ctrl.inst, std::ptr::null(), 0, i.as_mut_ptr(), 0) },
        FMI3_OK
    );
    let mut state = std::ptr::null_mut();
    assert_eq!(unsafe { fmi3GetFMUState(ctrl.inst, &mut state) }, FMI3_ERROR);
    assert!(last_log().contains("not supported"), "{}", last_log());
    // a second instance of the same FMU is independent
    let other = instantiate(spec.clone());
    init(&other);
    assert_eq!(step(&other, 0.0, 1e-4), FMI3_OK);
    // freeing twice, and calls on a freed or bogus pointer
    let p = ctrl.inst;
    free(ctrl);
    unsafe { fmi3FreeInstance(p) };
    assert_eq!(
        step(
            &Fmu {
                inst: p,
                spec: spec.clone(),
                _dir: tempfile::tempdir().unwrap()
            },
            0.0,
            1e-4
        ),
        FMI3_ERROR
    );
    let mut bogus = 0u64;
    assert_eq!(
        unsafe { fmi3Terminate(&mut bogus as *mut u64 as *mut c_void) },
        FMI3_ERROR
    );
    assert_eq!(unsafe { fmi3Terminate(std::ptr::null_mut()) }, FMI3_ERROR);
    assert_eq!(step(&other, 1e-4, 1e-4), FMI3_OK, "the other instance is untouched");
    free(other);
}

#[test]
fn instantiation_refuses_wrong_tokens_missing_resources_and_other_interfaces() {
    let sc = scenario(0.01);
    let spec = FmuSpec::new(FmuKind::Plant, &sc, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_resources(&spec, dir.path());
    let res = CString::new(format!("{}/", dir.path().display())).unwrap();
    let call = |token: &CStr, res: *const c_char, event_mode: bool| unsafe {
        fmi3InstantiateCoSimulation(
            c"t".as_ptr(),
            token.as_ptr(),
            res,
            false,
            false,
            event_mode,
            false,
            std::ptr::null(),
            0,
            std::ptr::null_mut(),
            Some(logger),
            std::ptr::null(),
        )
    };
    assert!(call(c"{wrong}", res.as_ptr(), false).is_null());
    assert!(last_log().contains("does not match"), "{}", last_log());
    let token = CString::new(spec.token()).unwrap();
    assert!(call(&token, std::ptr::null(), false).is_null());
    assert!(last_log().contains("resourcePath is null"), "{}", last_log());
    assert!(call(&token, c"/nonexistent/".as_ptr(), false).is_null());
    assert!(last_log().contains("cannot read"), "{}", last_log());
    assert!(call(&token, res.as_ptr(), true).is_null());
    assert!(last_log().contains("no event mode"), "{}", last_log());
    let me = unsafe {
        fmi3InstantiateModelExchange(
            c"t".as_ptr(),
            token.as_ptr(),
            res.as_ptr(),
            false,
            false,
            std::ptr::null_mut(),
            Some(logger),
        )
    };
    assert!(me.is_null());
    let ok = call(&token, res.as_ptr(), false);
    assert!(!ok.is_null());
    unsafe { fmi3FreeInstance(ok) };
}

#[test]
fn the_model_description_lists_every_variable_once_with_its_reference() {
    for kind in [
        FmuKind::Controller {
            label: "Adaptive TSM".into(),
        },
        FmuKind::Plant,
    ] {
        let spec = FmuSpec::new(kind, &scenario(0.01), None).unwrap();
        let xml = pkm_fmu::package::describe(&spec).unwrap();
        let inst = pkm_fmu::model::Instance::new(spec.clone()).unwrap();
        let vars = inst.variables();
        let mut vrs: Vec<u32> = vars.iter().map(|v| v.vr).collect();
        vrs.sort();
        vrs.dedup();
        assert_eq!(vrs.len(), vars.len(), "value references are unique");
        assert_eq!(xml.matches("<Float64 ").count(), vars.len());
        for v in vars {
            assert!(
                xml.contains(&format!("name=\"{}\" valueReference=\"{}\"", v.name, v.vr)),
                "{}",
                v.name
            );
        }
        let outputs = vars.iter().filter(|v| v.causality == Causality::Output).count();
        assert_eq!(xml.matches("<Output ").count(), outputs);
        assert!(xml.contains(&format!("instantiationToken=\"{}\"", spec.token())));
        assert!(xml.contains("fixedInternalStepSize=\"0.0001\""));
    }
}
