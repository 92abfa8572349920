//! CLOCK_MONOTONIC time in nanoseconds, comparable across processes of one machine.

/// Nanoseconds of CLOCK_MONOTONIC (system-wide on Linux, so publish/receive stamps taken in
/// different processes can be subtracted); the same clock stamps the trace spans.
pub use sol_trace::clock::monotonic_ns;

/// A random `u64` (used as publisher `origin` and in run ids), from std's randomly keyed hasher
/// mixed with time and pid.
pub fn random_u64() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(monotonic_ns());
    h.write_u32(std::process::id());
    h.finish()
}

#[cfg(test)]
mod tests {
    #[test]
    fn monotonic_increases_and_random_differs() {
        let a = super::monotonic_ns();
        let b = super::monotonic_ns();
        assert!(a > 0 && b >= a);
        assert_ne!(super::random_u64(), super::random_u64());
    }
}
