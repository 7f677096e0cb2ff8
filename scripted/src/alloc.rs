//! Allocator tuning for processes that use mimalloc as their global
//! allocator (the Python extension, the profiling examples).
//!
//! Every capture allocates and frees ~20 MB (the frame, its cloud, the
//! organized cloud and its normals). With the bundled mimalloc's (v3)
//! defaults the freed arena memory goes back to the kernel (arena purge
//! delay = purge delay 1 s x multiplier 1) and comes back as zeroed huge
//! pages: 5,000-8,000 page faults per V1 bin and about 6 % of its wall
//! time (`clear_page_erms` in the issue 13 profile). A multiplier of
//! [`ARENA_PURGE_MULT`] (10 s) keeps it mapped between captures: ~250
//! faults per bin (`perf stat -e page-faults` on `examples/profile_v1
//! --seed 0`; 2 gave 1,700). Memory a process stops using still goes back
//! 10 s later.

/// `mi_option_arena_purge_mult` in the bundled mimalloc v3's `mi_option_t` (the
/// libmimalloc-sys version pinned in Cargo.lock does not export it).
const MI_OPTION_ARENA_PURGE_MULT: libmimalloc_sys::mi_option_t = 24;

/// The arena purge delay as a multiple of the purge delay (the bundled
/// mimalloc's default is 1).
pub const ARENA_PURGE_MULT: i64 = 10;

/// Set mimalloc's arena purge multiplier to [`ARENA_PURGE_MULT`]. Only
/// writes an option of the bundled mimalloc, so it is harmless in a
/// process whose global allocator is another.
pub fn retain_freed_memory() {
    // SAFETY: mi_option_set only writes mimalloc's option table; any
    // non-negative multiplier is valid.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_ARENA_PURGE_MULT, ARENA_PURGE_MULT as _) };
}

#[cfg(test)]
mod tests {
    fn get(option: libmimalloc_sys::mi_option_t) -> i64 {
        // SAFETY: reads mimalloc's option table.
        unsafe { libmimalloc_sys::mi_option_get(option) as i64 }
    }

    #[test]
    fn sets_the_arena_purge_multiplier() {
        // the option table is laid out as counted: its neighbours hold
        // their v3 defaults (purge_delay 1000 ms, arena_reserve 1 GiB in KiB)
        assert_eq!(get(15), 1000, "mi_option_purge_delay");
        assert_eq!(
            get(super::MI_OPTION_ARENA_PURGE_MULT - 1),
            1 << 20,
            "mi_option_arena_reserve"
        );
        let before = get(super::MI_OPTION_ARENA_PURGE_MULT);
        assert!(before == 1 || before == super::ARENA_PURGE_MULT, "{before}");
        super::retain_freed_memory();
        assert_eq!(
            get(super::MI_OPTION_ARENA_PURGE_MULT),
            super::ARENA_PURGE_MULT
        );
    }
}
