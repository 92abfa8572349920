//! The 256-bit binary descriptor and its Hamming distance.

/// A 256-bit steered-BRIEF descriptor; bit `i` (word `i / 64`, bit `i % 64`) is set when the
/// first point of sampling pair `i` is darker than the second.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Descriptor(pub [u64; 4]);

/// Number of differing bits between two descriptors (0..=256).
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    (a.0[0] ^ b.0[0]).count_ones()
        + (a.0[1] ^ b.0[1]).count_ones()
        + (a.0[2] ^ b.0[2]).count_ones()
        + (a.0[3] ^ b.0[3]).count_ones()
}
