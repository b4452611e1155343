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
///
/// An aligned block is a malloc'd block one cache line longer, the caller's part starting at
/// the first cache line past 8 bytes in, the distance stored in those 8 bytes. glibc's own
/// aligned allocation took 90–180 ns per allocation and free against malloc's 15–45, and a
/// (64, 8) policy step makes some forty.
#[derive(Debug, Default, Clone, Copy)]
pub struct CacheLineAlloc;

/// Whether `layout` is served cache-line aligned by this allocator (a pure function of it, so
/// `dealloc` and `realloc` see what `alloc` did). Layouts that ask for more than malloc's 16
/// bytes of alignment go to [`System`] as they are.
fn aligned_here(layout: Layout) -> bool {
    layout.size() >= ALIGNED_FROM && layout.align() <= 16
}

/// The malloc'd block behind an aligned allocation of `size` bytes.
fn outer(size: usize) -> Option<Layout> {
    Layout::from_size_align(size.checked_add(CACHE_LINE)?, 16).ok()
}

/// The caller's part of the block at `base` (16-aligned): the first cache line at least 16
/// bytes in, its distance from `base` written just before it.
///
/// # Safety
/// `base` must be 16-aligned and start a block of at least `size + CACHE_LINE` bytes.
unsafe fn inner(base: *mut u8) -> *mut u8 {
    let gap = CACHE_LINE - (base as usize % CACHE_LINE);
    let gap = if gap < 16 { gap + CACHE_LINE } else { gap };
    // SAFETY: 16 <= gap <= CACHE_LINE, so both the pointer and the 8 bytes before it are in the block.
    unsafe {
        let ptr = base.add(gap);
        ptr.sub(8).cast::<usize>().write_unaligned(gap);
        ptr
    }
}

/// The block start of an aligned allocation at `ptr`.
///
/// # Safety
/// `ptr` must come from [`inner`].
unsafe fn base_of(ptr: *mut u8) -> *mut u8 {
    // SAFETY: `inner` wrote the distance just before `ptr`, inside the block.
    unsafe { ptr.sub(ptr.sub(8).cast::<usize>().read_unaligned()) }
}

/// `layout` from `system` (plain or zeroed): as it is, or inside a block one line longer.
///
/// # Safety
/// As [`GlobalAlloc::alloc`]; `system` must be one of [`System`]'s allocations.
unsafe fn allocate(layout: Layout, system: impl FnOnce(Layout) -> *mut u8) -> *mut u8 {
    if !aligned_here(layout) {
        return system(layout);
    }
    let Some(block) = outer(layout.size()) else { return std::ptr::null_mut() };
    let base = system(block);
    if base.is_null() {
        return base;
    }
    // SAFETY: `base` is a 16-aligned block of `size + CACHE_LINE` bytes.
    unsafe { inner(base) }
}

// SAFETY: unaligned layouts go to `System` unchanged. An aligned one is a `System` block of
// `outer(size)`, freed and resized with that layout from the start `base_of` recovers; the
// caller's `size` bytes lie inside it, on a cache line.
unsafe impl GlobalAlloc for CacheLineAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        unsafe { allocate(layout, |l| System.alloc(l)) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        unsafe { allocate(layout, |l| System.alloc_zeroed(l)) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if !aligned_here(layout) {
            return unsafe { System.dealloc(ptr, layout) };
        }
        if let Some(block) = outer(layout.size()) {
            unsafe { System.dealloc(base_of(ptr), block) }
        }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let Ok(new_layout) = Layout::from_size_align(new_size, layout.align()) else { return std::ptr::null_mut() };
        match (aligned_here(layout), aligned_here(new_layout)) {
            (false, false) => unsafe { System.realloc(ptr, layout, new_size) },
            (true, true) => {
                let (Some(old_block), Some(new_block)) = (outer(layout.size()), outer(new_size)) else {
                    return std::ptr::null_mut();
                };
                unsafe {
                    let base = base_of(ptr);
                    let old_gap = ptr as usize - base as usize;
                    let moved = System.realloc(base, old_block, new_block.size());
                    if moved.is_null() {
                        return moved;
                    }
                    // The block may move to an address with another distance to a cache line.
                    let gap = CACHE_LINE - (moved as usize % CACHE_LINE);
                    let gap = if gap < 16 { gap + CACHE_LINE } else { gap };
                    if gap != old_gap {
                        std::ptr::copy(moved.add(old_gap), moved.add(gap), layout.size().min(new_size));
                    }
                    inner(moved)
                }
            }
            // The alignment changes with the size (a vector growing past ALIGNED_FROM): move it.
            _ => unsafe {
                let moved = self.alloc(new_layout);
                if !moved.is_null() {
                    std::ptr::copy_nonoverlapping(ptr, moved, layout.size().min(new_size));
                    self.dealloc(ptr, layout);
                }
                moved
            },
        }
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
