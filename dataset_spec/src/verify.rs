//! Low-level verification: [`check_sample`] decodes and checks every member of one sample;
//! [`verify_shard`] reads a whole shard and checks it against its index entry and the
//! manifest. Both collect every problem they find instead of stopping at the first, so
//! `synthgen verify` can name each bad shard and key; each [`Error`] carries its location.
//!
//! Label consistency (labels against the template, projections against the pixels)
//! belongs to the generator, which knows what the labels mean.

use std::collections::BTreeMap;
use std::path::Path;

use crate::codec::{self, JOINTS_PER_HAND};
use crate::error::{Error, ErrorKind};
use crate::index::ShardEntry;
use crate::manifest::DatasetManifest;
use crate::{Member, Sample, ShardReader};

/// Checks that `sample` has exactly `members` and that each decodes and satisfies the
/// format: arrays of the right dtype, shape (`vertices_per_hand`, the templates', for
/// `verts.npy`) and finite; RGB, mask and depth decodable, of the right pixel type and value
/// range, and of one size per camera; labels a JSON object. Returns every problem found
/// (empty when the sample is valid).
pub fn check_sample(sample: &Sample, members: &[Member], vertices_per_hand: usize) -> Vec<Error> {
    let key = sample.key();
    let mut errors = Vec::new();
    for &member in members {
        if sample.get(member).is_none() {
            errors.push(Error::from(ErrorKind::MissingMember).for_key(key).for_member(member));
        }
    }
    // Size of each camera's images, taken from the first of its members (in name order).
    let mut camera_size: BTreeMap<u8, (u32, u32)> = BTreeMap::new();
    for (member, bytes) in sample.members() {
        let at = |e: Error| e.for_key(key).for_member(member);
        if !members.contains(&member) {
            let expected = members.iter().map(Member::name).collect();
            errors.push(at(ErrorKind::UnexpectedMember { expected }.into()));
            continue;
        }
        let size = match member {
            Member::Rgb { format, .. } => codec::decode_rgb(bytes, format).map(|i| Some(i.dimensions())),
            Member::Depth { .. } => codec::decode_depth(bytes).map(|d| Some((d.width, d.height))),
            Member::Mask { .. } => codec::decode_mask(bytes).map(|m| Some(m.dimensions())),
            Member::Verts => codec::decode_points(bytes, Some(vertices_per_hand)).map(|_| None),
            Member::Joints => codec::decode_points(bytes, Some(JOINTS_PER_HAND)).map(|_| None),
            Member::Labels => codec::decode_labels::<serde_json::Value>(bytes).map(|_| None),
        };
        let size = match size {
            Ok(size) => size,
            Err(e) => {
                errors.push(at(e));
                continue;
            }
        };
        if let (Some((found_width, found_height)), Some(camera)) = (size, member.camera()) {
            let &mut (width, height) = camera_size.entry(camera).or_insert((found_width, found_height));
            if (width, height) != (found_width, found_height) {
                errors.push(at(ErrorKind::ImageSize { width, height, found_width, found_height }.into()));
            }
        }
    }
    errors
}

/// The outcome of [`verify_shard`].
#[derive(Debug)]
pub struct ShardCheck {
    /// The shard's sequence (from its index entry).
    pub sequence: u32,
    /// Samples read and checked.
    pub samples_checked: u64,
    /// Every problem found, each naming the shard (and key and member where it applies).
    pub errors: Vec<Error>,
}

impl ShardCheck {
    /// Whether the shard passed every check.
    pub fn is_ok(&self) -> bool {
        self.errors.is_empty()
    }
}

/// Verifies the shard of index entry `entry` (its url relative to `root`) against the
/// entry (size, MD5, sample count) and `manifest` (member list, frames of the sequence),
/// checking every sample with [`check_sample`] and the tar framing and keys on the way.
pub fn verify_shard(root: &Path, entry: &ShardEntry, manifest: &DatasetManifest) -> ShardCheck {
    let sequence = match entry.sequence() {
        Ok(sequence) => sequence,
        Err(e) => return ShardCheck { sequence: 0, samples_checked: 0, errors: vec![e] },
    };
    let path = entry.path(root);
    let mut check = ShardCheck { sequence, samples_checked: 0, errors: Vec::new() };
    let in_shard = |e: Error| e.in_file(&path);
    match std::fs::metadata(&path) {
        Ok(meta) if meta.len() != entry.filesize => {
            check.errors.push(in_shard(ErrorKind::FileSize { expected: entry.filesize, found: meta.len() }.into()))
        }
        Ok(_) => {}
        Err(e) => {
            check.errors.push(Error::io(&path, e));
            return check;
        }
    }
    let mut reader = match ShardReader::open(&path) {
        Ok(reader) => reader,
        Err(e) => {
            check.errors.push(e);
            return check;
        }
    };
    let mut read_failed = false;
    for sample in reader.by_ref() {
        match sample {
            Ok(sample) => {
                check.samples_checked += 1;
                check.errors.extend(check_sample(&sample, &manifest.members, manifest.templates.vertices_per_hand).into_iter().map(in_shard));
            }
            Err(e) => {
                read_failed = true;
                check.errors.push(e);
            }
        }
    }
    match reader.finish() {
        Ok(info) => {
            if info.md5 != entry.md5sum {
                check.errors.push(in_shard(ErrorKind::Checksum { expected: entry.md5sum.clone(), found: info.md5 }.into()));
            }
            if info.nsamples != entry.nsamples {
                let kind = ErrorKind::SampleCount { expected: entry.nsamples, found: info.nsamples, source_of_truth: "the index" };
                check.errors.push(in_shard(kind.into()));
            }
            match manifest.counts.frames_in_sequence(sequence) {
                Some(frames) if u64::from(frames) == info.nsamples => {}
                expected => {
                    let kind = ErrorKind::SampleCount {
                        expected: expected.unwrap_or(0).into(),
                        found: info.nsamples,
                        source_of_truth: "dataset.json counts",
                    };
                    check.errors.push(in_shard(kind.into()));
                }
            }
        }
        // The read error is already in the list; finishing only repeats that it stopped.
        Err(_) if read_failed => {}
        Err(e) => check.errors.push(e),
    }
    check
}
