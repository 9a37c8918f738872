//! The FMI 3.0 C functions. Co-simulation without event mode, Float64 variables only; every
//! other function of the standard is exported too and answers `fmi3Error` with a message
//! saying that this FMU does not support it.
//!
//! **Bad use is a status, not a crash.** Every call first checks its instance pointer against
//! the instances this library created and has not freed (a wrong, freed or null pointer gives
//! `fmi3Error`, and freeing twice does nothing), then its arguments (null arrays, counts that
//! do not match, unknown value references, NaN or infinite values, a step size other than the
//! control period, calls out of order). A failing call logs why through the importer's
//! `logMessage` (category `logStatusError`) and, except for a failed read, leaves the instance
//! in a failed state from which `fmi3Reset` or `fmi3FreeInstance` recover, as the standard
//! asks. A panic inside pkm is caught at the boundary and reported the same way.
//!
//! An instance may be used from one thread at a time (as FMI requires); different instances
//! may run in different threads at once.
// A C ABI: raw pointers cross the boundary. Each one is checked (null, length, a live
// instance) before it is read or written.
#![allow(unsafe_code)]
#![allow(non_snake_case)]
#![allow(clippy::missing_safety_doc)]

use std::ffi::{c_char, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::model::{Instance, State};
use crate::spec::{FmuSpec, FMU_TOML, SCENARIO_TOML};
use crate::FmuError;

/// `fmi3Status`.
pub type Fmi3Status = i32;
/// `fmi3OK`.
pub const FMI3_OK: Fmi3Status = 0;
/// `fmi3Warning`.
pub const FMI3_WARNING: Fmi3Status = 1;
/// `fmi3Discard`.
pub const FMI3_DISCARD: Fmi3Status = 2;
/// `fmi3Error`.
pub const FMI3_ERROR: Fmi3Status = 3;
/// `fmi3Fatal`.
pub const FMI3_FATAL: Fmi3Status = 4;

/// `fmi3LogMessageCallback`.
pub type LogMessage =
    Option<unsafe extern "C" fn(env: *mut c_void, status: Fmi3Status, category: *const c_char, message: *const c_char)>;

/// An instance as the C side holds it.
struct Wrapped {
    inst: Instance,
    env: *mut c_void,
    log: LogMessage,
    name: String,
    logging_on: bool,
}

impl Wrapped {
    fn log(&self, status: Fmi3Status, category: &str, msg: &str) {
        emit(self.log, self.env, status, category, &format!("{}: {msg}", self.name));
    }
}

fn emit(log: LogMessage, env: *mut c_void, status: Fmi3Status, category: &str, msg: &str) {
    if let Some(f) = log {
        let c = CString::new(category).unwrap_or_default();
        let m = CString::new(msg.replace('\0', " ")).unwrap_or_default();
        // SAFETY: the importer's callback, called with valid C strings that outlive the call.
        unsafe { f(env, status, c.as_ptr(), m.as_ptr()) };
    }
}

/// The live instances (their addresses).
static LIVE: Mutex<Vec<usize>> = Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<usize>> {
    LIVE.lock().unwrap_or_else(|p| p.into_inner())
}

/// Runs `f` on the instance behind `ptr` if it is live; errors are logged and, when `fails`,
/// put the instance in its failed state.
fn with(ptr: *mut c_void, fails: bool, f: impl FnOnce(&mut Wrapped) -> Result<(), FmuError>) -> Fmi3Status {
    if ptr.is_null() || !live().contains(&(ptr as usize)) {
        return FMI3_ERROR;
    }
    // SAFETY: `ptr` was created by `Box::into_raw` in an instantiate call and is not freed
    // (it is in LIVE); the importer uses an instance from one thread at a time.
    let w = unsafe { &mut *(ptr as *mut Wrapped) };
    match catch_unwind(AssertUnwindSafe(|| f(w))) {
        Ok(Ok(())) => FMI3_OK,
        Ok(Err(e)) => {
            w.log(FMI3_ERROR, "logStatusError", &e.to_string());
            if fails {
                w.inst.set_failed();
            }
            FMI3_ERROR
        }
        Err(_) => {
            w.log(
                FMI3_ERROR,
                "logStatusError",
                "internal error in pkm (a panic, caught): please report it",
            );
            w.inst.set_failed();
            FMI3_ERROR
        }
    }
}

/// A C array of `n` elements as a slice; `None` for null with `n > 0`.
unsafe fn slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if p.is_null() {
        None
    } else {
        // SAFETY: the caller passes an array of `n` elements, as the standard requires.
        Some(unsafe { std::slice::from_raw_parts(p, n) })
    }
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        Some(&mut [])
    } else if p.is_null() {
        None
    } else {
        // SAFETY: as `slice`, writable.
        Some(unsafe { std::slice::from_raw_parts_mut(p, n) })
    }
}

