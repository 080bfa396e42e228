//! Reading the thread's scheduler times is on the service's planning path, which allocates
//! nothing in the steady state: so neither may this.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a plain thread-local cell.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn reading_the_threads_times_allocates_nothing() {
    let readable = transport::sched::ThreadTimes::now().is_some();
    let before = COUNT.with(|c| c.get());
    let mut read = 0;
    for _ in 0..100 {
        read += usize::from(transport::sched::ThreadTimes::now().is_some());
    }
    assert_eq!(COUNT.with(|c| c.get()) - before, 0, "allocations in 100 reads ({read} of them read)");
    // The check means something only where the times can be read (Linux with schedstat).
    assert_eq!(read, if readable { 100 } else { 0 });
    assert!(readable || !cfg!(target_os = "linux") || !std::path::Path::new("/proc/thread-self/schedstat").exists());
}
