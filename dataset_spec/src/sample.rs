//! [`Sample`]: one frame's members as named byte payloads, with typed accessors.
//!
//! A sample stores bytes, not decoded values, because that is what a shard holds: the
//! reader hands out samples without decoding anything it is not asked for, and the
//! writer stores exactly the bytes it is given. The typed `set_*`/getter pairs go through
//! [`codec`](crate::codec) and attach the key and member to any error.

use std::collections::BTreeMap;

use image::{GrayImage, RgbImage};
use serde::{de::DeserializeOwned, Serialize};

use crate::codec::{self, DepthMap, HandPoints, JOINTS_PER_HAND};
use crate::error::{Error, ErrorKind};
use crate::{Member, RgbFormat, SampleKey};

/// One frame of the dataset: a key and its members, kept sorted by member name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sample {
    key: SampleKey,
    members: BTreeMap<Member, Vec<u8>>,
}

impl Sample {
    /// An empty sample for `key`.
    pub fn new(key: SampleKey) -> Self {
        Sample { key, members: BTreeMap::new() }
    }

    /// The sample's key.
    pub fn key(&self) -> SampleKey {
        self.key
    }

    /// Stores `bytes` as `member`, replacing and returning any previous payload. The bytes
    /// are not checked here (`verify` and the typed getters check them); prefer the typed
    /// setters, which cannot store an invalid payload.
    pub fn insert(&mut self, member: Member, bytes: Vec<u8>) -> Option<Vec<u8>> {
        self.members.insert(member, bytes)
    }

    /// The payload of `member`, if present.
    pub fn get(&self, member: Member) -> Option<&[u8]> {
        self.members.get(&member).map(Vec::as_slice)
    }

    /// The payload of `member`, or a [`ErrorKind::MissingMember`] error naming key and member.
    pub fn require(&self, member: Member) -> Result<&[u8], Error> {
        self.get(member).ok_or_else(|| Error::from(ErrorKind::MissingMember).for_key(self.key).for_member(member))
    }

    /// The members in name order (the order a shard stores them in).
    pub fn members(&self) -> impl Iterator<Item = (Member, &[u8])> {
        self.members.iter().map(|(m, b)| (*m, b.as_slice()))
    }

    /// Total payload bytes.
    pub fn payload_len(&self) -> usize {
        self.members.values().map(Vec::len).sum()
    }

    fn locate(&self, member: Member) -> impl Fn(Error) -> Error + '_ {
        move |e| e.for_key(self.key).for_member(member)
    }

    fn set(&mut self, member: Member, encoded: Result<Vec<u8>, Error>) -> Result<(), Error> {
        let bytes = encoded.map_err(self.locate(member))?;
        self.members.insert(member, bytes);
        Ok(())
    }

    fn decode<T>(&self, member: Member, decode: impl FnOnce(&[u8]) -> Result<T, Error>) -> Result<T, Error> {
        decode(self.require(member)?).map_err(self.locate(member))
    }

    /// Encodes and stores camera `camera`'s RGB image as `camN.png` or `camN.jpg`.
    pub fn set_rgb(&mut self, camera: u8, format: RgbFormat, image: &RgbImage) -> Result<(), Error> {
        self.set(Member::Rgb { camera, format }, codec::encode_rgb(image, format))
    }

    /// Encodes and stores a monochrome camera's image, in one channel, as `camN.png` or `camN.jpg`.
    pub fn set_grey(&mut self, camera: u8, format: RgbFormat, image: &GrayImage) -> Result<(), Error> {
        self.set(Member::Rgb { camera, format }, codec::encode_grey(image, format))
    }

    /// Which encoding camera `camera`'s RGB image has in this sample (PNG is looked for first).
    pub fn rgb_format(&self, camera: u8) -> Result<RgbFormat, Error> {
        [RgbFormat::Png, RgbFormat::Jpeg].into_iter().find(|&format| self.members.contains_key(&Member::Rgb { camera, format })).ok_or_else(|| {
            let png = Member::Rgb { camera, format: RgbFormat::Png };
            Error::from(ErrorKind::MissingMember).for_key(self.key).for_member(png)
        })
    }

    /// Decodes camera `camera`'s RGB image (PNG or JPEG; a monochrome camera's in three equal channels).
    pub fn rgb(&self, camera: u8) -> Result<RgbImage, Error> {
        let format = self.rgb_format(camera)?;
        self.decode(Member::Rgb { camera, format }, |b| codec::decode_rgb(b, format))
    }

    /// Encodes and stores camera `camera`'s depth as `camN.depth.exr`.
    pub fn set_depth(&mut self, camera: u8, depth: &DepthMap) -> Result<(), Error> {
        self.set(Member::Depth { camera }, codec::encode_depth(depth))
    }

    /// Decodes camera `camera`'s depth.
    pub fn depth(&self, camera: u8) -> Result<DepthMap, Error> {
        self.decode(Member::Depth { camera }, codec::decode_depth)
    }

    /// Encodes and stores camera `camera`'s instance mask as `camN.mask.png`.
    pub fn set_mask(&mut self, camera: u8, mask: &GrayImage) -> Result<(), Error> {
        self.set(Member::Mask { camera }, codec::encode_mask(mask))
    }

    /// Decodes camera `camera`'s instance mask.
    pub fn mask(&self, camera: u8) -> Result<GrayImage, Error> {
        self.decode(Member::Mask { camera }, codec::decode_mask)
    }

    /// Encodes and stores the posed vertices (`verts.npy`, float32 `[2, V, 3]`); both hands
    /// need the same count V, the templates' ([`crate::TemplateFiles::vertices_per_hand`]).
    pub fn set_verts(&mut self, verts: &HandPoints) -> Result<(), Error> {
        self.set(Member::Verts, codec::encode_points(verts, verts[0].len()))
    }

    /// Decodes the posed vertices, of any count V per hand: [`crate::verify::check_sample`]
    /// holds V to the templates'.
    pub fn verts(&self) -> Result<HandPoints, Error> {
        self.decode(Member::Verts, |b| codec::decode_points(b, None))
    }

    /// Encodes and stores the keypoints (`joints.npy`, float32 `[2, 21, 3]`).
    pub fn set_joints(&mut self, joints: &HandPoints) -> Result<(), Error> {
        self.set(Member::Joints, codec::encode_points(joints, JOINTS_PER_HAND))
    }

    /// Decodes the keypoints.
    pub fn joints(&self) -> Result<HandPoints, Error> {
        self.decode(Member::Joints, |b| codec::decode_points(b, Some(JOINTS_PER_HAND)))
    }

    /// Serialises and stores the labels (`json`); they must serialise to a JSON object.
    pub fn set_labels<T: Serialize + ?Sized>(&mut self, labels: &T) -> Result<(), Error> {
        self.set(Member::Labels, codec::encode_labels(labels))
    }

    /// Parses the labels into `T` ([`FrameLabels`](crate::FrameLabels), or `serde_json::Value`).
    pub fn labels<T: DeserializeOwned>(&self) -> Result<T, Error> {
        self.decode(Member::Labels, codec::decode_labels)
    }
}
