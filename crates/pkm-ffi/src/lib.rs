//! # pkm-ffi
//!
//! The C ABI of pkm, for controllers that live in C or C++ code: a real-time loop, a robot
//! bridge, a Simulink S-function, a ros2_control controller. The header is
//! `include/pkm.h` (generated from this file by cbindgen and committed; a test fails when it is
//! stale). Build `libpkm_ffi.a` and `libpkm_ffi.so` with `cargo build -p pkm-ffi --release`.
//!
//! The C calls are thin skins over the Rust ones, with the same names and the same errors in
//! words:
//!
//! | C | Rust |
//! |---|---|
//! | `pkm_robot_builtin`, `pkm_robot_from_toml` | [`AnyRobot::builtin`]; a [`RobotDescription`] from its TOML (as `pkm_sim::robot_file::parse` reads it) + [`AnyRobot::from_description`] |
//! | `pkm_robot_ik`, `pkm_robot_fk`, `pkm_robot_inverse_models`, `pkm_robot_regressor` | [`Robot::ik`], [`Robot::fk`] / [`Robot::fk_cold`], [`Robot::inverse_models`], [`Robot::regressor`] |
//! | `pkm_controller_new` | a `[controllers.*]` table of a scenario parsed as [`ControllerConfig`], then [`pkm_control::build`] |
//! | `pkm_controller_step`, `_reset`, `_estimates` | [`Controller::step`], [`Controller::reset`], [`Controller::estimates`] |
//! | `pkm_trajectory_t2`, `pkm_trajectory_sample` | [`pkm_traj::trajectory::T2`] and [`Trajectory::sample`] |
//!
//! **Conventions.** Every function that can fail returns a [`PkmStatus`]; on failure
//! `pkm_last_error()` gives the message in words (the same text as the Rust error) and the
//! output arguments are left untouched. Vectors are plain `double` arrays of `n` values, `n`
//! being the robot's number of joints (4 for Veloce, 3 for Delta), checked against the robot;
//! the regressor `Y` is `n × 4`, row-major (row = joint, column = parameter m_p, I_p, I_a,
//! m_a r_Ga). Null pointers, wrong lengths and NaN or infinite inputs give an error code, never
//! undefined behaviour; a panic inside pkm is caught at the boundary (`PKM_STATUS_PANIC`).
//!
//! **Thread safety.** A `PkmRobot` and a `PkmTrajectory` are immutable once created: any number
//! of threads may use one at the same time. A `PkmController` holds state (estimates, filters)
//! and is not locked: use it from one thread at a time (it may move between threads). The
//! message of `pkm_last_error()` belongs to the calling thread.
//!
//! **Real time.** `pkm_controller_step` allocates nothing and takes no lock (proved with the
//! counting allocator through this entry point, `tests/alloc.rs`); only a failing call
//! allocates, to store its message. Create, configure and free handles outside the loop.
//!
//! ```
//! use pkm_ffi::*;
//! use std::ptr;
//!
//! let mut robot = ptr::null_mut();
//! assert_eq!(unsafe { pkm_robot_builtin(c"veloce".as_ptr(), &mut robot) }, PkmStatus::Ok);
//! let mut ctrl = ptr::null_mut();
//! let config = c"controller = \"adaptive-tsm\"";
//! assert_eq!(unsafe { pkm_controller_new(robot, config.as_ptr(), 1e-4, &mut ctrl) }, PkmStatus::Ok);
//! let x_d = [0.0, 0.0, -0.55, 0.0];
//! let mut q_d = [0.0; 4];
//! assert_eq!(unsafe { pkm_robot_ik(robot, x_d.as_ptr(), 4, q_d.as_mut_ptr()) }, PkmStatus::Ok);
//! let zero = [0.0; 4];
//! let mut tau = [0.0; 4];
//! let status = unsafe {
//!     pkm_controller_step(ctrl, 0.0, q_d.as_ptr(), zero.as_ptr(), q_d.as_ptr(), zero.as_ptr(),
//!         zero.as_ptr(), x_d.as_ptr(), ptr::null(), 4, tau.as_mut_ptr())
//! };
//! assert_eq!(status, PkmStatus::Ok);
//! unsafe { pkm_controller_free(ctrl) };
//! unsafe { pkm_robot_free(robot) };
//! ```
#![deny(missing_docs)]
// A C ABI: raw pointers cross the boundary. Each one is checked for null and its length
// against the robot before it is read or written; nothing else in pkm uses `unsafe`.
#![allow(unsafe_code)]

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

pub use pkm_model::checks;

/// Relative tolerance of the loop closure of a configuration `(q, X)` given from outside:
/// every leg's `|‖B_i − C_i‖² − L²|` at most this times `L²` (a forearm length error of about
/// half of it, relative: 0.27 µm on Veloce's 0.53 m forearm). The forward model's own solutions
/// close to about 10⁻¹² m². (`pkm_model::checks::CLOSURE_TOLERANCE`, written out for the
/// header; a test keeps them equal.)
pub const CLOSURE_TOLERANCE: f64 = 1e-6;
pub mod scenarios;

use pkm_control::{ControlError, Controller, ControllerConfig, JointState, Reference};
use pkm_model::{AnyRobot, Regressor, Robot, RobotDescription, Vector, NPARAM};
use pkm_traj::trajectory::{Trajectory, T2};

