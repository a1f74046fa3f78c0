//! Train/test splits by whole sequences.

use std::collections::BTreeSet;

use dataset_spec::ShardEntry;
use synthgen::dataset::{split_shards, TestSize};

fn entries(n: u32) -> Vec<ShardEntry> {
    (0..n).map(|s| ShardEntry { url: format!("shards/seq-{s:06}.tar"), nsamples: 1000, filesize: 1, md5sum: "0".repeat(32) }).collect()
}

fn sequences(entries: &[ShardEntry]) -> BTreeSet<u32> {
    entries.iter().map(|e| e.sequence().unwrap()).collect()
}

#[test]
fn split_is_deterministic_and_assigns_whole_sequences() {
    let all = entries(100);
    let a = split_shards(&all, TestSize::Fraction(0.25), 42).unwrap();
    assert_eq!(a, split_shards(&all, TestSize::Fraction(0.25), 42).unwrap());
    assert_eq!((a.train.len(), a.test.len()), (75, 25));
    let (train, test) = (sequences(&a.train), sequences(&a.test));
    assert!(train.is_disjoint(&test), "a sequence is in both splits");
    assert_eq!(train.union(&test).count(), 100);
    // Another seed picks another test set; the split is not just the first or last sequences.
    let b = split_shards(&all, TestSize::Fraction(0.25), 43).unwrap();
    assert_ne!(sequences(&b.test), test);
    assert_ne!(test, (0..25).collect());
    assert_ne!(test, (75..100).collect());
    // Both lists stay in sequence order.
    assert!(a.test.windows(2).all(|w| w[0].sequence().unwrap() < w[1].sequence().unwrap()));
    assert_eq!(split_shards(&all, TestSize::Sequences(3), 42).unwrap().test.len(), 3);
}

#[test]
fn bad_test_sizes_are_clear_errors() {
    for text in ["0", "0.0", "1.0", "1.5", "-0.25", "abc", ""] {
        assert!(text.parse::<TestSize>().is_err(), "{text} was accepted");
    }
    assert_eq!("0.25".parse::<TestSize>().unwrap(), TestSize::Fraction(0.25));
    assert_eq!("3".parse::<TestSize>().unwrap(), TestSize::Sequences(3));
    let four = entries(4);
    let error = split_shards(&four, TestSize::Sequences(5), 0).unwrap_err().to_string();
    assert!(error.contains("only 4"), "{error}");
    assert!(split_shards(&four, TestSize::Sequences(4), 0).unwrap_err().to_string().contains("none for training"));
    assert!(split_shards(&four, TestSize::Fraction(0.1), 0).unwrap_err().to_string().contains("rounds to 0"));
}
