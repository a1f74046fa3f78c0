//! Counter-based randomness: every random decision of a frame is drawn from a
//! generator seeded by a hash of *where* the decision is made, never from a
//! shared stream.
//!
//! [`stream`] hashes `(master seed, tag, counters…)` into a ChaCha8 key, so the
//! draws for sequence 17's shape, or hand 1's key pose in segment 42, are the
//! same whether a worker computes the whole sequence, one frame of it, or the
//! sequences in any order. Tags keep unrelated decisions apart: two draws that
//! share counters but not a tag are independent.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is for; part of the hash, so streams never collide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Tag {
    /// Per-sequence, per-hand parameters (shape, trajectory, forearm).
    Hand = 1,
    /// The key pose that a hand moves to at the start of a segment.
    KeyPose = 2,
    /// Per-sequence head motion.
    Head = 3,
    /// Per-sequence scene (renderer) parameters.
    Scene = 4,
    /// Per-sequence interaction (how often the hands come together).
    Interaction = 5,
    /// Cycles' noise seed of one camera's image of one frame.
    Render = 6,
    /// The sensor noise of one camera's image of one frame.
    SensorNoise = 7,
}

/// SplitMix64's finaliser: a bijective mix of 64 bits with full avalanche,
/// enough to turn structured counters into unrelated ChaCha keys (ChaCha then
/// provides the statistical quality). Written out because it is five lines and
/// every RNG crate keeps it private.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator for one decision: a pure function of `(seed, tag, counters)`.
pub fn stream(seed: u64, tag: Tag, counters: &[u64]) -> ChaCha8Rng {
    let mut h = mix(seed ^ mix(tag as u64));
    for &c in counters {
        h = mix(h ^ mix(c));
    }
    let mut key = [0u8; 32];
    for (i, chunk) in key.chunks_exact_mut(8).enumerate() {
        chunk.copy_from_slice(&mix(h ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407)).to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use rand::Rng;

    use super::*;

    #[test]
    fn streams_depend_on_every_part_of_the_address() {
        let first = |seed, tag, counters: &[u64]| stream(seed, tag, counters).random::<u64>();
        let base = first(7, Tag::KeyPose, &[3, 1, 40]);
        assert_eq!(base, first(7, Tag::KeyPose, &[3, 1, 40]));
        assert_ne!(base, first(8, Tag::KeyPose, &[3, 1, 40]));
        assert_ne!(base, first(7, Tag::Hand, &[3, 1, 40]));
        assert_ne!(base, first(7, Tag::KeyPose, &[3, 0, 40]));
        assert_ne!(base, first(7, Tag::KeyPose, &[3, 1, 41]));
        assert_ne!(base, first(7, Tag::KeyPose, &[40, 1, 3]), "counter order matters");
    }
}