/// Version of this ABI: changes whenever a signature or a meaning changes. Compare
/// `pkm_abi_version()` with the `PKM_ABI_VERSION` of the header you compiled against. Version 2
/// added `PKM_STATUS_INVALID_HANDLE`, `pkm_controller_from_scenario`, the null outputs of
/// `pkm_trajectory_sample` and the refusal of non-finite results and of inconsistent `(q, x)`.
pub const PKM_ABI_VERSION: u32 = 2;

/// The outcome of a call. On anything but `PKM_STATUS_OK`, `pkm_last_error()` says what went
/// wrong, in words.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PkmStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument was null.
    NullPointer = 1,
    /// An array length does not match the robot's number of joints (or 4 parameters).
    WrongLength = 2,
    /// An input was NaN or infinite, or finite inputs too large for a finite result (an
    /// overflow is refused, never answered with NaN or infinity).
    NonFinite = 3,
    /// An argument is not valid: an unknown robot, scenario or controller label, TOML that does
    /// not parse, a gain out of its range, text that is not UTF-8, a pose `x` that is not the
    /// pose of `q`.
    InvalidArgument = 4,
    /// A kinematic evaluation failed: an unreachable pose, a forward model that does not
    /// converge, a singular configuration.
    Kinematics = 5,
    /// A controller step failed (a non-finite torque, its model could not be evaluated).
    Control = 6,
    /// An internal error (a panic) was caught at the boundary; the handle involved should be
    /// freed.
    Panic = 7,
    /// A handle argument is not a live handle of the expected kind: a `PkmRobot *` where a
    /// `PkmController *` is expected, or a handle already freed (see "Handles" in the header's
    /// notes on `PkmRobot`: what is detected and what cannot be).
    InvalidHandle = 8,
}

/// A robot: a validated description with its kinematics and nominal model. Immutable.
///
/// **Handles.** `PkmRobot`, `PkmController` and `PkmTrajectory` are opaque: each call checks
/// that its handle is non-null and carries the tag of its kind. Detected (an error code, never
/// a crash): a null handle (`PKM_STATUS_NULL_POINTER`); a handle of another kind, such as a
/// `PkmTrajectory *` cast to `PkmRobot *` (`PKM_STATUS_INVALID_HANDLE`); a handle already freed,
/// as long as its memory has not been handed to a new allocation (freeing overwrites the tag;
/// `PKM_STATUS_INVALID_HANDLE`, and a second free is ignored). Not detectable: a freed handle
/// whose memory now holds a new handle of the same kind (the call then works on the new
/// one), and a pointer that was never a handle (reading its tag may crash). Reading a freed
/// handle is still a bug of the caller (AddressSanitizer reports it): the check is a help for
/// finding it, not a licence.
pub struct PkmRobot {
    _opaque: [u8; 0],
}

/// A controller: one control law with its state, for one robot and one sample time.
pub struct PkmController {
    _opaque: [u8; 0],
}

/// A Cartesian reference trajectory `X(t)` with its derivatives. Immutable.
pub struct PkmTrajectory {
    _opaque: [u8; 0],
}

/// What a handle points to: a tag (its kind, or freed), then the value. The allocator may
/// reuse the first two words of a freed block for its own lists: the tag sits after them, so
/// that a freed handle keeps its "freed" mark until the block is allocated again.
#[repr(C)]
struct Handle<T> {
    _allocator_words: [u64; 2],
    tag: u64,
    value: T,
}

const TAG_ROBOT: u64 = u64::from_le_bytes(*b"pkmROBOT");
const TAG_CONTROLLER: u64 = u64::from_le_bytes(*b"pkmCTRLR");
const TAG_TRAJECTORY: u64 = u64::from_le_bytes(*b"pkmTRAJC");
const TAG_FREED: u64 = u64::from_le_bytes(*b"pkmFREED");

/// A kind of handle: its C type (the opaque marker) and the Rust value behind it.
trait Kind {
    /// The opaque C type.
    type C;
    const TAG: u64;
    const NAME: &'static str;
}

struct RobotValue {
    inner: AnyRobot,
}

struct ControllerValue {
    inner: AnyController,
    law: CString,
}

struct TrajectoryValue {
    inner: T2,
}

impl Kind for RobotValue {
    type C = PkmRobot;
    const TAG: u64 = TAG_ROBOT;
    const NAME: &'static str = "PkmRobot";
}

impl Kind for ControllerValue {
    type C = PkmController;
    const TAG: u64 = TAG_CONTROLLER;
    const NAME: &'static str = "PkmController";
}

impl Kind for TrajectoryValue {
    type C = PkmTrajectory;
    const TAG: u64 = TAG_TRAJECTORY;
    const NAME: &'static str = "PkmTrajectory";
}

fn kind_name(tag: u64) -> Option<&'static str> {
    match tag {
        TAG_ROBOT => Some(RobotValue::NAME),
        TAG_CONTROLLER => Some(ControllerValue::NAME),
        TAG_TRAJECTORY => Some(TrajectoryValue::NAME),
        _ => None,
    }
}

