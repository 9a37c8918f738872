//! The process: standard output that survives a closed pipe, the interrupt handling (Ctrl-C,
//! SIGTERM) and the stop flag the runs watch.

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;

#[allow(clippy::wildcard_imports)]
use crate::*;

pub(crate) static STDOUT_CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Writes a line to stdout; a closed pipe is not an error of the command (see `out!`).
pub(crate) fn write_stdout(line: &str) {
    use std::io::Write;
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut o = std::io::stdout().lock();
    if let Err(e) = writeln!(o, "{line}") {
        STDOUT_CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("warning: writing to stdout: {e}");
        }
    }
}

pub(crate) fn unix_time() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

pub(crate) fn sim_err(e: pkm_sim::run::SimError) -> CliError {
    if e.is_input() {
        CliError::Input(e.to_string())
    } else {
        CliError::Failed(e.to_string())
    }
}

/// Where the process stands with Ctrl-C, SIGTERM and SIGHUP (one state, so that the signal
/// handler and the command never disagree about who handles an interrupt).
pub(crate) static INTERRUPT_STATE: AtomicU8 = AtomicU8::new(IMMEDIATE);
/// No command takes interrupts cooperatively (start-up, or a command without a stop flag): an
/// interrupt ends the process at once with code 130; nothing has been written yet.
pub(crate) const IMMEDIATE: u8 = 0;
/// The command watches [`stop_flag`]: the first interrupt sets it.
pub(crate) const COOPERATIVE: u8 = 1;
/// The first interrupt arrived: the runs are stopping and writing what they recorded; a second
/// one ends the process at once.
pub(crate) const STOPPING: u8 = 2;
/// The handler is ending the process.
pub(crate) const EXITING: u8 = 3;

/// The stop flag the cooperative commands hand to their runs.
pub(crate) fn stop_flag_cell() -> &'static Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicBool::new(false)))
}

/// Installs the interrupt handler: the first thing `main` does, before any work, so that no
/// interrupt finds the process without it. Until a command asks for [`stop_flag`] an interrupt
/// exits at once with code 130 (nothing has been written: the commands that write a run
/// directory take the flag before they make it).
pub(crate) fn install_interrupt_handler() {
    let installed = ctrlc::set_handler(move || loop {
        match INTERRUPT_STATE.load(Ordering::SeqCst) {
            COOPERATIVE => {
                if INTERRUPT_STATE
                    .compare_exchange(COOPERATIVE, STOPPING, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
                {
                    stop_flag_cell().store(true, Ordering::SeqCst);
                    eprintln!("\ninterrupted: stopping the runs and writing what they recorded (interrupt again to quit at once)");
                    return;
                }
            }
            IMMEDIATE => {
                if INTERRUPT_STATE
                    .compare_exchange(IMMEDIATE, EXITING, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
                {
                    eprintln!("\ninterrupted");
                    std::process::exit(130);
                }
            }
            STOPPING => {
                INTERRUPT_STATE.store(EXITING, Ordering::SeqCst);
                eprintln!("\nstopped at once (second interrupt): the runs' outputs may be incomplete");
                std::process::exit(130);
            }
            _ => return,
        }
    });
    if let Err(e) = installed {
        eprintln!("warning: Ctrl-C will not stop the runs cleanly: {e}");
    }
    unblock_interrupts();
}

/// Unblocks SIGINT, SIGTERM and SIGHUP in the main thread, now that the handler is in place: a
/// parent that starts `pkm` with them blocked (a supervisor closing the start-up window, or
/// the tests) has an interrupt sent at any moment since the exec delivered here, to the
/// handler, instead of the default action. Threads started from now on inherit the mask.
#[cfg(unix)]
#[allow(unsafe_code)]
pub(crate) fn unblock_interrupts() {
    // SAFETY: `set` is initialised by sigemptyset before sigaddset and pthread_sigmask read
    // it; the old-mask pointer may be null. These calls only change this thread's signal mask.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&mut set, sig);
        }
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
    }
}

#[cfg(not(unix))]
pub(crate) fn unblock_interrupts() {}

/// The stop flag of `simulate`, `reproduce`, `sweep` and `tune`: from this call on, the first
/// Ctrl-C or SIGTERM asks the runs to stop (they end within a fraction of a second and their
/// outputs are written); a second one quits at once. An interrupt that arrived before the call
/// has already ended the process (or is ending it: then this call does not return).
pub(crate) fn stop_flag() -> Arc<AtomicBool> {
    if INTERRUPT_STATE
        .compare_exchange(IMMEDIATE, COOPERATIVE, Ordering::SeqCst, Ordering::SeqCst)
        .is_err()
        && INTERRUPT_STATE.load(Ordering::SeqCst) == EXITING
    {
        // the handler is calling exit(130)
        loop {
            std::thread::park();
        }
    }
    stop_flag_cell().clone()
}

/// True once an interrupt asked the runs to stop.
pub(crate) fn interrupted() -> bool {
    stop_flag_cell().load(Ordering::SeqCst)
}

/// The error of an interrupt that came before anything was written.
pub(crate) fn interrupted_before_start() -> CliError {
    CliError::Interrupted("interrupted before any run started: nothing was written".into())
}