fn null(what: &str) -> FmuError {
    FmuError::Usage(format!("{what} is a null pointer"))
}

unsafe fn c_str<'a>(p: *const c_char) -> Option<&'a str> {
    if p.is_null() {
        None
    } else {
        // SAFETY: a NUL-terminated string from the importer.
        unsafe { CStr::from_ptr(p) }.to_str().ok()
    }
}

/// The resources directory from FMI 3.0's `resourcePath` (an absolute path with a trailing
/// separator; some importers pass a `file://` URI as FMI 2.0 did).
pub fn resources_dir(resource_path: &str) -> PathBuf {
    let p = resource_path.strip_prefix("file://").unwrap_or(resource_path);
    let p = p.strip_prefix("localhost").unwrap_or(p);
    PathBuf::from(p)
}

/// Reads the spec from a resources directory.
pub fn read_spec(dir: &Path) -> Result<FmuSpec, FmuError> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name))
            .map_err(|e| FmuError::Resources(format!("cannot read {}: {e}", dir.join(name).display())))
    };
    FmuSpec::from_texts(&read(FMU_TOML)?, &read(SCENARIO_TOML)?)
}

fn instantiate(
    name: Option<&str>,
    token: Option<&str>,
    resource_path: Option<&str>,
    logging_on: bool,
    env: *mut c_void,
    log: LogMessage,
) -> Result<Wrapped, String> {
    let resource_path = resource_path.ok_or("resourcePath is null: this FMU reads its scenario from its resources")?;
    let spec = read_spec(&resources_dir(resource_path)).map_err(|e| e.to_string())?;
    let expected = spec.token();
    if token != Some(expected.as_str()) {
        return Err(format!(
            "instantiationToken {:?} does not match this FMU's resources ({expected}): the model description and the resources are from different exports",
            token.unwrap_or("(null)")
        ));
    }
    let inst = Instance::new(spec).map_err(|e| e.to_string())?;
    Ok(Wrapped {
        inst,
        env,
        log,
        name: name.unwrap_or("pkm").to_string(),
        logging_on,
    })
}

/// `fmi3GetVersion`.
#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// `fmi3SetDebugLogging`: turns the `logEvents` messages on or off (errors are always logged).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    instance: *mut c_void,
    logging_on: bool,
    _n_categories: usize,
    _categories: *const *const c_char,
) -> Fmi3Status {
    with(instance, false, |w| {
        w.logging_on = logging_on;
        Ok(())
    })
}

/// `fmi3InstantiateCoSimulation`: reads the scenario from `resourcePath`, checks the token,
/// prepares the scenario. Null (with the reason logged) on failure. Event mode, early return
/// and intermediate variables are not supported (asking for them is refused).
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instance_name: *const c_char,
    instantiation_token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    logging_on: bool,
    event_mode_used: bool,
    _early_return_allowed: bool,
    _required_intermediate_variables: *const u32,
    n_required_intermediate_variables: usize,
    instance_environment: *mut c_void,
    log_message: LogMessage,
    _intermediate_update: *const c_void,
) -> *mut c_void {
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: C strings from the importer (or null).
        let (name, token, res) = unsafe { (c_str(instance_name), c_str(instantiation_token), c_str(resource_path)) };
        if event_mode_used {
            return Err("eventModeUsed = true: this FMU has no event mode (hasEventMode = false)".to_string());
        }
        if n_required_intermediate_variables > 0 {
            return Err("requiredIntermediateVariables: this FMU provides no intermediate update".to_string());
        }
        instantiate(name, token, res, logging_on, instance_environment, log_message)
    }));
    match r {
        Ok(Ok(w)) => {
            if w.logging_on {
                w.log(FMI3_OK, "logEvents", "instantiated");
            }
            let p = Box::into_raw(Box::new(w)) as *mut c_void;
            live().push(p as usize);
            p
        }
        Ok(Err(msg)) => {
            emit(log_message, instance_environment, FMI3_ERROR, "logStatusError", &msg);
            std::ptr::null_mut()
        }
        Err(_) => {
            emit(
                log_message,
                instance_environment,
                FMI3_ERROR,
                "logStatusError",
                "internal error in pkm (a panic, caught)",
            );
            std::ptr::null_mut()
        }
    }
}