/// The tag of the handle at `p` (non-null).
///
/// # Safety
/// `p` must point to readable memory of at least a handle's header (any handle of this
/// library, live or freed but not unmapped).
unsafe fn tag_of<K: Kind>(p: *const K::C) -> u64 {
    let h = p.cast::<Handle<K>>();
    // SAFETY: the caller's contract; volatile, because a freed handle's memory may have been
    // written since the compiler last saw it.
    unsafe { std::ptr::addr_of!((*h).tag).read_volatile() }
}

/// The failure for a handle whose tag is not `K`'s.
fn wrong_handle<K: Kind>(tag: u64, what: &str) -> Failure {
    let why = match (tag, kind_name(tag)) {
        (TAG_FREED, _) => "a handle that was freed".to_string(),
        (_, Some(other)) => format!("a {other} handle"),
        _ => "not a live handle (freed, or not made by pkm)".to_string(),
    };
    fail(
        PkmStatus::InvalidHandle,
        format!("`{what}`: expected a live {} handle, got {why}", K::NAME),
    )
}

/// Checks a handle argument: non-null, of kind `K`, live.
///
/// # Safety
/// `p` must be null or a handle of this library (see [`tag_of`]).
unsafe fn checked<K: Kind>(p: *const K::C, what: &str) -> Result<*mut Handle<K>, Failure> {
    let p = non_null(p, what)?;
    // SAFETY: the caller's contract.
    let tag = unsafe { tag_of::<K>(p) };
    if tag == K::TAG {
        Ok(p.cast::<Handle<K>>().cast_mut())
    } else {
        Err(wrong_handle::<K>(tag, what))
    }
}

/// Frees a handle of kind `K`: null is ignored; a handle that is not a live one of this kind
/// (freed already, another kind) is not touched, and the thread's message says so.
///
/// # Safety
/// `p` must be null or a handle of this library (see [`tag_of`]).
unsafe fn release<K: Kind>(p: *mut K::C, what: &str) {
    if p.is_null() {
        return;
    }
    // SAFETY: the caller's contract.
    match unsafe { checked::<K>(p, what) } {
        Ok(h) => {
            // SAFETY: a live handle made by `Box::into_raw` in `give`; marked freed first, so
            // that a later use of the dangling pointer sees the mark.
            unsafe {
                std::ptr::addr_of_mut!((*h).tag).write_volatile(TAG_FREED);
                drop(Box::from_raw(h));
            }
        }
        Err(e) => set_last_error(&e.message),
    }
}

enum AnyController {
    Three(Box<dyn Controller<3>>),
    Four(Box<dyn Controller<4>>),
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

struct Failure {
    status: PkmStatus,
    message: String,
}

fn fail(status: PkmStatus, message: impl Into<String>) -> Failure {
    Failure {
        status,
        message: message.into(),
    }
}

fn set_last_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs a call: its failure becomes a status and the thread's message; a panic is caught.
fn guard(f: impl FnOnce() -> Result<(), Failure>) -> PkmStatus {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => PkmStatus::Ok,
        Ok(Err(e)) => {
            set_last_error(&e.message);
            e.status
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown cause".into());
            set_last_error(&format!("internal error in pkm (panic): {what}"));
            PkmStatus::Panic
        }
    }
}

/// A required pointer, or the null-pointer failure naming it.
fn non_null<T>(p: *const T, what: &str) -> Result<*const T, Failure> {
    if p.is_null() {
        Err(fail(PkmStatus::NullPointer, format!("`{what}` is a null pointer")))
    } else {
        Ok(p)
    }
}

/// `n` values from `p`, each finite.
///
/// # Safety
/// `p` must be null or point to `n` readable doubles.
unsafe fn input<'a>(p: *const f64, n: usize, what: &str) -> Result<&'a [f64], Failure> {
    let p = non_null(p, what)?;
    // SAFETY: non-null, and the caller guarantees `n` readable doubles.
    let s = unsafe { std::slice::from_raw_parts(p, n) };
    checks::finite(s, what).map_err(refused)?;
    Ok(s)
}

