//! The global allocator of fathom's binaries: it keeps freed tensor-sized blocks for reuse and
//! counts allocations for per-op profiles.
//!
//! A training step frees and re-allocates the same activation and gradient buffers every step. The
//! system allocator hands blocks of a few MiB back to the kernel (`munmap`, or a trim of the heap),
//! so every step page-faults and zeroes them again: on a 2-core machine that was a third of a
//! FastDepth training step's CPU time. [`CachingAllocator`] keeps freed blocks of at least
//! [`MIN_CACHED_BYTES`] in size classes (eight per power of two, so a block is at most 12.5 %
//! larger than asked for) and serves later requests of the same class from them, the way
//! PyTorch's caching allocators do. Smaller blocks go straight to the system allocator.
//!
//! A binary opts in by declaring it (the `fathom` CLI and the examples do):
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: fathom_tensor::memory::CachingAllocator = fathom_tensor::memory::CachingAllocator;
//! ```
//!
//! The cache holds at most [`cache_limit`] bytes (4 GiB unless [`set_cache_limit`] says otherwise;
//! 0 turns caching off); [`release_cache`] returns everything to the system. Without the
//! declaration the cache is unused and [`read`] stays at zero.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::ptr::null_mut;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Blocks smaller than this are not cached.
pub const MIN_CACHED_BYTES: usize = 256 << 10;
const MIN_EXP: u32 = 18; // log2(MIN_CACHED_BYTES)
const MAX_EXP: u32 = 40; // blocks of 1 TiB and more are not cached
const STEPS: usize = 8; // size classes per power of two
const CLASSES: usize = (MAX_EXP - MIN_EXP + 1) as usize * STEPS;
const SLOTS: usize = 64; // cached blocks per class
/// Alignment of every cached block (a cache line; requests for more bypass the cache).
const ALIGN: usize = 64;

static BYTES: AtomicU64 = AtomicU64::new(0);
static COUNT: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);
static LIMIT: AtomicUsize = AtomicUsize::new(4 << 30);

/// Allocations and bytes allocated since the process started (frees are not subtracted).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AllocCount {
    /// Number of allocations (a `realloc` counts as one).
    pub allocations: u64,
    /// Bytes requested by those allocations (a `realloc` counts its new size).
    pub bytes: u64,
}

impl AllocCount {
    /// What was allocated between `earlier` and `self`.
    pub fn since(self, earlier: AllocCount) -> AllocCount {
        AllocCount {
            allocations: self.allocations.saturating_sub(earlier.allocations),
            bytes: self.bytes.saturating_sub(earlier.bytes),
        }
    }
}

/// The counts so far (zero unless [`CachingAllocator`] is the global allocator).
pub fn read() -> AllocCount {
    AllocCount {
        allocations: COUNT.load(Ordering::Relaxed),
        bytes: BYTES.load(Ordering::Relaxed),
    }
}

/// True once [`CachingAllocator`] has served an allocation, i.e. when it is the global allocator.
pub fn is_counting() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// The most bytes the cache holds; freed blocks beyond it go back to the system.
pub fn cache_limit() -> usize {
    LIMIT.load(Ordering::Relaxed)
}

/// Sets [`cache_limit`] (0 turns caching off) and releases cached blocks beyond it.
pub fn set_cache_limit(bytes: usize) {
    LIMIT.store(bytes, Ordering::Relaxed);
    if CACHE.held.load(Ordering::Relaxed) > bytes {
        release_cache();
    }
}

/// Bytes held by the cache right now.
pub fn cached_bytes() -> usize {
    CACHE.held.load(Ordering::Relaxed)
}

/// Returns every cached block to the system allocator.
pub fn release_cache() {
    let _guard = CACHE.lock();
    // SAFETY: the lock is held, so no other thread touches the slots.
    let (slots, counts) = unsafe { (&mut *CACHE.slots.get(), &mut *CACHE.counts.get()) };
    for class in 0..CLASSES {
        let size = class_size(class);
        for p in &mut slots[class][..counts[class] as usize] {
            // SAFETY: every cached pointer was allocated by `System` with this class's layout.
            unsafe { System.dealloc(*p, Layout::from_size_align_unchecked(size, ALIGN)) };
            *p = null_mut();
        }
        CACHE
            .held
            .fetch_sub(size * counts[class] as usize, Ordering::Relaxed);
        counts[class] = 0;
    }
}

