//! A global allocator for the large per-node and per-pair arrays: the system allocator,
//! with every allocation of at least [`LARGE`] bytes marked for transparent huge pages
//! (`madvise(MADV_HUGEPAGE)`, Linux; elsewhere the system allocator unchanged).
//!
//! The arrays of one call at 10⁶ nodes (the sorted points, the pair list, the sums, the
//! results) take a few hundred MB of fresh memory, mapped and freed at every call. In
//! 4 kB pages that is some 10⁵ page faults per call, which measured up to a third of the
//! time of ∇*1 from positions on this kind of (virtual) machine; in 2 MB pages it is a
//! few hundred. Where the system has transparent huge pages off (`never`) the advice is
//! ignored. The binary that links the core chooses it: `#[global_allocator] static
//! ALLOC: compatcloud_core::alloc::HugePages = compatcloud_core::alloc::HugePages;`.

use std::alloc::{GlobalAlloc, Layout, System};

/// Allocations from this size on get the huge-page advice (bytes).
pub const LARGE: usize = 4 << 20;

/// The huge page size the advice is aligned to (bytes; 2 MB on x86-64 and aarch64).
const HUGE_PAGE: usize = 2 << 20;

/// The system allocator with the huge-page advice on large allocations.
pub struct HugePages;

/// Advises the whole huge pages inside `size` bytes at `ptr` (large blocks only).
#[inline]
fn advise(ptr: *mut u8, size: usize) {
    #[cfg(target_os = "linux")]
    if size >= LARGE && !ptr.is_null() {
        let start = (ptr as usize).next_multiple_of(HUGE_PAGE);
        let end = (ptr as usize + size) / HUGE_PAGE * HUGE_PAGE;
        if end > start {
            // SAFETY: the range lies inside the block just allocated; the advice changes
            // how its pages are backed, never their contents (the result is ignored: an
            // unsupported advice leaves the block as it is).
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (ptr, size);
}

// SAFETY: every call is forwarded to the system allocator with the same arguments; the
// advice does not change the blocks' addresses, sizes or contents.
unsafe impl GlobalAlloc for HugePages {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let ptr = unsafe { System.alloc(layout) };
        advise(ptr, layout.size());
        ptr
    }
    #[inline]
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let ptr = unsafe { System.alloc_zeroed(layout) };
        advise(ptr, layout.size());
        ptr
    }
    #[inline]
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    #[inline]
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let ptr = unsafe { System.realloc(ptr, layout, new_size) };
        advise(ptr, new_size);
        ptr
    }
}