/// Room for `n` values at `p`.
///
/// # Safety
/// `p` must be null or point to `n` writable doubles not aliased by an input.
unsafe fn output<'a>(p: *mut f64, n: usize, what: &str) -> Result<&'a mut [f64], Failure> {
    non_null(p, what)?;
    // SAFETY: non-null, and the caller guarantees `n` writable doubles.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

/// Room for `n` values at `p`, or nothing when `p` is null (an output the caller does not want).
///
/// # Safety
/// `p` must be null or point to `n` writable doubles not aliased by an input.
unsafe fn optional_output<'a>(p: *mut f64, n: usize) -> Option<&'a mut [f64]> {
    // SAFETY: non-null, and the caller guarantees `n` writable doubles.
    (!p.is_null()).then(|| unsafe { std::slice::from_raw_parts_mut(p, n) })
}

/// A refusal of the shared boundary checks, as a status and its message.
fn refused(e: checks::Refusal) -> Failure {
    let status = match e {
        checks::Refusal::NonFiniteInput { .. } | checks::Refusal::NonFiniteResult { .. } => PkmStatus::NonFinite,
        checks::Refusal::Kinematics(_) => PkmStatus::Kinematics,
        checks::Refusal::NotAConfiguration { .. } => PkmStatus::InvalidArgument,
    };
    fail(status, e.to_string())
}

fn check_len(n: usize, dof: usize) -> Result<(), Failure> {
    if n == dof {
        Ok(())
    } else {
        Err(fail(
            PkmStatus::WrongLength,
            format!("n = {n}: the robot has {dof} joints (arrays of {dof} values)"),
        ))
    }
}

/// A NUL-terminated UTF-8 string argument.
///
/// # Safety
/// `p` must be null or point to a NUL-terminated string.
unsafe fn text<'a>(p: *const c_char, what: &str) -> Result<&'a str, Failure> {
    let p = non_null(p, what)?;
    // SAFETY: non-null and NUL-terminated by the caller's contract.
    let c = unsafe { CStr::from_ptr(p) };
    c.to_str()
        .map_err(|e| fail(PkmStatus::InvalidArgument, format!("`{what}` is not UTF-8: {e}")))
}

/// A handle argument, shared: non-null, of its kind, live.
///
/// # Safety
/// `p` must be null or a handle of this library.
unsafe fn handle<'a, K: Kind>(p: *const K::C, what: &str) -> Result<&'a K, Failure> {
    // SAFETY: the caller's contract; a live handle of kind `K` holds a `Handle<K>`.
    unsafe { checked::<K>(p, what).map(|h| &(*h).value) }
}

/// A handle argument, exclusive (a controller stepped or reset).
///
/// # Safety
/// `p` must be null or a handle of this library, used by no other thread during the call.
unsafe fn handle_mut<'a, K: Kind>(p: *mut K::C, what: &str) -> Result<&'a mut K, Failure> {
    // SAFETY: the caller's contract; a live handle of kind `K` holds a `Handle<K>`.
    unsafe { checked::<K>(p, what).map(|h| &mut (*h).value) }
}

/// Writes a new handle to `out`.
///
/// # Safety
/// `out` must be null or point to a writable pointer.
unsafe fn give<K: Kind>(out: *mut *mut K::C, value: K) {
    let h = Box::new(Handle {
        _allocator_words: [0; 2],
        tag: K::TAG,
        value,
    });
    // SAFETY: `out` was checked for null by the caller of `give`.
    unsafe { *out = Box::into_raw(h).cast::<K::C>() };
}

fn model_failure(e: pkm_model::ModelError) -> Failure {
    fail(PkmStatus::InvalidArgument, e.to_string())
}

fn control_failure(e: ControlError) -> Failure {
    let status = match e {
        ControlError::NonFiniteInput { .. } => PkmStatus::NonFinite,
        ControlError::Kinematics(_) => PkmStatus::Kinematics,
        ControlError::NonFiniteOutput { .. } | ControlError::WrongSnapshot { .. } => PkmStatus::Control,
    };
    fail(status, e.to_string())
}

/// A controller configuration from the TOML of a scenario's `[controllers.*]` table
/// (`controller = "adaptive-tsm"` and the law's gains), with its errors on one line
/// ([`ControllerConfig::from_toml`]).
pub fn parse_controller_config(text: &str) -> Result<ControllerConfig, String> {
    ControllerConfig::from_toml(text).map_err(|e| e.to_string())
}

/// The ABI version of the library (`PKM_ABI_VERSION` when it was built).
#[no_mangle]
pub extern "C" fn pkm_abi_version() -> u32 {
    PKM_ABI_VERSION
}

/// The name of a status value, e.g. `"PKM_STATUS_NULL_POINTER"` (a static string;
/// `"PKM_STATUS_UNKNOWN"` for a value that is no status). Takes an `int`, so that any value is
/// safe to pass.
#[no_mangle]
pub extern "C" fn pkm_status_name(status: c_int) -> *const c_char {
    let s: &'static CStr = match status {
        0 => c"PKM_STATUS_OK",
        1 => c"PKM_STATUS_NULL_POINTER",
        2 => c"PKM_STATUS_WRONG_LENGTH",
        3 => c"PKM_STATUS_NON_FINITE",
        4 => c"PKM_STATUS_INVALID_ARGUMENT",
        5 => c"PKM_STATUS_KINEMATICS",
        6 => c"PKM_STATUS_CONTROL",
        7 => c"PKM_STATUS_PANIC",
        8 => c"PKM_STATUS_INVALID_HANDLE",
        _ => c"PKM_STATUS_UNKNOWN",
    };
    s.as_ptr()
}

/// The message of the last call that failed on this thread, in words (an empty string if none
/// failed). Valid until the next failing call on this thread; copy it to keep it.
#[no_mangle]
pub extern "C" fn pkm_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// A built-in robot: `"veloce"` (the paper's 4-DOF robot) or `"delta"` (3-DOF).
///
/// # Safety
/// `name` must be null or a NUL-terminated string; `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_builtin(name: *const c_char, out: *mut *mut PkmRobot) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let name = unsafe { text(name, "name") }?;
        non_null(out, "out")?;
        let inner = AnyRobot::builtin(name).ok_or_else(|| {
            model_failure(pkm_model::ModelError::Invalid {
                field: "robot".into(),
                value: name.to_string(),
                allowed: RobotDescription::BUILTIN_NAMES.into(),
            })
        })?;
        // SAFETY: checked non-null above.
        unsafe { give(out, RobotValue { inner }) };
        Ok(())
    })
}