/// The size class of a request: `Some((class, class size))` for cacheable sizes.
fn class_of(size: usize) -> Option<(usize, usize)> {
    if !(MIN_CACHED_BYTES..1usize << MAX_EXP).contains(&size) {
        return None;
    }
    let e = usize::BITS - 1 - size.leading_zeros();
    let grain = 1usize << (e - 3);
    let rounded = (size + grain - 1) & !(grain - 1);
    let e = usize::BITS - 1 - rounded.leading_zeros();
    if e > MAX_EXP {
        return None;
    }
    let step = (rounded >> (e - 3)) - STEPS;
    Some(((e - MIN_EXP) as usize * STEPS + step, rounded))
}

fn class_size(class: usize) -> usize {
    let e = MIN_EXP as usize + class / STEPS;
    (STEPS + class % STEPS) << (e - 3)
}

struct Cache {
    locked: AtomicBool,
    held: AtomicUsize,
    slots: UnsafeCell<[[*mut u8; SLOTS]; CLASSES]>,
    counts: UnsafeCell<[u8; CLASSES]>,
}

// SAFETY: `slots` and `counts` are only touched while `locked` is held (see `Cache::lock`).
unsafe impl Sync for Cache {}

static CACHE: Cache = Cache {
    locked: AtomicBool::new(false),
    held: AtomicUsize::new(0),
    slots: UnsafeCell::new([[null_mut(); SLOTS]; CLASSES]),
    counts: UnsafeCell::new([0; CLASSES]),
};

struct Guard;
impl Drop for Guard {
    fn drop(&mut self) {
        CACHE.locked.store(false, Ordering::Release);
    }
}

impl Cache {
    /// A spin lock: it is held for a few instructions and never while allocating.
    fn lock(&self) -> Guard {
        while self
            .locked
            .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            std::hint::spin_loop();
        }
        Guard
    }

    fn pop(&self, class: usize, size: usize) -> *mut u8 {
        let _guard = self.lock();
        // SAFETY: the lock is held.
        let (slots, counts) = unsafe { (&mut *self.slots.get(), &mut *self.counts.get()) };
        let n = counts[class] as usize;
        if n == 0 {
            return null_mut();
        }
        counts[class] -= 1;
        self.held.fetch_sub(size, Ordering::Relaxed);
        std::mem::replace(&mut slots[class][n - 1], null_mut())
    }

    /// Keeps `p` unless the class is full or the limit would be passed; false if it was not kept.
    fn push(&self, class: usize, size: usize, p: *mut u8) -> bool {
        let _guard = self.lock();
        // SAFETY: the lock is held.
        let (slots, counts) = unsafe { (&mut *self.slots.get(), &mut *self.counts.get()) };
        let n = counts[class] as usize;
        if n == SLOTS || self.held.load(Ordering::Relaxed) + size > cache_limit() {
            return false;
        }
        slots[class][n] = p;
        counts[class] += 1;
        self.held.fetch_add(size, Ordering::Relaxed);
        true
    }
}

/// The system allocator with a cache of large freed blocks and allocation counts (module docs).
pub struct CachingAllocator;

#[inline]
fn count(size: usize) {
    COUNT.fetch_add(1, Ordering::Relaxed);
    BYTES.fetch_add(size as u64, Ordering::Relaxed);
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
}

/// The class of a layout the cache serves.
#[inline]
fn cacheable(layout: Layout) -> Option<(usize, usize)> {
    if layout.align() > ALIGN {
        return None;
    }
    class_of(layout.size())
}

impl CachingAllocator {
    /// Allocates from the cache or, failing that, the system; `zeroed` clears the block.
    unsafe fn get(&self, layout: Layout, zeroed: bool) -> *mut u8 {
        count(layout.size());
        let Some((class, size)) = cacheable(layout) else {
            return if zeroed {
                System.alloc_zeroed(layout)
            } else {
                System.alloc(layout)
            };
        };
        let p = CACHE.pop(class, size);
        if !p.is_null() {
            if zeroed {
                p.write_bytes(0, layout.size());
            }
            return p;
        }
        let l = Layout::from_size_align_unchecked(size, ALIGN);
        if zeroed {
            System.alloc_zeroed(l)
        } else {
            System.alloc(l)
        }
    }
}

