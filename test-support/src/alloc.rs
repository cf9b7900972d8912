//! A global allocator that counts, per thread, every allocation it hands out.
//!
//! A test crate installs it once and measures a closure:
//!
//! ```ignore
//! use eha_test_support::{CountingAllocator, count_allocations};
//!
//! #[global_allocator]
//! static GLOBAL: CountingAllocator = CountingAllocator;
//!
//! let (outcome, allocations) = count_allocations(|| run_the_loop());
//! ```
//!
//! `alloc`, `alloc_zeroed` and `realloc` each count one (a `realloc` may move the block: it is
//! an allocation as far as a real-time thread is concerned); `dealloc` is forwarded uncounted.
//! Only the calling thread's allocations are counted, so test threads running in parallel do
//! not disturb each other's figures.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Forwards every call to the system allocator unchanged and counts, per thread, the calls
/// that hand out memory. Install it with `#[global_allocator]`.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the allocator also runs while thread-locals are being torn down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments; counting touches only
// a const-initialised thread-local `Cell`, which never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made by the calling thread since it started (0 when [`CountingAllocator`] is
/// not the global allocator).
pub fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// Runs `f` and returns its result with the number of allocations the calling thread made
/// while it ran (allocations of other threads are not counted). Dropping the result is left to
/// the caller, outside the count.
///
/// Panics when [`CountingAllocator`] is not the global allocator: a count of 0 would then
/// prove nothing.
pub fn count_allocations<R>(f: impl FnOnce() -> R) -> (R, u64) {
    assert_installed();
    let before = allocations();
    let result = f();
    let after = allocations();
    (result, after - before)
}

/// Panics unless allocations on this thread are being counted.
fn assert_installed() {
    let before = allocations();
    drop(std::hint::black_box(Box::new(0u64)));
    assert!(
        allocations() > before,
        "CountingAllocator is not the global allocator of this test crate: add \
         `#[global_allocator] static GLOBAL: eha_test_support::CountingAllocator = \
         eha_test_support::CountingAllocator;`"
    );
}