/// Creates a robot from the text of a robot TOML description (the format of
/// `pkm robot show veloce`, documented in `docs/model.md`; read a file into a string first).
///
/// # Safety
/// `toml` must be null or a NUL-terminated string; `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_from_toml(toml: *const c_char, out: *mut *mut PkmRobot) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let text = unsafe { text(toml, "toml") }?;
        non_null(out, "out")?;
        // the parse of `pkm_sim::robot_file::parse` (the C library does not link the simulator)
        let desc: RobotDescription = toml::from_str(text).map_err(|e| {
            model_failure(pkm_model::ModelError::Parse {
                file: "robot TOML".into(),
                message: e.to_string().trim_end().to_string(),
            })
        })?;
        let inner = AnyRobot::from_description(desc).map_err(|e| model_failure(e.in_file("robot TOML")))?;
        // SAFETY: checked non-null above.
        unsafe { give(out, RobotValue { inner }) };
        Ok(())
    })
}

/// Frees a robot (null is ignored; so is a handle already freed or of another kind, with
/// `pkm_last_error()` saying so). Controllers made from it keep working: they hold their own
/// copy of the model.
///
/// # Safety
/// `robot` must be null or a handle from `pkm_robot_builtin`/`pkm_robot_from_toml`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_free(robot: *mut PkmRobot) {
    // SAFETY: the caller's contract.
    let _ = catch_unwind(|| unsafe { release::<RobotValue>(robot, "robot") });
}

/// The robot's number of joints (= degrees of freedom, = the length `n` of every vector).
///
/// # Safety
/// `robot` must be null or a live handle; `dof` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_dof(robot: *const PkmRobot, dof: *mut usize) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        non_null(dof, "dof")?;
        // SAFETY: checked non-null.
        unsafe { *dof = dof_of(&r.inner) };
        Ok(())
    })
}

fn dof_of(r: &AnyRobot) -> usize {
    match r {
        AnyRobot::Three(_) => 3,
        AnyRobot::Four(_) => 4,
    }
}

/// Runs `f` on the robot at its size `N`.
macro_rules! with_robot {
    ($robot:expr, $r:ident => $body:expr) => {
        match &$robot.inner {
            AnyRobot::Three(boxed) => {
                let $r: &Robot<3> = boxed;
                $body
            }
            AnyRobot::Four(boxed) => {
                let $r: &Robot<4> = boxed;
                $body
            }
        }
    };
}

fn vector<const N: usize>(s: &[f64]) -> Vector<N> {
    Vector::<N>::from_column_slice(s)
}

/// Inverse geometric model: joint positions `q` (rad) of pose `x` (m, rad; `(x, y, z, α)` for
/// Veloce, `(x, y, z)` for Delta), elbow-out branch.
///
/// # Safety
/// `x` must point to `n` readable doubles and `q` to `n` writable ones (or be null).
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_ik(robot: *const PkmRobot, x: *const f64, n: usize, q: *mut f64) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all three.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let x = unsafe { input(x, n, "x") }?;
        let q = unsafe { output(q, n, "q") }?;
        with_robot!(r, rb => {
            let v = checks::ik(rb, &vector(x), "x").map_err(refused)?;
            q.copy_from_slice(v.as_slice());
        });
        Ok(())
    })
}

/// Forward geometric model: the pose `x` of joint positions `q`, by Newton's method from
/// `x_guess` (warm start, e.g. the previous solution) or, when `x_guess` is null, from the home
/// pose and the corners of the working box (cold start).
///
/// # Safety
/// `q` (and `x_guess` unless null) must point to `n` readable doubles, `x` to `n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_fk(
    robot: *const PkmRobot,
    q: *const f64,
    x_guess: *const f64,
    n: usize,
    x: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all four.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let q = unsafe { input(q, n, "q") }?;
        let guess = if x_guess.is_null() {
            None
        } else {
            Some(unsafe { input(x_guess, n, "x_guess") }?)
        };
        let x = unsafe { output(x, n, "x") }?;
        with_robot!(r, rb => {
            let g = guess.map(vector);
            let sol = checks::fk(rb, &vector(q), g.as_ref(), "q").map_err(refused)?;
            x.copy_from_slice(sol.as_slice());
        });
        Ok(())
    })
}

/// Inverse models in one call: the joint reference `(q, q̇, q̈)` of a Cartesian one
/// `(X, Ẋ, Ẍ)` — what a controller's reference is made of. Finite inputs whose results
/// overflow (a velocity of 1e300) give `PKM_STATUS_NON_FINITE`, never NaN outputs.
///
/// # Safety
/// `x`, `xd`, `xdd` must point to `n` readable doubles; `q`, `qd`, `qdd` to `n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_inverse_models(
    robot: *const PkmRobot,
    x: *const f64,
    xd: *const f64,
    xdd: *const f64,
    n: usize,
    q: *mut f64,
    qd: *mut f64,
    qdd: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all of them.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let (x, xd, xdd) = unsafe { (input(x, n, "x")?, input(xd, n, "xd")?, input(xdd, n, "xdd")?) };
        let (q, qd, qdd) = unsafe { (output(q, n, "q")?, output(qd, n, "qd")?, output(qdd, n, "qdd")?) };
        with_robot!(r, rb => {
            let (jq, v, a) = checks::inverse_models(rb, &vector(x), &vector(xd), &vector(xdd)).map_err(refused)?;
            q.copy_from_slice(jq.as_slice());
            qd.copy_from_slice(v.as_slice());
            qdd.copy_from_slice(a.as_slice());
        });
        Ok(())
    })
}

