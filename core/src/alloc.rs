//! A global allocator that starts every buffer of a few cache lines or more on a cache line.
//!
//! The kernels' vector loads are 64 bytes wide on AVX-512; glibc's malloc aligns to 16, so
//! nearly every load of a matrix column or a stage vector straddles two cache lines. Measured
//! on the whitened (64, 8) gradient step (docs/benchmarks.md): 1.44 ms with malloc's
//! alignment, 1.21 ms with 64. nalgebra's matrices own plain `Vec`s, so the allocator is the
//! one place that aligns all of them. Results do not depend on it: every code path reads the
//! same entries in the same order whatever the addresses; only the speed does.
//!
//! A binary that runs the solver's hot loops installs it:
//! `#[global_allocator] static ALLOC: timeless_core::alloc::CacheLineAlloc = timeless_core::alloc::CacheLineAlloc;`

use std::alloc::{GlobalAlloc, Layout, System};

/// The cache line the allocations are aligned to.
pub const CACHE_LINE: usize = 64;

/// Allocations this large or larger start on a cache line; smaller ones (messages, strings,
/// small vectors) keep malloc's cheaper path and tighter packing.
pub const ALIGNED_FROM: usize = 4 * CACHE_LINE;

/// [`System`], with allocations of [`ALIGNED_FROM`] bytes or more aligned to [`CACHE_LINE`].
#[derive(Debug, Default, Clone, Copy)]
pub struct CacheLineAlloc;

/// The layout `layout` is served with: a pure function of it, so `dealloc` and `realloc` see
/// what `alloc` used.
fn served(layout: Layout) -> Layout {
    if layout.size() >= ALIGNED_FROM && layout.align() < CACHE_LINE {
        // A cache line is a power of two no larger than isize::MAX: align_to cannot fail.
        layout.align_to(CACHE_LINE).unwrap_or(layout)
    } else {
        layout
    }
}

// SAFETY: every call goes to `System` with a layout of the same size and an alignment at least
// the requested one; `dealloc` and `realloc` recompute the layout `alloc` served.
unsafe impl GlobalAlloc for CacheLineAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        unsafe { System.alloc(served(layout)) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        unsafe { System.alloc_zeroed(served(layout)) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, served(layout)) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let (old, new) = (served(layout), served(Layout::from_size_align(new_size, layout.align()).unwrap_or(layout)));
        if old.align() == new.align() {
            return unsafe { System.realloc(ptr, old, new_size) };
        }
        // The alignment changes with the size (a vector growing past ALIGNED_FROM): move it.
        let moved = unsafe { System.alloc(new) };
        if !moved.is_null() {
            unsafe {
                std::ptr::copy_nonoverlapping(ptr, moved, layout.size().min(new_size));
                System.dealloc(ptr, old);
            }
        }
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_blocks_start_on_a_cache_line_and_keep_their_bytes_through_realloc() {
        let a = CacheLineAlloc;
        for size in [8usize, 100, ALIGNED_FROM - 8, ALIGNED_FROM, 4160, 1 << 20] {
            let layout = Layout::from_size_align(size, 8).unwrap();
            // SAFETY: the layout has a nonzero size; every pointer is freed with its layout.
            unsafe {
                let p = a.alloc(layout);
                assert!(!p.is_null());
                if size >= ALIGNED_FROM {
                    assert_eq!(p as usize % CACHE_LINE, 0, "size {size}");
                }
                for i in 0..size {
                    *p.add(i) = (i % 251) as u8;
                }
                // Grow across the threshold, then shrink below it again.
                let grown = a.realloc(p, layout, size * 3 + ALIGNED_FROM);
                assert_eq!(grown as usize % CACHE_LINE, 0, "grown from {size}");
                assert!((0..size).all(|i| *grown.add(i) == (i % 251) as u8), "bytes kept growing from {size}");
                let big = Layout::from_size_align(size * 3 + ALIGNED_FROM, 8).unwrap();
                let shrunk = a.realloc(grown, big, 16);
                assert!((0..16.min(size)).all(|i| *shrunk.add(i) == (i % 251) as u8), "bytes kept shrinking");
                a.dealloc(shrunk, Layout::from_size_align(16, 8).unwrap());
            }
        }
    }
}