// SAFETY: blocks of cacheable layouts are always allocated and freed with their class's layout
// (size and alignment are derived from the request alone, so `dealloc` finds the same class as
// `alloc` did); a cached block is handed out to one caller at a time, under the lock; everything
// else is forwarded to `System` unchanged.
unsafe impl GlobalAlloc for CachingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.get(layout, false)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.get(layout, true)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        match cacheable(layout) {
            None => System.dealloc(ptr, layout),
            Some((class, size)) => {
                if !CACHE.push(class, size, ptr) {
                    System.dealloc(ptr, Layout::from_size_align_unchecked(size, ALIGN));
                }
            }
        }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let new_layout = Layout::from_size_align_unchecked(new_size, layout.align());
        match (cacheable(layout), cacheable(new_layout)) {
            (None, None) => {
                count(new_size);
                System.realloc(ptr, layout, new_size)
            }
            (Some((a, _)), Some((b, _))) if a == b => {
                count(new_size);
                ptr
            }
            _ => {
                let p = self.get(new_layout, false);
                if !p.is_null() {
                    std::ptr::copy_nonoverlapping(ptr, p, layout.size().min(new_size));
                    self.dealloc(ptr, layout);
                }
                p
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_classes_cover_every_size_with_at_most_an_eighth_more() {
        let mut last = 0;
        for size in (MIN_CACHED_BYTES..MIN_CACHED_BYTES * 40).step_by(4093) {
            let (class, rounded) = class_of(size).unwrap();
            assert!(
                rounded >= size && rounded - size <= size / 8,
                "{size} → {rounded}"
            );
            assert_eq!(class_size(class), rounded);
            assert!(class >= last, "classes grow with the size");
            last = class;
        }
        assert_eq!(class_of(MIN_CACHED_BYTES - 1), None);
        assert_eq!(class_of(MIN_CACHED_BYTES), Some((0, MIN_CACHED_BYTES)));
        // A size just above a power of two rounds within its octave; one just below, to it.
        assert_eq!(class_of((1 << 20) + 1).unwrap().1, (1 << 20) + (1 << 17));
        assert_eq!(class_of((1 << 20) - 1).unwrap().1, 1 << 20);
    }

    /// One test, because the cache is process-wide: allocations go through the allocator's methods
    /// directly (the test binary's global allocator is the system's).
    #[test]
    fn freed_blocks_are_reused_zeroed_on_request_and_bounded_by_the_limit() {
        let a = CachingAllocator;
        let l = Layout::from_size_align(3 << 20, 4).unwrap();
        unsafe {
            release_cache();
            let p = a.alloc(l);
            assert_eq!(p as usize % ALIGN, 0);
            p.write_bytes(7, l.size());
            a.dealloc(p, l);
            assert_eq!(cached_bytes(), class_of(l.size()).unwrap().1);
            // The same class comes back as the same block, cleared when asked to be.
            let l2 = Layout::from_size_align(l.size() - 1000, 4).unwrap();
            let q = a.alloc_zeroed(l2);
            assert_eq!(q, p);
            assert_eq!(cached_bytes(), 0);
            assert!(std::slice::from_raw_parts(q, l2.size())
                .iter()
                .all(|&b| b == 0));
            // Growing within the class keeps the block and its contents.
            q.write_bytes(5, 16);
            let r = a.realloc(q, l2, l.size());
            assert_eq!(r, q);
            // Growing past it moves the contents to a larger block.
            let big = a.realloc(r, l, 8 << 20);
            assert_eq!(std::slice::from_raw_parts(big, 16), &[5; 16]);
            a.dealloc(big, Layout::from_size_align(8 << 20, 4).unwrap());
            assert!(cached_bytes() >= 8 << 20);
            // Beyond the limit, freed blocks go back to the system.
            set_cache_limit(1 << 20);
            assert_eq!(cached_bytes(), 0);
            let s = a.alloc(l);
            a.dealloc(s, l);
            assert_eq!(cached_bytes(), 0);
            set_cache_limit(4 << 30);
            // Small and over-aligned requests bypass the cache.
            let small = Layout::from_size_align(1024, 8).unwrap();
            let t = a.alloc(small);
            a.dealloc(t, small);
            let aligned = Layout::from_size_align(1 << 20, 4096).unwrap();
            let u = a.alloc(aligned);
            assert_eq!(u as usize % 4096, 0);
            a.dealloc(u, aligned);
            assert_eq!(cached_bytes(), 0);
        }
    }
}