/// The regressor `Y(q, q̇, q̈)` of the nominal model (`Y Θ = M q̈ + C q̇ + G`), `n × 4`
/// row-major, at the configuration `(q, x)`: `x` must be the pose of `q` (each leg's loop
/// closure within 1e-6 of the squared forearm length, else `PKM_STATUS_INVALID_ARGUMENT`; take
/// it from `pkm_robot_fk` or `pkm_robot_ik`). Finite inputs whose result overflows give
/// `PKM_STATUS_NON_FINITE`. With the desired trajectory, this is the `Y_d` an adaptive TSM
/// step can take precomputed.
///
/// # Safety
/// `q`, `x`, `qd`, `qdd` must point to `n` readable doubles; `y` to `4 n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_regressor(
    robot: *const PkmRobot,
    q: *const f64,
    x: *const f64,
    qd: *const f64,
    qdd: *const f64,
    n: usize,
    y: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all of them.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let (q, x) = unsafe { (input(q, n, "q")?, input(x, n, "x")?) };
        let (qd, qdd) = unsafe { (input(qd, n, "qd")?, input(qdd, n, "qdd")?) };
        let y = unsafe { output(y, n * NPARAM, "y") }?;
        with_robot!(r, rb => {
            let m = checks::regressor(rb, &vector(q), &vector(x), &vector(qd), &vector(qdd)).map_err(refused)?;
            write_row_major(&m, y);
        });
        Ok(())
    })
}

fn write_row_major<const N: usize>(m: &Regressor<N>, out: &mut [f64]) {
    for i in 0..N {
        for j in 0..NPARAM {
            out[i * NPARAM + j] = m[(i, j)];
        }
    }
}

/// Builds the controller of `config` for the robot behind `r` and writes its handle.
fn new_controller(
    r: &RobotValue,
    config: &ControllerConfig,
    sample_time: f64,
    out: *mut *mut PkmController,
) -> Result<(), Failure> {
    let built = |e: pkm_control::ConfigError| fail(PkmStatus::InvalidArgument, e.to_string());
    let inner = match &r.inner {
        AnyRobot::Three(rb) => AnyController::Three(pkm_control::build(config, rb, sample_time).map_err(built)?),
        AnyRobot::Four(rb) => AnyController::Four(pkm_control::build(config, rb, sample_time).map_err(built)?),
    };
    let law = CString::new(config.law()).unwrap_or_default();
    // SAFETY: `out` was checked non-null by the callers.
    unsafe { give(out, ControllerValue { inner, law }) };
    Ok(())
}

/// Creates a controller for `robot`, sampled every `sample_time` seconds, from the TOML text
/// of a controller configuration: the body of a scenario's `[controllers.*]` table, e.g.
/// `controller = "adaptive-tsm"` followed by any gains to change (the others take their
/// defaults, the paper's Table II where it applies; `docs/controllers.md` lists them). The
/// controller keeps its own copy of the robot's model.
///
/// `adaptive-tsm` with its defaults adapts `m_p` and `I_a` (Ξ of Table II) and starts them
/// from 0, as in the paper's experiments: `Θ̂(0) = (0, I_p, 0, m_a r_Ga)` with the robot's
/// nominal `I_p` and `m_a r_Ga` (set `initial = { m_p = …, I_a = … }` to start elsewhere).
/// The same holds for `slotine-li`'s adapted parameters.
///
/// # Safety
/// `robot` must be null or a live handle, `config_toml` null or a NUL-terminated string,
/// `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_new(
    robot: *const PkmRobot,
    config_toml: *const c_char,
    sample_time: f64,
    out: *mut *mut PkmController,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        let text = unsafe { text(config_toml, "config_toml") }?;
        non_null(out, "out")?;
        let config = parse_controller_config(text).map_err(|m| fail(PkmStatus::InvalidArgument, m))?;
        new_controller(r, &config, sample_time, out)
    })
}

/// Creates the controller a scenario configures under `label`: `scenario` is a built-in name
/// (`"paper-s1"`, `"paper-s2"`, `"pick-and-place"`, `"excitation"`) or the TOML text of a
/// scenario file; `label` one of its `[controllers.*]` labels (`"Adaptive TSM"`, `"TSM"`, …) or
/// a law name (the first controller of that law). The gains are the scenario's, as
/// `pkm simulate` runs them; `sample_time` is yours (the built-in scenarios run at 1e-4 s).
///
/// # Safety
/// `robot` must be null or a live handle, `scenario` and `label` null or NUL-terminated
/// strings, `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_from_scenario(
    robot: *const PkmRobot,
    scenario: *const c_char,
    label: *const c_char,
    sample_time: f64,
    out: *mut *mut PkmController,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        let sc = unsafe { text(scenario, "scenario") }?;
        let label = unsafe { text(label, "label") }?;
        non_null(out, "out")?;
        let config = scenarios::controller_config(sc, label).map_err(|m| fail(PkmStatus::InvalidArgument, m))?;
        new_controller(r, &config, sample_time, out)
    })
}

