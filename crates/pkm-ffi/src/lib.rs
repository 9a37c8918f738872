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
//! | `pkm_robot_builtin`, `pkm_robot_from_toml` | [`AnyRobot::builtin`]; a [`RobotDescription`](pkm_model::RobotDescription) from its TOML (as `pkm_sim::robot_file::parse` reads it) + [`AnyRobot::from_description`] |
//! | `pkm_robot_ik`, `pkm_robot_fk`, `pkm_robot_inverse_models`, `pkm_robot_regressor` | [`Robot::ik`](pkm_model::Robot::ik), [`Robot::fk`](pkm_model::Robot::fk) / [`Robot::fk_cold`](pkm_model::Robot::fk_cold), [`Robot::inverse_models`](pkm_model::Robot::inverse_models), [`Robot::regressor`](pkm_model::Robot::regressor) |
//! | `pkm_controller_new` | a `[controllers.*]` table of a scenario parsed as [`ControllerConfig`], then [`pkm_control::build`] |
//! | `pkm_controller_step`, `_reset`, `_estimates` | [`Controller::step`], [`Controller::reset`], [`Controller::estimates`] |
//! | `pkm_trajectory_t2`, `pkm_trajectory_sample` | [`pkm_traj::trajectory::T2`] and [`pkm_traj::trajectory::Trajectory::sample`] |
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

use pkm_control::{ControlError, Controller, ControllerConfig};
use pkm_model::AnyRobot;
use pkm_traj::trajectory::T2;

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

mod controller;
mod robot;
mod trajectory;

pub use controller::*;
pub use robot::*;
pub use trajectory::*;
