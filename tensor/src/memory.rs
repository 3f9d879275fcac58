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
//! When a request's own class has no free block, a cached block of one of the next [`BORROW`]
//! classes (at most twice the size) is lent to it before the system is asked for a new one.
//! Without that, blocks freed early in a step (forward temporaries) sat in their classes while
//! later parts of the step (the backward's gradients) allocated new blocks of other sizes, and
//! the resident set of UwDepth's training step grew by a fifth over its live bytes.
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
/// Bytes in front of every block of a cacheable size, holding its size class: a block lent to a
/// request of a smaller class (see [`BORROW`]) goes back to its own class when freed.
const HEADER: usize = ALIGN;
/// How many classes above its own a request may borrow a cached block from when its own class
/// has none (one octave: a block at most twice the size asked for).
const BORROW: usize = STEPS;

static BYTES: AtomicU64 = AtomicU64::new(0);
static COUNT: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);
static LIMIT: AtomicUsize = AtomicUsize::new(4 << 30);
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK_LIVE: AtomicUsize = AtomicUsize::new(0);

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

/// Bytes requested and not yet freed right now (zero unless [`CachingAllocator`] is the global
/// allocator). Unlike the resident set it leaves out the cache and size-class rounding.
pub fn live_bytes() -> usize {
    LIVE.load(Ordering::Relaxed)
}

/// The most [`live_bytes`] since the process started or the last [`reset_peak_live`].
pub fn peak_live_bytes() -> usize {
    PEAK_LIVE.load(Ordering::Relaxed)
}

/// Starts a new [`peak_live_bytes`] window at the current live bytes.
pub fn reset_peak_live() {
    PEAK_LIVE.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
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
            // SAFETY: every cached pointer is a block of this class (`system_block`).
            unsafe { free_block(*p, class) };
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

    /// A cached block of `class` or, failing that, of the smallest of the next [`BORROW`]
    /// classes that has one; null when none has.
    fn pop(&self, class: usize) -> *mut u8 {
        let _guard = self.lock();
        // SAFETY: the lock is held.
        let (slots, counts) = unsafe { (&mut *self.slots.get(), &mut *self.counts.get()) };
        let last = (class + BORROW).min(CLASSES - 1);
        let Some(c) = (class..=last).find(|&c| counts[c] > 0) else {
            return null_mut();
        };
        counts[c] -= 1;
        self.held.fetch_sub(class_size(c), Ordering::Relaxed);
        std::mem::replace(&mut slots[c][counts[c] as usize], null_mut())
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

/// The system-allocator layout of a block of `class`, header included.
fn block_layout(class: usize) -> Layout {
    // SAFETY: ALIGN is a power of two and class sizes stay far below `isize::MAX`.
    unsafe { Layout::from_size_align_unchecked(class_size(class) + HEADER, ALIGN) }
}

/// A new block of `class` from the system, its class written in the header; null on failure.
///
/// # Safety
/// As `GlobalAlloc::alloc`.
unsafe fn system_block(class: usize, zeroed: bool) -> *mut u8 {
    let base = if zeroed {
        System.alloc_zeroed(block_layout(class))
    } else {
        System.alloc(block_layout(class))
    };
    if base.is_null() {
        return base;
    }
    base.cast::<usize>().write(class);
    base.add(HEADER)
}

/// The class of a block made by [`system_block`].
///
/// # Safety
/// `p` must come from [`system_block`] and not have been freed.
unsafe fn block_class(p: *mut u8) -> usize {
    p.sub(HEADER).cast::<usize>().read()
}

/// Returns a block of `class` made by [`system_block`] to the system.
///
/// # Safety
/// `p` must come from [`system_block`] with this `class`, and is dangling afterwards.
unsafe fn free_block(p: *mut u8, class: usize) {
    System.dealloc(p.sub(HEADER), block_layout(class));
}

/// The system allocator with a cache of large freed blocks and allocation counts (module docs).
pub struct CachingAllocator;

/// Counts an allocation of `size` bytes (live from now on).
#[inline]
fn count(size: usize) {
    COUNT.fetch_add(1, Ordering::Relaxed);
    BYTES.fetch_add(size as u64, Ordering::Relaxed);
    let live = LIVE.fetch_add(size, Ordering::Relaxed) + size;
    PEAK_LIVE.fetch_max(live, Ordering::Relaxed);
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
        let Some((class, _)) = cacheable(layout) else {
            return if zeroed {
                System.alloc_zeroed(layout)
            } else {
                System.alloc(layout)
            };
        };
        let p = CACHE.pop(class);
        if !p.is_null() {
            if zeroed {
                p.write_bytes(0, layout.size());
            }
            return p;
        }
        system_block(class, zeroed)
    }
}

// SAFETY: a request of a cacheable layout always gets a block made by `system_block` (new or
// cached), whose header records its class, and `dealloc`, seeing the same layout, knows to read
// it: blocks go back to the system with the layout they were made with. A block is at least as
// large as the request it serves (its class is the request's or larger); a cached block is handed
// out to one caller at a time, under the lock; every other layout is forwarded to `System`.
unsafe impl GlobalAlloc for CachingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.get(layout, false)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.get(layout, true)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        if cacheable(layout).is_none() {
            return System.dealloc(ptr, layout);
        }
        let class = block_class(ptr);
        if !CACHE.push(class, class_size(class), ptr) {
            free_block(ptr, class);
        }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let new_layout = Layout::from_size_align_unchecked(new_size, layout.align());
        match (cacheable(layout), cacheable(new_layout)) {
            (None, None) => {
                LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
                count(new_size);
                System.realloc(ptr, layout, new_size)
            }
            // The block holds the new size and is not more than twice as large as it needs.
            (Some(_), Some((b, _))) if (b..=b + BORROW).contains(&block_class(ptr)) => {
                LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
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
            // A request whose class is empty borrows a cached block up to twice its size, which
            // goes back to its own class when freed; a block more than twice as large is not lent.
            release_cache();
            let big = Layout::from_size_align(6 << 20, 8).unwrap();
            let (big_class, big_size) = class_of(big.size()).unwrap();
            let b = a.alloc(big);
            a.dealloc(b, big);
            assert_eq!(cached_bytes(), big_size);
            let half = Layout::from_size_align((3 << 20) + 1, 8).unwrap();
            assert!(class_of(half.size()).unwrap().0 + BORROW >= big_class);
            let lent = a.alloc(half);
            assert_eq!(lent, b, "the cached 6 MiB block serves a 3 MiB request");
            assert_eq!(cached_bytes(), 0);
            lent.write_bytes(3, half.size());
            a.dealloc(lent, half);
            assert_eq!(cached_bytes(), big_size, "back in its own class");
            let small = Layout::from_size_align(2 << 20, 8).unwrap();
            assert!(class_of(small.size()).unwrap().0 + BORROW < big_class);
            let fresh = a.alloc(small);
            assert_ne!(
                fresh, b,
                "a block over twice the size asked for stays cached"
            );
            assert_eq!(cached_bytes(), big_size);
            a.dealloc(fresh, small);
            release_cache();
            assert_eq!(cached_bytes(), 0);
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