/// Frees a controller (null is ignored; so is a handle already freed or of another kind, with
/// `pkm_last_error()` saying so).
///
/// # Safety
/// `controller` must be null or a handle from `pkm_controller_new`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_free(controller: *mut PkmController) {
    // SAFETY: the caller's contract.
    let _ = catch_unwind(|| unsafe { release::<ControllerValue>(controller, "controller") });
}

/// One control step at sample time `t` (s): the measured joint positions `q` (rad) and
/// velocities `qd` (rad/s), the reference `q_d`, `qd_d`, `qdd_d` (rad, rad/s, rad/s²) and pose
/// `x_d` (m, rad; consistent with `q_d`), and optionally `Y_d = Y(q_d, q̇_d, q̈_d)` precomputed
/// (`n × 4` row-major, see `pkm_robot_regressor`; null: laws that need it compute it) give the
/// joint torques written to `torque` (N·m). Allocates nothing. On failure `torque` is left as
/// it was: hold or stop safely.
///
/// # Safety
/// `controller` must be null or a live handle used by no other thread during the call; the
/// inputs must point to `n` readable doubles (`y_d`: `4 n`, or null) and `torque` to `n`
/// writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_step(
    controller: *mut PkmController,
    t: f64,
    q: *const f64,
    qd: *const f64,
    q_d: *const f64,
    qd_d: *const f64,
    qdd_d: *const f64,
    x_d: *const f64,
    y_d: *const f64,
    n: usize,
    torque: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: a live handle, used by this thread only (the caller's contract).
        let c = unsafe { handle_mut::<ControllerValue>(controller, "controller") }?;
        let dof = match c.inner {
            AnyController::Three(_) => 3,
            AnyController::Four(_) => 4,
        };
        check_len(n, dof)?;
        if !t.is_finite() {
            return Err(fail(PkmStatus::NonFinite, format!("non-finite input: `t` = {t}")));
        }
        // SAFETY: the caller's contract, for every array.
        let inputs = unsafe {
            [
                non_null(q, "q").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(qd, "qd").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(q_d, "q_d").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(qd_d, "qd_d").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(qdd_d, "qdd_d").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(x_d, "x_d").map(|p| std::slice::from_raw_parts(p, n))?,
            ]
        };
        let yd = if y_d.is_null() {
            None
        } else {
            // SAFETY: non-null, `4 n` readable doubles by the caller's contract.
            Some(unsafe { std::slice::from_raw_parts(y_d, n * NPARAM) })
        };
        let out = unsafe { output(torque, n, "torque") }?;
        match &mut c.inner {
            AnyController::Three(law) => step_n::<3>(law.as_mut(), t, &inputs, yd, out),
            AnyController::Four(law) => step_n::<4>(law.as_mut(), t, &inputs, yd, out),
        }
    })
}

#[inline]
fn step_n<const N: usize>(
    law: &mut dyn Controller<N>,
    t: f64,
    inputs: &[&[f64]; 6],
    yd: Option<&[f64]>,
    out: &mut [f64],
) -> Result<(), Failure> {
    let measured = JointState {
        q: vector(inputs[0]),
        qd: vector(inputs[1]),
    };
    let reference = Reference {
        q: vector(inputs[2]),
        qd: vector(inputs[3]),
        qdd: vector(inputs[4]),
        x: vector(inputs[5]),
        yd: yd.map(Regressor::<N>::from_row_slice),
    };
    let mut tau = Vector::<N>::zeros();
    law.step(t, &measured, &reference, &mut tau).map_err(control_failure)?;
    out.copy_from_slice(tau.as_slice());
    Ok(())
}

/// Back to the initial state: integrators cleared, estimates at their initial values, filters
/// and warm starts forgotten.
///
/// # Safety
/// `controller` must be null or a live handle used by no other thread during the call.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_reset(controller: *mut PkmController) -> PkmStatus {
    guard(|| {
        // SAFETY: a live handle, used by this thread only.
        let c = unsafe { handle_mut::<ControllerValue>(controller, "controller") }?;
        match &mut c.inner {
            AnyController::Three(law) => law.reset(),
            AnyController::Four(law) => law.reset(),
        }
        Ok(())
    })
}

/// The current parameter estimates `Θ̂ = (m_p, I_p, I_a, m_a r_Ga)` of an adaptive law
/// (`len` must be 4). `*adaptive` tells whether the law adapts; for one that does not, `theta`
/// is left as it was. Right after `pkm_controller_new` (or `_reset`) they are the initial
/// estimates: for `adaptive-tsm` with its defaults, 0 for `m_p` and `I_a`.
///
/// # Safety
/// `controller` must be null or a live handle; `theta` null or `len` writable doubles;
/// `adaptive` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_estimates(
    controller: *const PkmController,
    theta: *mut f64,
    len: usize,
    adaptive: *mut bool,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let c = unsafe { handle::<ControllerValue>(controller, "controller") }?;
        non_null(adaptive, "adaptive")?;
        if len != NPARAM {
            return Err(fail(
                PkmStatus::WrongLength,
                format!("len = {len}: Θ has {NPARAM} parameters (m_p, I_p, I_a, m_a r_Ga)"),
            ));
        }
        let out = unsafe { output(theta, len, "theta") }?;
        let est = match &c.inner {
            AnyController::Three(law) => law.estimates(),
            AnyController::Four(law) => law.estimates(),
        };
        if let Some(th) = est {
            out.copy_from_slice(th.as_slice());
        }
        // SAFETY: checked non-null.
        unsafe { *adaptive = est.is_some() };
        Ok(())
    })
}

