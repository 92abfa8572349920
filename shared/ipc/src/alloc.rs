//! Memory allocator settings of a process whose working set is rebuilt every iteration.
//!
//! The learner of the depth service allocates and frees the same ~100 MB of tensors in every
//! learning step (activations of 8 images, their gradients). glibc's defaults give large blocks
//! their own `mmap` and return freed heap tops to the kernel (`M_TRIM_THRESHOLD`), so each step
//! page-faulted its whole working set back in, the kernel zeroing every page: 16 % of the depth
//! service's CPU was kernel time (`perf record -p <depth pid>` on a learner-paced run).
//! [`retain_freed_memory`] keeps freed blocks in the heap for reuse instead; the resident size
//! stays at the step's peak, which it reaches every step anyway.

/// Largest block served from the heap (glibc's ceiling for `M_MMAP_THRESHOLD` on 64-bit,
/// `4 MiB · sizeof(long)`); the largest training tensor (64 × 112 × 112 f32 for 8 images,
/// 25.7 MB) is below it.
pub const MMAP_THRESHOLD: usize = 32 << 20;

/// Free memory at the top of a heap kept before any of it is returned to the kernel.
pub const TRIM_THRESHOLD: usize = 1 << 30;

/// What [`retain_freed_memory`] could apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AllocTuning {
    /// `M_MMAP_THRESHOLD` accepted.
    pub mmap_threshold: bool,
    /// `M_TRIM_THRESHOLD` accepted.
    pub trim_threshold: bool,
}

impl AllocTuning {
    /// True when both settings were applied.
    pub fn applied(&self) -> bool {
        self.mmap_threshold && self.trim_threshold
    }
}

/// Serves blocks up to [`MMAP_THRESHOLD`] from the heap and keeps up to [`TRIM_THRESHOLD`]
/// of freed memory for reuse (glibc `mallopt`; a no-op reporting `false` elsewhere). Call
/// early, before the threads that allocate exist.
pub fn retain_freed_memory() -> AllocTuning {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes allocator parameters; both values are in range.
        let mmap = unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD as i32) } == 1;
        // SAFETY: as above.
        let trim = unsafe { libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD as i32) } == 1;
        AllocTuning {
            mmap_threshold: mmap,
            trim_threshold: trim,
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        AllocTuning {
            mmap_threshold: false,
            trim_threshold: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Minor page faults of the calling thread so far.
    fn minor_faults() -> i64 {
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `u` is a valid, writable rusage.
        unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
        u.ru_minflt
    }

    /// Allocates, touches and frees `n` blocks of `bytes` (a training step's pattern).
    fn churn(n: usize, bytes: usize) {
        for _ in 0..n {
            let v = vec![1u8; bytes];
            std::hint::black_box(&v);
        }
    }

    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[test]
    fn freed_blocks_are_reused_without_page_faults() {
        // 16 MB blocks: with glibc's defaults each one is a fresh mmap (4096 faults each).
        let tuning = retain_freed_memory();
        assert!(tuning.applied(), "{tuning:?}");
        churn(1, 16 << 20);
        let before = minor_faults();
        churn(20, 16 << 20);
        let faults = minor_faults() - before;
        // 20 blocks × 4096 pages would fault 81 920 times; reused memory faults (almost) never.
        assert!(
            faults < 1000,
            "{faults} minor faults for 20 reused 16 MB blocks"
        );
    }
}
