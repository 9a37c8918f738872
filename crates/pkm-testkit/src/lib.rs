//! # pkm-testkit
//!
//! Test support shared by the pkm crates: [`markdown::check_tables`], which parses generated
//! Markdown and checks every table's cell counts, and [`CountingAllocator`], a global allocator that
//! forwards to the system allocator and counts the allocations of the current thread while
//! [`allocations`] measures a closure. The hot paths of pkm (a model evaluation, a controller
//! step, a simulated control period) are proved allocation-free with it.
//!
//! Counting is per thread (a `const`-initialized thread-local, which needs neither an
//! allocation nor a destructor) and only while the measuring thread has switched it on, so the
//! test harness and other test threads cannot disturb a count.
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;
//!
//! assert!(pkm_testkit::allocations(|| drop(vec![1u8; 16])) > 0);
//! assert_eq!(pkm_testkit::allocations(|| { let _ = 1 + 1; }), 0);
//! ```
#![deny(missing_docs)]
// A global allocator is `unsafe` by nature: this crate is the one place it is written.
#![allow(unsafe_code)]

pub mod markdown;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Forwards to [`System`] and counts this thread's allocations while [`allocations`] runs.
pub struct CountingAllocator;

thread_local! {
    static ENABLED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: the allocator may run while thread-locals are being torn down.
    let _ = ENABLED.try_with(|e| {
        if e.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to `System`, which upholds the `GlobalAlloc`
// contract; the counting touches only `const` thread-locals and never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Number of allocations (including reallocations) this thread makes while running `f`.
/// Meaningful only in a test binary whose `#[global_allocator]` is [`CountingAllocator`].
pub fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ENABLED.with(|e| e.set(true));
    f();
    ENABLED.with(|e| e.set(false));
    COUNT.with(|c| c.get())
}
