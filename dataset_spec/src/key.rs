//! Sample keys (`s000123f0042`) and shard file names (`seq-000123.tar`).
//!
//! WebDataset groups tar members into samples by the part of the basename before the
//! first dot, so a key must not contain a dot; fixed-width decimal fields make the
//! lexicographic order of keys (what tar listings and `sort` show) equal to the numeric
//! order of (sequence, frame).

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, ErrorKind};

/// The key of one sample: frame `frame` of sequence `sequence`.
///
/// Ordered by (sequence, frame), which is also the order of the key strings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SampleKey {
    sequence: u32,
    frame: u32,
}

impl SampleKey {
    /// The largest sequence number six digits can hold.
    pub const MAX_SEQUENCE: u32 = 999_999;
    /// The largest frame number four digits can hold.
    pub const MAX_FRAME: u32 = 9_999;

    /// The key of `frame` in `sequence`; errors when either does not fit its digits.
    pub fn new(sequence: u32, frame: u32) -> Result<Self, Error> {
        if sequence > Self::MAX_SEQUENCE {
            return Err(bad_key(format!("s{sequence}f{frame}"), "sequence needs more than 6 digits"));
        }
        if frame > Self::MAX_FRAME {
            return Err(bad_key(format!("s{sequence}f{frame}"), "frame needs more than 4 digits"));
        }
        Ok(SampleKey { sequence, frame })
    }

    /// The sequence (and so the shard) this sample belongs to.
    pub fn sequence(self) -> u32 {
        self.sequence
    }

    /// The frame index within its sequence, from 0.
    pub fn frame(self) -> u32 {
        self.frame
    }

    /// The key of the next frame of the same sequence.
    pub fn next_frame(self) -> Result<Self, Error> {
        SampleKey::new(self.sequence, self.frame + 1)
    }
}

fn bad_key(text: String, reason: &'static str) -> Error {
    ErrorKind::BadKey { text, reason }.into()
}

/// Parses exactly `n` ASCII digits.
fn digits(text: &str, n: usize) -> Option<u32> {
    if text.len() == n && text.bytes().all(|b| b.is_ascii_digit()) {
        text.parse().ok()
    } else {
        None
    }
}

impl FromStr for SampleKey {
    type Err = Error;

    fn from_str(text: &str) -> Result<Self, Error> {
        let rest = text.strip_prefix('s').ok_or_else(|| bad_key(text.to_owned(), "does not start with 's'"))?;
        if !rest.is_ascii() || rest.len() != 11 || rest.as_bytes()[6] != b'f' {
            return Err(bad_key(text.to_owned(), "wrong length or no 'f' after the sequence"));
        }
        let sequence = digits(&rest[..6], 6).ok_or_else(|| bad_key(text.to_owned(), "sequence is not 6 digits"))?;
        let frame = digits(&rest[7..], 4).ok_or_else(|| bad_key(text.to_owned(), "frame is not 4 digits"))?;
        Ok(SampleKey { sequence, frame })
    }
}

impl fmt::Display for SampleKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "s{:06}f{:04}", self.sequence, self.frame)
    }
}

/// The directory, relative to the dataset root, that holds the shards.
pub const SHARDS_DIR: &str = "shards";

/// The file name of the shard of `sequence`: `seq-000123.tar`.
pub fn shard_file_name(sequence: u32) -> String {
    format!("seq-{sequence:06}.tar")
}

/// The sequence of a shard file name (`seq-000123.tar` → 123), or `None` for any other
/// name (temporary files, stray files).
pub fn parse_shard_file_name(name: &str) -> Option<u32> {
    let number = name.strip_prefix("seq-")?.strip_suffix(".tar")?;
    digits(number, 6)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip_and_sort_like_their_strings() {
        let a = SampleKey::new(123, 42).unwrap();
        assert_eq!(a.to_string(), "s000123f0042");
        assert_eq!("s000123f0042".parse::<SampleKey>().unwrap(), a);
        let b = SampleKey::new(123, 1000).unwrap();
        assert!(a < b && a.to_string() < b.to_string());
    }

    #[test]
    fn malformed_keys_are_rejected() {
        for text in ["s00123f0042", "s000123f042", "s000123g0042", "x000123f0042", "s000123f00a2", "s000123f0042.", "s+00123f0042", "sé00123f004"] {
            assert!(text.parse::<SampleKey>().is_err(), "{text} was accepted");
        }
        assert!(SampleKey::new(1_000_000, 0).is_err());
        assert!(SampleKey::new(0, 10_000).is_err());
    }

    #[test]
    fn shard_names() {
        assert_eq!(shard_file_name(7), "seq-000007.tar");
        assert_eq!(parse_shard_file_name("seq-000007.tar"), Some(7));
        for name in ["seq-7.tar", ".seq-000007.tar.abc.partial", "seq-000007.tar.partial", "seq-00000a.tar"] {
            assert_eq!(parse_shard_file_name(name), None, "{name}");
        }
    }
}