/// `fmi3InstantiateModelExchange`: not supported (null, reason logged).
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    _instance_name: *const c_char,
    _instantiation_token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    instance_environment: *mut c_void,
    log_message: LogMessage,
) -> *mut c_void {
    emit(
        log_message,
        instance_environment,
        FMI3_ERROR,
        "logStatusError",
        "this FMU supports co-simulation only",
    );
    std::ptr::null_mut()
}

/// `fmi3InstantiateScheduledExecution`: not supported (null, reason logged).
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    _instance_name: *const c_char,
    _instantiation_token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    instance_environment: *mut c_void,
    log_message: LogMessage,
    _clock_update: *const c_void,
    _lock_preemption: *const c_void,
    _unlock_preemption: *const c_void,
) -> *mut c_void {
    emit(
        log_message,
        instance_environment,
        FMI3_ERROR,
        "logStatusError",
        "this FMU supports co-simulation only",
    );
    std::ptr::null_mut()
}

/// `fmi3FreeInstance`: frees a live instance; a null, unknown or already freed pointer is
/// ignored.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeInstance(instance: *mut c_void) {
    let removed = {
        let mut l = live();
        match l.iter().position(|&p| p == instance as usize) {
            Some(i) => {
                l.swap_remove(i);
                true
            }
            None => false,
        }
    };
    if removed {
        // SAFETY: it was live, so it came from `Box::into_raw` and is freed once (removed
        // from LIVE above).
        let _ = catch_unwind(AssertUnwindSafe(|| {
            drop(unsafe { Box::from_raw(instance as *mut Wrapped) })
        }));
    }
}

/// `fmi3EnterInitializationMode`: `startTime` must be 0; `stopTime`, if given, within the
/// FMU's reference.
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: *mut c_void,
    _tolerance_defined: bool,
    _tolerance: f64,
    start_time: f64,
    stop_time_defined: bool,
    stop_time: f64,
) -> Fmi3Status {
    with(instance, true, |w| {
        w.inst
            .enter_initialization(start_time, stop_time_defined.then_some(stop_time))
    })
}

/// `fmi3ExitInitializationMode`: builds the model with the parameters' values (a value the
/// law or the scenario refuses is an error naming it).
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: *mut c_void) -> Fmi3Status {
    with(instance, true, |w| {
        w.inst.exit_initialization()?;
        if w.logging_on {
            w.log(FMI3_OK, "logEvents", "initialized");
        }
        Ok(())
    })
}

/// `fmi3Terminate`.
#[no_mangle]
pub unsafe extern "C" fn fmi3Terminate(instance: *mut c_void) -> Fmi3Status {
    with(instance, false, |w| w.inst.terminate())
}

/// `fmi3Reset`: back to the instantiated state with every variable at its start value.
#[no_mangle]
pub unsafe extern "C" fn fmi3Reset(instance: *mut c_void) -> Fmi3Status {
    with(instance, false, |w| {
        w.inst.reset();
        Ok(())
    })
}

/// `fmi3GetFloat64`.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetFloat64(
    instance: *mut c_void,
    value_references: *const u32,
    n_value_references: usize,
    values: *mut f64,
    n_values: usize,
) -> Fmi3Status {
    with(instance, false, |w| {
        // SAFETY: arrays of the given lengths from the importer (or null, refused).
        let vrs = unsafe { slice(value_references, n_value_references) }.ok_or_else(|| null("valueReferences"))?;
        let out = unsafe { slice_mut(values, n_values) }.ok_or_else(|| null("values"))?;
        w.inst.get(vrs, out)
    })
}