/// The configuration name of the controller's law (`"adaptive-tsm"`, …), valid as long as the
/// controller.
///
/// # Safety
/// `controller` must be null or a live handle; `law` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_law(controller: *const PkmController, law: *mut *const c_char) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let c = unsafe { handle::<ControllerValue>(controller, "controller") }?;
        non_null(law, "law")?;
        // SAFETY: checked non-null.
        unsafe { *law = c.law.as_ptr() };
        Ok(())
    })
}

/// The closed-form periodic trajectory T2 of the paper scenarios (`docs/simulation.md`,
/// "Trajectories"): `x = a cos φ, y = b sin φ, z = z0 + c sin 2φ, α = alpha_amp sin φ`,
/// `φ̇ = 2π frequency_hz` after a start-up time warp of `ramp` seconds (velocity and
/// acceleration start at 0). The built-in scenarios use a = b = 0.1, c = 0.025, z0 = −0.55
/// (m), alpha_amp = π/4 (rad), 1 Hz, ramp 2 s.
///
/// # Safety
/// `out` must be null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_trajectory_t2(
    a: f64,
    b: f64,
    c: f64,
    z0: f64,
    alpha_amp: f64,
    frequency_hz: f64,
    ramp: f64,
    out: *mut *mut PkmTrajectory,
) -> PkmStatus {
    guard(|| {
        non_null(out, "out")?;
        checks::finite(
            &[a, b, c, z0, alpha_amp, frequency_hz, ramp],
            "(a, b, c, z0, alpha_amp, frequency_hz, ramp)",
        )
        .map_err(refused)?;
        if frequency_hz <= 0.0 {
            return Err(fail(
                PkmStatus::InvalidArgument,
                format!("invalid value for `frequency_hz`: {frequency_hz} (allowed: a finite value > 0)"),
            ));
        }
        if ramp < 0.0 {
            return Err(fail(
                PkmStatus::InvalidArgument,
                format!("invalid value for `ramp`: {ramp} (allowed: a finite value ≥ 0)"),
            ));
        }
        let inner = T2 {
            a,
            b,
            c,
            z0,
            alpha_amp,
            omega: 2.0 * std::f64::consts::PI * frequency_hz,
            ramp,
        };
        // SAFETY: checked non-null above.
        unsafe { give(out, TrajectoryValue { inner }) };
        Ok(())
    })
}

/// `X(t)`, `Ẋ(t)`, `Ẍ(t)` of a trajectory, `n` = 4 (`(x, y, z, α)`) or 3 (`(x, y, z)`). Each
/// of `x`, `xd`, `xdd` may be null: that output is not wanted, and not written. A time so
/// large that the values are not finite gives `PKM_STATUS_NON_FINITE`, nothing written.
///
/// # Safety
/// `trajectory` must be null or a live handle; `x`, `xd`, `xdd` null or `n` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn pkm_trajectory_sample(
    trajectory: *const PkmTrajectory,
    t: f64,
    n: usize,
    x: *mut f64,
    xd: *mut f64,
    xdd: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let tr = unsafe { handle::<TrajectoryValue>(trajectory, "trajectory") }?;
        checks::finite(&[t], "t").map_err(refused)?;
        if n != 3 && n != 4 {
            return Err(fail(
                PkmStatus::WrongLength,
                format!("n = {n}: a pose has 4 values (x, y, z, α) or 3 (x, y, z)"),
            ));
        }
        let mut values = [0.0; 12];
        if n == 4 {
            let (p, v, a) = Trajectory::<4>::sample(&tr.inner, t);
            values[..4].copy_from_slice(p.as_slice());
            values[4..8].copy_from_slice(v.as_slice());
            values[8..].copy_from_slice(a.as_slice());
        } else {
            let (p, v, a) = Trajectory::<3>::sample(&tr.inner, t);
            values[..3].copy_from_slice(p.as_slice());
            values[4..7].copy_from_slice(v.as_slice());
            values[8..11].copy_from_slice(a.as_slice());
        }
        if !values.iter().all(|v| v.is_finite()) {
            return Err(refused(checks::Refusal::NonFiniteResult { what: "the trajectory" }));
        }
        // SAFETY: the caller's contract, for each non-null output.
        let outs = unsafe { [optional_output(x, n), optional_output(xd, n), optional_output(xdd, n)] };
        for (k, o) in outs.into_iter().enumerate() {
            if let Some(o) = o {
                o.copy_from_slice(&values[4 * k..4 * k + n]);
            }
        }
        Ok(())
    })
}

/// Frees a trajectory (null is ignored; so is a handle already freed or of another kind, with
/// `pkm_last_error()` saying so).
///
/// # Safety
/// `trajectory` must be null or a handle from `pkm_trajectory_t2`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn pkm_trajectory_free(trajectory: *mut PkmTrajectory) {
    // SAFETY: the caller's contract.
    let _ = catch_unwind(|| unsafe { release::<TrajectoryValue>(trajectory, "trajectory") });
}
