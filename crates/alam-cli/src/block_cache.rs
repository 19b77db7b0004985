//! A global-allocator wrapper that keeps freed large blocks for reuse.
//!
//! Every mini-batch of the PPO update allocates the same large activation and gradient
//! buffers (24,576 × 512 floats is 50 MB) and frees them again. An allocator hands blocks that
//! big straight back to the kernel, so each mini-batch pays for fresh pages: a page fault and
//! the kernel zeroing every page (`clear_page_erms`, ~10 % of an update in `perf`). This keeps
//! up to [`BlockCache::CAPACITY`] bytes of freed blocks of at least [`BlockCache::MIN_BLOCK`]
//! bytes and serves a later request of exactly the same size and alignment from them; all
//! other requests pass through to the wrapped allocator.

use std::alloc::{GlobalAlloc, Layout};
use std::sync::Mutex;

const SLOTS: usize = 96;

#[derive(Clone, Copy)]
struct Block {
    ptr: *mut u8,
    size: usize,
    align: usize,
}

struct Slots {
    blocks: [Option<Block>; SLOTS],
    /// Bytes held in `blocks`.
    held: usize,
    /// Insertion counter, to evict the oldest block first.
    age: [u64; SLOTS],
    clock: u64,
}

// SAFETY: the raw pointers are owned blocks that only move between threads under the mutex.
unsafe impl Send for Slots {}

/// Wraps `A`, caching freed blocks of ≥ [`Self::MIN_BLOCK`] bytes for same-size reuse.
pub struct BlockCache<A> {
    inner: A,
    slots: Mutex<Slots>,
}

impl<A> BlockCache<A> {
    /// Smallest block kept (smaller ones are the wrapped allocator's business).
    pub const MIN_BLOCK: usize = 1 << 20;
    /// Most bytes kept at once; past it the oldest block goes back to the wrapped allocator.
    pub const CAPACITY: usize = 3 << 30;

    /// Wraps `inner`.
    pub const fn new(inner: A) -> Self {
        Self { inner, slots: Mutex::new(Slots { blocks: [None; SLOTS], held: 0, age: [0; SLOTS], clock: 0 }) }
    }

    fn take(&self, layout: Layout) -> Option<*mut u8> {
        let mut s = self.slots.lock().unwrap_or_else(|e| e.into_inner());
        let i =
            s.blocks.iter().position(|b| b.is_some_and(|b| b.size == layout.size() && b.align == layout.align()))?;
        let b = s.blocks[i].take()?;
        s.held -= b.size;
        Some(b.ptr)
    }
}

impl<A: GlobalAlloc> BlockCache<A> {
    /// Keeps the freed block `ptr`, first giving the oldest blocks back to `inner` until it
    /// fits; a block larger than the capacity goes straight back.
    ///
    /// # Safety
    /// `ptr` was allocated by `inner` with `layout` and is not used again by the caller.
    unsafe fn keep(&self, ptr: *mut u8, layout: Layout) {
        let free = |b: Block| unsafe { self.inner.dealloc(b.ptr, Layout::from_size_align_unchecked(b.size, b.align)) };
        let block = Block { ptr, size: layout.size(), align: layout.align() };
        if block.size > Self::CAPACITY {
            return free(block);
        }
        // `inner` never calls back into this cache, so freeing under the lock cannot deadlock.
        let mut s = self.slots.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            let free_slot = s.blocks.iter().position(Option::is_none);
            if let Some(i) = free_slot.filter(|_| s.held + block.size <= Self::CAPACITY) {
                s.clock += 1;
                s.age[i] = s.clock;
                s.blocks[i] = Some(block);
                s.held += block.size;
                return;
            }
            let oldest = (0..SLOTS).filter(|&i| s.blocks[i].is_some()).min_by_key(|&i| s.age[i]);
            let Some(b) = oldest.and_then(|i| s.blocks[i].take()) else { return free(block) };
            s.held -= b.size;
            free(b);
        }
    }
}

// SAFETY: every block handed out came from `inner` with the same layout it is freed with;
// cached blocks are owned by the cache alone until handed out again.
unsafe impl<A: GlobalAlloc> GlobalAlloc for BlockCache<A> {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= Self::MIN_BLOCK
            && let Some(p) = self.take(layout)
        {
            return p;
        }
        unsafe { self.inner.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= Self::MIN_BLOCK
            && let Some(p) = self.take(layout)
        {
            unsafe { p.write_bytes(0, layout.size()) };
            return p;
        }
        unsafe { self.inner.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if layout.size() < Self::MIN_BLOCK {
            return unsafe { self.inner.dealloc(ptr, layout) };
        }
        unsafe { self.keep(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if layout.size() < Self::MIN_BLOCK && new_size < Self::MIN_BLOCK {
            return unsafe { self.inner.realloc(ptr, layout, new_size) };
        }
        // SAFETY: the caller guarantees `new_size` with `layout.align()` is a valid layout.
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        let new = unsafe { self.alloc(new_layout) };
        if !new.is_null() {
            unsafe {
                std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                self.dealloc(ptr, layout);
            }
        }
        new
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::alloc::System;

    #[test]
    fn a_freed_large_block_is_reused_zeroed_and_only_for_its_own_size() {
        let cache = BlockCache::new(System);
        let big = Layout::from_size_align(8 << 20, 64).unwrap();
        unsafe {
            let p = cache.alloc(big);
            p.write_bytes(7, big.size());
            cache.dealloc(p, big);
            let other = Layout::from_size_align(4 << 20, 64).unwrap();
            let q = cache.alloc(other);
            assert_ne!(q, p, "a different size must not get the cached block");
            let r = cache.alloc_zeroed(big);
            assert_eq!(r, p, "the same size gets the cached block back");
            assert!(std::slice::from_raw_parts(r, big.size()).iter().all(|&b| b == 0));
            cache.dealloc(q, other);
            cache.dealloc(r, big);
            assert_eq!(cache.slots.lock().unwrap().held, big.size() + other.size());
        }
    }

    #[test]
    fn the_cache_never_holds_more_than_its_capacity() {
        let cache = BlockCache::new(System);
        let block = Layout::from_size_align(BlockCache::<System>::CAPACITY / 2 + 1, 8).unwrap();
        unsafe {
            let a = cache.alloc(block);
            let b = cache.alloc(block);
            cache.dealloc(a, block);
            cache.dealloc(b, block); // evicts `a`
            let s = cache.slots.lock().unwrap();
            assert_eq!(s.held, block.size());
            assert_eq!(s.blocks.iter().flatten().map(|x| x.ptr).collect::<Vec<_>>(), vec![b]);
        }
    }
}