/// `fmi3SetFloat64`.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetFloat64(
    instance: *mut c_void,
    value_references: *const u32,
    n_value_references: usize,
    values: *const f64,
    n_values: usize,
) -> Fmi3Status {
    with(instance, true, |w| {
        // SAFETY: arrays of the given lengths from the importer (or null, refused).
        let vrs = unsafe { slice(value_references, n_value_references) }.ok_or_else(|| null("valueReferences"))?;
        let vals = unsafe { slice(values, n_values) }.ok_or_else(|| null("values"))?;
        w.inst.set(vrs, vals)
    })
}

/// `fmi3DoStep`: one control period from `currentCommunicationPoint`.
#[no_mangle]
pub unsafe extern "C" fn fmi3DoStep(
    instance: *mut c_void,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior_to_current_point: bool,
    event_handling_needed: *mut bool,
    terminate_simulation: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> Fmi3Status {
    with(instance, true, |w| {
        let r = w.inst.do_step(current_communication_point, communication_step_size);
        // SAFETY: optional output flags from the importer (null ones are skipped).
        unsafe {
            for p in [event_handling_needed, terminate_simulation, early_return] {
                if !p.is_null() {
                    *p = false;
                }
            }
            if !last_successful_time.is_null() {
                *last_successful_time = if r.is_ok() {
                    current_communication_point + communication_step_size
                } else {
                    current_communication_point
                };
            }
        }
        r
    })
}

/// `fmi3EnterStepMode`: this FMU is in step mode after initialization already (no event
/// mode); accepted there.
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterStepMode(instance: *mut c_void) -> Fmi3Status {
    with(instance, true, |w| {
        if w.inst.state() == State::Step {
            Ok(())
        } else {
            Err(FmuError::Usage(format!(
                "fmi3EnterStepMode in state {:?}",
                w.inst.state()
            )))
        }
    })
}

fn unsupported(instance: *mut c_void, what: &str) -> Fmi3Status {
    with(instance, false, |_| {
        Err(FmuError::Usage(format!(
            "{what} is not supported by this FMU (co-simulation without event mode, Float64 variables only)"
        )))
    })
}

/// Getters and setters of the types this FMU has no variables of: an empty request is
/// fine, any value reference is an error naming the type.
macro_rules! no_variables_of {
    ($($get:ident, $set:ident, $t:ty, $name:literal;)*) => {$(
        #[doc = concat!("`", stringify!($get), "`: this FMU has no ", $name, " variables.")]
        #[no_mangle]
        pub unsafe extern "C" fn $get(instance: *mut c_void, _vr: *const u32, n_vr: usize, _values: *mut $t, _n: usize) -> Fmi3Status {
            with(instance, false, |_| if n_vr == 0 { Ok(()) } else {
                Err(FmuError::Usage(format!("{}: this FMU has no {} variables (all are Float64)", stringify!($get), $name)))
            })
        }
        #[doc = concat!("`", stringify!($set), "`: this FMU has no ", $name, " variables.")]
        #[no_mangle]
        pub unsafe extern "C" fn $set(instance: *mut c_void, _vr: *const u32, n_vr: usize, _values: *const $t, _n: usize) -> Fmi3Status {
            with(instance, true, |_| if n_vr == 0 { Ok(()) } else {
                Err(FmuError::Usage(format!("{}: this FMU has no {} variables (all are Float64)", stringify!($set), $name)))
            })
        }
    )*};
}

no_variables_of! {
    fmi3GetFloat32, fmi3SetFloat32, f32, "Float32";
    fmi3GetInt8, fmi3SetInt8, i8, "Int8";
    fmi3GetUInt8, fmi3SetUInt8, u8, "UInt8";
    fmi3GetInt16, fmi3SetInt16, i16, "Int16";
    fmi3GetUInt16, fmi3SetUInt16, u16, "UInt16";
    fmi3GetInt32, fmi3SetInt32, i32, "Int32";
    fmi3GetUInt32, fmi3SetUInt32, u32, "UInt32";
    fmi3GetInt64, fmi3SetInt64, i64, "Int64";
    fmi3GetUInt64, fmi3SetUInt64, u64, "UInt64";
    fmi3GetBoolean, fmi3SetBoolean, bool, "Boolean";
    fmi3GetString, fmi3SetString, *const c_char, "String";
}

/// Functions of the standard this FMU does not support: each answers `fmi3Error` and logs
/// why.
macro_rules! not_supported {
    ($($name:ident($($arg:ident: $t:ty),*);)*) => {$(
        #[doc = concat!("`", stringify!($name), "`: not supported by this FMU.")]
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: *mut c_void $(, $arg: $t)*) -> Fmi3Status {
            $(let _ = $arg;)*
            unsupported(instance, stringify!($name))
        }
    )*};
}

