//! Memory allocator settings of a process whose working set is rebuilt every iteration.
//!
//! The learner of the depth service allocates and frees the same few hundred MB of tensors in
//! every learning step (activations of 8 images, their gradients). With glibc's defaults
//! large blocks get their own `mmap`, freed heap tops go back to the kernel
//! (`M_TRIM_THRESHOLD`) and wholly free sub-heaps of a thread's arena are unmapped, so each
//! step page-faulted its working set back in, the kernel zeroing every page: 16 % of the depth
//! service's CPU was kernel time (`perf record -p <depth pid>` on a learner-paced run), and
//! the learner thread faulted 66 000 pages (260 MB) per step. [`retain_freed_memory`] keeps
//! freed blocks in the heap for reuse instead (4 700 faults per step); the resident size stays
//! at the step's peak, which it reaches every step anyway.

/// Largest block served from the heap (glibc's ceiling for `M_MMAP_THRESHOLD` on 64-bit,
/// `4 MiB · sizeof(long)`); the largest training tensor (64 × 112 × 112 f32 for 8 images,
/// 25.7 MB) is below it.
pub const MMAP_THRESHOLD: usize = 32 << 20;

/// Free memory at the top of a heap kept before any of it is returned to the kernel.
pub const TRIM_THRESHOLD: usize = 1 << 30;

/// Extra memory a heap grows by, and keeps when trimmed: one whole sub-heap of a thread's
/// arena (`HEAP_MAX_SIZE`, 64 MiB on 64-bit). The learner's tensors live in a non-main arena
/// made of 64 MiB sub-heaps, and glibc (2.36 here) unmaps a sub-heap that became entirely
/// free whenever the one below it has `M_TOP_PAD` to spare, whatever `M_TRIM_THRESHOLD` says.
/// Measured on the learner thread (learner-paced lockstep, 7-Scenes, first 21-23 steps): with
/// the two thresholds alone 66 000 minor faults and 23.5 ticks of system time per step, with
/// this pad too 4 700 faults and 1.6 ticks; user + system time per step 128 -> 98 ticks.
pub const TOP_PAD: usize = 64 << 20;

/// What [`retain_freed_memory`] could apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AllocTuning {
    /// `M_MMAP_THRESHOLD` accepted.
    pub mmap_threshold: bool,
    /// `M_TRIM_THRESHOLD` accepted.
    pub trim_threshold: bool,
    /// `M_TOP_PAD` accepted.
    pub top_pad: bool,
}

impl AllocTuning {
    /// True when every setting was applied.
    pub fn applied(&self) -> bool {
        self.mmap_threshold && self.trim_threshold && self.top_pad
    }
}

/// Serves blocks up to [`MMAP_THRESHOLD`] from the heap and keeps freed memory for reuse
/// ([`TRIM_THRESHOLD`], [`TOP_PAD`]) (glibc `mallopt`; a no-op reporting `false` elsewhere).
/// Call early, before the threads that allocate exist.
pub fn retain_freed_memory() -> AllocTuning {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let set = |param: libc::c_int, value: usize| {
            // SAFETY: mallopt only changes allocator parameters; every value fits an i32.
            unsafe { libc::mallopt(param, value as libc::c_int) == 1 }
        };
        AllocTuning {
            mmap_threshold: set(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD),
            trim_threshold: set(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD),
            top_pad: set(libc::M_TOP_PAD, TOP_PAD),
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        AllocTuning {
            mmap_threshold: false,
            trim_threshold: false,
            top_pad: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Minor page faults of the calling thread so far.
    fn minor_faults() -> i64 {
        // SAFETY: an all-zero rusage is a valid value of the plain C struct.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `u` is a valid, writable rusage.
        unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
        u.ru_minflt
    }

    /// A training step's pattern: `live` blocks of `bytes`, all alive (and touched) at
    /// once, then all freed.
    fn step(live: usize, bytes: usize) {
        let blocks: Vec<Vec<u8>> = (0..live).map(|_| vec![1u8; bytes]).collect();
        std::hint::black_box(&blocks);
    }

    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[test]
    fn freed_blocks_are_reused_without_page_faults() {
        let tuning = retain_freed_memory();
        assert!(tuning.applied(), "{tuning:?}");
        // On a thread of its own, as the learner: a non-main arena of 64 MiB sub-heaps. Ten
        // 12 MB blocks alive at once span two sub-heaps; with glibc's defaults every block is
        // a fresh mmap, and with the thresholds but no top pad a wholly freed sub-heap is
        // unmapped (and faulted back in by the next step).
        let faults = std::thread::spawn(|| {
            step(10, 12 << 20);
            let before = minor_faults();
            for _ in 0..5 {
                step(10, 12 << 20);
            }
            minor_faults() - before
        })
        .join()
        .expect("allocating thread");
        // 5 steps × 10 blocks × 2930 pages would fault 146 500 times; reuse faults (almost) never.
        assert!(
            faults < 2000,
            "{faults} minor faults for 5 steps on reused memory"
        );
    }
}
