//! Train/test splits by whole sequences.
//!
//! A frame's neighbours in its sequence are near-duplicates of it, so a split that cut
//! sequences would leak test frames into training; splits therefore assign shards. The
//! test sequences are the `k` with the smallest keyed hash `h(seed, sequence)`: the choice
//! is a pure function of the seed and the sequences present, the same on every machine and
//! with every version of every dependency (a hand-written SplitMix64, not a library RNG
//! whose shuffle algorithm may change between releases).

use std::str::FromStr;

use dataset_spec::ShardEntry;

use super::DatasetError;

/// How large the test split is: `--test 0.25` (a fraction of the sequences, rounded to the
/// nearest whole sequence) or `--test 3` (a number of sequences).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TestSize {
    /// A fraction strictly between 0 and 1.
    Fraction(f64),
    /// A number of sequences, at least 1.
    Sequences(u32),
}

impl FromStr for TestSize {
    type Err = DatasetError;

    fn from_str(text: &str) -> Result<Self, DatasetError> {
        let bad = |reason: &str| DatasetError::BadSplit { text: text.to_owned(), reason: reason.to_owned() };
        let trimmed = text.trim();
        if trimmed.contains(['.', 'e', 'E']) {
            let fraction: f64 = trimmed.parse().map_err(|_| bad("not a number"))?;
            if !(fraction > 0.0 && fraction < 1.0) {
                return Err(bad("a fraction must lie strictly between 0 and 1"));
            }
            Ok(TestSize::Fraction(fraction))
        } else {
            let count: u32 = trimmed.parse().map_err(|_| bad("expected a fraction such as 0.25 or a whole number of sequences such as 3"))?;
            if count == 0 {
                return Err(bad("the test split needs at least one sequence"));
            }
            Ok(TestSize::Sequences(count))
        }
    }
}

impl TestSize {
    /// The number of test sequences out of `available`; errors when that is 0 or leaves
    /// no training sequence.
    pub fn sequences_of(&self, available: usize) -> Result<usize, DatasetError> {
        let (count, text) = match *self {
            TestSize::Fraction(f) => ((f * available as f64).round() as usize, f.to_string()),
            TestSize::Sequences(n) => (n as usize, n.to_string()),
        };
        let bad = |reason: String| DatasetError::BadSplit { text: text.clone(), reason };
        if count == 0 {
            return Err(bad(format!("{text} of {available} sequences rounds to 0 test sequences; ask for more")));
        }
        if count > available {
            return Err(bad(format!("{count} test sequences asked for, but the dataset has only {available}")));
        }
        if count == available {
            return Err(bad(format!("{count} test sequences of {available} would leave none for training")));
        }
        Ok(count)
    }
}

/// The two sides of a split, each in sequence order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Split {
    /// Training shards.
    pub train: Vec<ShardEntry>,
    /// Test shards.
    pub test: Vec<ShardEntry>,
}

/// SplitMix64's output function (Steele, Lea, Flood 2014): a fast, well-mixed bijection.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The rank key of `sequence` under `seed`.
fn rank(seed: u64, sequence: u32) -> u64 {
    mix(mix(seed).wrapping_add(u64::from(sequence)).wrapping_add(0x9E37_79B9_7F4A_7C15))
}

/// Splits the shards of `entries` (an index's shard list) into train and test, `size`
/// of them to test, chosen from `seed` (see the module docs).
pub fn split_shards(entries: &[ShardEntry], size: TestSize, seed: u64) -> Result<Split, DatasetError> {
    let count = size.sequences_of(entries.len())?;
    let mut ranked =
        entries.iter().map(|entry| Ok((rank(seed, entry.sequence()?), entry.sequence()?))).collect::<Result<Vec<_>, dataset_spec::Error>>()?;
    ranked.sort_unstable();
    let chosen: std::collections::BTreeSet<u32> = ranked[..count].iter().map(|&(_, s)| s).collect();
    let (test, train): (Vec<ShardEntry>, Vec<ShardEntry>) = entries.iter().cloned().partition(|e| e.sequence().is_ok_and(|s| chosen.contains(&s)));
    Ok(Split { train, test })
}