not_supported! {
    fmi3EnterEventMode();
    fmi3GetBinary(vr: *const u32, n_vr: usize, sizes: *mut usize, values: *mut *const u8, n: usize);
    fmi3SetBinary(vr: *const u32, n_vr: usize, sizes: *const usize, values: *const *const u8, n: usize);
    fmi3GetClock(vr: *const u32, n_vr: usize, values: *mut bool);
    fmi3SetClock(vr: *const u32, n_vr: usize, values: *const bool);
    fmi3GetNumberOfVariableDependencies(vr: u32, n: *mut usize);
    fmi3GetVariableDependencies(dependent: u32, ei: *mut usize, independents: *mut u32, eii: *mut usize, kinds: *mut i32, n: usize);
    fmi3GetFMUState(state: *mut *mut c_void);
    fmi3SetFMUState(state: *mut c_void);
    fmi3FreeFMUState(state: *mut *mut c_void);
    fmi3SerializedFMUStateSize(state: *mut c_void, size: *mut usize);
    fmi3SerializeFMUState(state: *mut c_void, bytes: *mut u8, size: usize);
    fmi3DeserializeFMUState(bytes: *const u8, size: usize, state: *mut *mut c_void);
    fmi3GetDirectionalDerivative(u: *const u32, nu: usize, k: *const u32, nk: usize, seed: *const f64, ns: usize, sens: *mut f64, nsens: usize);
    fmi3GetAdjointDerivative(u: *const u32, nu: usize, k: *const u32, nk: usize, seed: *const f64, ns: usize, sens: *mut f64, nsens: usize);
    fmi3EnterConfigurationMode();
    fmi3ExitConfigurationMode();
    fmi3GetIntervalDecimal(vr: *const u32, n_vr: usize, intervals: *mut f64, qualifiers: *mut i32);
    fmi3GetIntervalFraction(vr: *const u32, n_vr: usize, counters: *mut u64, resolutions: *mut u64, qualifiers: *mut i32);
    fmi3GetShiftDecimal(vr: *const u32, n_vr: usize, shifts: *mut f64);
    fmi3GetShiftFraction(vr: *const u32, n_vr: usize, counters: *mut u64, resolutions: *mut u64);
    fmi3SetIntervalDecimal(vr: *const u32, n_vr: usize, intervals: *const f64);
    fmi3SetIntervalFraction(vr: *const u32, n_vr: usize, counters: *const u64, resolutions: *const u64);
    fmi3SetShiftDecimal(vr: *const u32, n_vr: usize, shifts: *const f64);
    fmi3SetShiftFraction(vr: *const u32, n_vr: usize, counters: *const u64, resolutions: *const u64);
    fmi3EvaluateDiscreteStates();
    fmi3UpdateDiscreteStates(a: *mut bool, b: *mut bool, c: *mut bool, d: *mut bool, e: *mut bool, t: *mut f64);
    fmi3EnterContinuousTimeMode();
    fmi3CompletedIntegratorStep(no_set: bool, enter: *mut bool, terminate: *mut bool);
    fmi3SetTime(time: f64);
    fmi3SetContinuousStates(x: *const f64, n: usize);
    fmi3GetContinuousStateDerivatives(dx: *mut f64, n: usize);
    fmi3GetEventIndicators(z: *mut f64, n: usize);
    fmi3GetContinuousStates(x: *mut f64, n: usize);
    fmi3GetNominalsOfContinuousStates(x: *mut f64, n: usize);
    fmi3GetNumberOfEventIndicators(n: *mut usize);
    fmi3GetNumberOfContinuousStates(n: *mut usize);
    fmi3GetOutputDerivatives(vr: *const u32, n_vr: usize, orders: *const i32, values: *mut f64, n: usize);
    fmi3ActivateModelPartition(clock: u32, t: f64);
}

// The status values other than OK and Error are part of the ABI a C reader of this module
// expects; they are not returned by this FMU.
const _: [Fmi3Status; 3] = [FMI3_WARNING, FMI3_DISCARD, FMI3_FATAL];
