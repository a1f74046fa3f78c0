//! `synthgen stats`: what a dataset holds, counted over every frame, so a person can check it
//! against what was asked for (poses spread over the joint ranges, hands in view, contacts,
//! skin tones and environments used evenly).
//!
//! [`DatasetStats`] is the accumulator: plain data of fixed size ([`Histogram`]s with fixed
//! bins, [`Heatmap`]s with fixed cells, per-keypoint counters), so its memory does not grow
//! with the number of frames, and [`DatasetStats::merge`] adds two of them, so shards can be
//! counted on several threads. [`dataset_stats`] streams a dataset's shards sample by sample
//! into it; [`figure`] draws it as one PNG and [`DatasetStats::to_json`] gives the same
//! numbers as JSON.
//!
//! Everything comes from the labels, nothing from the pixels (no image member is decoded):
//!
//! - joint angles: `hands[h].joint_angles` of the `json` member, per degree of freedom that
//!   [`JOINT_LIMITS`] lets move (the limits drawn and counted against are those, not copies);
//! - wrist pixels, keypoint visibility and boxes: each camera's `keypoints_2d`,
//!   `keypoints_visible` and `bbox`;
//! - the arm push: `collision_push_m`;
//! - hand–hand contact: the labels record the push but not whether the hands touch, so
//!   contact is measured on `verts.npy`: the distance between the closest vertices of the two
//!   hands (forearms included) is under [`CONTACT_DISTANCE_M`];
//! - skin tone, environment, sleeves and plates: `scene`, counted per frame (what a model
//!   trained on the dataset sees), although they are drawn once per sequence.

pub mod figure;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

use dataset_spec::{
    listing_path, DatasetManifest, FrameLabels, JointAngles, Lighting, Sample, ShardEntry, ShardIndex, ShardReader, HANDS, JOINTS_PER_HAND,
};
use serde::Serialize;

use super::DatasetError;
use crate::assets::BONE_NAMES;
use crate::poses::{JointLimits, JOINT_LIMITS};

/// Closest-vertex distance (m) between the two hands under which a frame counts as a contact.
/// The template's edges are a few millimetres long, so two touching skins have vertices this
/// close; pushed-apart hands that merely come near do not.
pub const CONTACT_DISTANCE_M: f64 = 0.005;
/// Upper end (mm) of the closest-vertex-distance histogram; farther hands are counted, not binned.
pub const GAP_RANGE_MM: f64 = 50.0;
/// Upper end (mm) of the push histogram.
pub const PUSH_RANGE_MM: f64 = 200.0;
/// Bins of each joint-angle histogram (over the limits and a margin either side).
pub const ANGLE_BINS: usize = 36;
/// Columns of a wrist heat map (its rows follow the image's aspect ratio).
pub const HEATMAP_COLUMNS: usize = 32;
/// Name under which frames lit by the renderer's default world (no HDRI) are counted.
pub const DEFAULT_WORLD: &str = "(default world)";
/// Name under which frames lit by a procedural sky are counted.
pub const SKY: &str = "(procedural sky)";
/// An angle this far (degrees) past a limit counts as beyond it (the labels' angles are
/// recomputed from rotations, so a limit value comes back a few ulps off).
const LIMIT_TOLERANCE_DEG: f64 = 1e-6;

/// Counts of values in equal bins over `[lo, hi]`, plus those outside.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Histogram {
    /// Lower end of the first bin.
    pub lo: f64,
    /// Upper end of the last bin (included in it).
    pub hi: f64,
    /// Values per bin.
    pub counts: Vec<u64>,
    /// Values under `lo` (and values that are not numbers).
    pub below: u64,
    /// Values over `hi`.
    pub above: u64,
}

impl Histogram {
    /// `bins` empty bins over `[lo, hi]`.
    pub fn new(lo: f64, hi: f64, bins: usize) -> Self {
        assert!(lo < hi && bins > 0, "a histogram needs lo < hi and a bin");
        Histogram { lo, hi, counts: vec![0; bins], below: 0, above: 0 }
    }

    /// Counts `value`.
    pub fn add(&mut self, value: f64) {
        if value > self.hi {
            self.above += 1;
        } else if value >= self.lo {
            let bins = self.counts.len();
            let bin = ((value - self.lo) / (self.hi - self.lo) * bins as f64) as usize;
            self.counts[bin.min(bins - 1)] += 1;
        } else {
            self.below += 1;
        }
    }

    /// Every value counted, inside and outside the bins.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum::<u64>() + self.below + self.above
    }

    /// `[lower, upper]` ends of bin `bin`.
    pub fn bin_range(&self, bin: usize) -> (f64, f64) {
        let width = (self.hi - self.lo) / self.counts.len() as f64;
        (self.lo + bin as f64 * width, self.lo + (bin + 1) as f64 * width)
    }

    fn merge(&mut self, other: &Histogram) -> Result<(), String> {
        if (self.lo, self.hi, self.counts.len()) != (other.lo, other.hi, other.counts.len()) {
            return Err(format!("histograms over [{}, {}] and [{}, {}] do not add up", self.lo, self.hi, other.lo, other.hi));
        }
        self.counts.iter_mut().zip(&other.counts).for_each(|(a, b)| *a += b);
        self.below += other.below;
        self.above += other.above;
        Ok(())
    }
}

/// Counts of image points in a grid of cells over one camera's image.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Heatmap {
    /// Cells across.
    pub columns: usize,
    /// Cells down.
    pub rows: usize,
    /// Points per cell, row-major, row 0 at the top of the image.
    pub counts: Vec<u64>,
    /// Points projected outside the image.
    pub outside: u64,
    /// Points the camera has no image of (`keypoints_2d` is `null`).
    pub unprojected: u64,
}

impl Heatmap {
    fn new(width: u32, height: u32) -> Self {
        let rows = ((HEATMAP_COLUMNS as f64 * f64::from(height) / f64::from(width.max(1))).round() as usize).clamp(1, 4 * HEATMAP_COLUMNS);
        Heatmap { columns: HEATMAP_COLUMNS, rows, counts: vec![0; HEATMAP_COLUMNS * rows], outside: 0, unprojected: 0 }
    }

    fn add(&mut self, point: Option<[f64; 2]>, width: u32, height: u32) {
        match point {
            None => self.unprojected += 1,
            Some(p) if in_image(p, width, height) => {
                let column = ((p[0] / f64::from(width) * self.columns as f64) as usize).min(self.columns - 1);
                let row = ((p[1] / f64::from(height) * self.rows as f64) as usize).min(self.rows - 1);
                self.counts[row * self.columns + column] += 1;
            }
            Some(_) => self.outside += 1,
        }
    }

    fn merge(&mut self, other: &Heatmap) {
        self.counts.iter_mut().zip(&other.counts).for_each(|(a, b)| *a += b);
        self.outside += other.outside;
        self.unprojected += other.unprojected;
    }
}

/// Whether pixel `p` (dataset convention: the image covers `[0, width) × [0, height)`) is in the image.
fn in_image(p: [f64; 2], width: u32, height: u32) -> bool {
    (0.0..f64::from(width)).contains(&p[0]) && (0.0..f64::from(height)).contains(&p[1])
}

/// What one camera saw over the dataset. `[h]` is the hand (0 left, 1 right).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraStats {
    /// The rig camera's name.
    pub name: String,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Where each hand's wrist keypoint falls in the image.
    pub wrist: [Heatmap; HANDS],
    /// Frames in which each keypoint `[h][k]` is visible (`keypoints_visible`).
    pub visible: [[u64; JOINTS_PER_HAND]; HANDS],
    /// Frames in which each keypoint projects inside the image, seen or not.
    pub in_image: [[u64; JOINTS_PER_HAND]; HANDS],
    /// Frames in which the hand has a bounding box (some vertex in the image).
    pub bbox_present: [u64; HANDS],
    /// The longer side (px) of the hand's bounding box, over the frames that have one.
    pub bbox_side_px: [Histogram; HANDS],
}

impl CameraStats {
    fn new(name: &str, width: u32, height: u32) -> Self {
        let side = || Histogram::new(0.0, f64::from(width.max(height)), 32);
        CameraStats {
            name: name.to_owned(),
            width,
            height,
            wrist: [Heatmap::new(width, height), Heatmap::new(width, height)],
            visible: [[0; JOINTS_PER_HAND]; HANDS],
            in_image: [[0; JOINTS_PER_HAND]; HANDS],
            bbox_present: [0; HANDS],
            bbox_side_px: [side(), side()],
        }
    }

    fn merge(&mut self, other: &CameraStats) -> Result<(), String> {
        if (&self.name, self.width, self.height) != (&other.name, other.width, other.height) {
            return Err(format!(
                "camera {} ({}×{}) and camera {} ({}×{}) do not add up",
                self.name, self.width, self.height, other.name, other.width, other.height
            ));
        }
        for h in 0..HANDS {
            self.wrist[h].merge(&other.wrist[h]);
            for k in 0..JOINTS_PER_HAND {
                self.visible[h][k] += other.visible[h][k];
                self.in_image[h][k] += other.in_image[h][k];
            }
            self.bbox_present[h] += other.bbox_present[h];
            self.bbox_side_px[h].merge(&other.bbox_side_px[h])?;
        }
        Ok(())
    }
}

/// One anatomical degree of freedom of [`JOINT_LIMITS`] and the angles it took.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointAngleStats {
    /// Bone index in [`BONE_NAMES`].
    pub bone: usize,
    /// The bone's name in the skeleton.
    pub bone_name: &'static str,
    /// Its anatomical name (`index MCP`, `thumb CMC`, …).
    pub joint: String,
    /// `flexion`, `abduction` or `twist` (signed as in [`JointAngles`]).
    pub dof: &'static str,
    /// Index of `dof` in [`DOF_NAMES`].
    #[serde(skip)]
    component: usize,
    /// `[lo, hi]` (degrees) from [`JOINT_LIMITS`].
    pub limits_deg: [f64; 2],
    /// Angles (degrees) per hand, over the limits widened by a margin.
    pub hands: [Histogram; HANDS],
    /// Frames in which the angle lies beyond its limits, per hand.
    pub beyond_limits: [u64; HANDS],
}

/// The names of a bone's three degrees of freedom, in the order of [`components`] and [`ranges`].
const DOF_NAMES: [&str; 3] = ["flexion", "abduction", "twist"];

/// `angles`' three degrees of freedom, in the order of [`DOF_NAMES`].
fn components(angles: &JointAngles) -> [f64; 3] {
    [angles.flexion, angles.abduction, angles.twist]
}

/// `limits`' ranges of the three degrees of freedom, in the order of [`DOF_NAMES`].
fn ranges(limits: &JointLimits) -> [(f64, f64); 3] {
    [limits.flexion, limits.abduction, limits.twist]
}

/// The anatomical name of skeleton bone `name` (the joint at its head): `finger1` is the thumb,
/// `finger2` to `finger5` index to little, `-1`/`-2`/`-3` the three joints from the palm out.
pub fn joint_name(name: &str) -> String {
    const FINGERS: [&str; 5] = ["thumb", "index", "middle", "ring", "little"];
    if let Some(rest) = name.strip_prefix("finger") {
        if let Some((f, j)) = rest.split_once('-') {
            if let (Ok(f @ 1..=5), Ok(j @ 1..=3)) = (f.parse::<usize>(), j.parse::<usize>()) {
                let joints = if f == 1 { ["CMC", "MCP", "IP"] } else { ["MCP", "PIP", "DIP"] };
                return format!("{} {}", FINGERS[f - 1], joints[j - 1]);
            }
        }
    }
    if let Some(Ok(m @ 1..=4)) = name.strip_prefix("metacarpal").map(str::parse::<usize>) {
        return format!("{} CMC", FINGERS[m]);
    }
    name.to_owned()
}

impl JointAngleStats {
    /// One entry per degree of freedom that its limits let move, in bone order.
    fn all() -> Vec<JointAngleStats> {
        let mut all = Vec::new();
        for (bone, limits) in JOINT_LIMITS.iter().enumerate() {
            for (component, (dof, (lo, hi))) in DOF_NAMES.into_iter().zip(ranges(limits)).enumerate() {
                if lo >= hi {
                    continue;
                }
                let margin = (0.15 * (hi - lo)).max(5.0);
                let histogram = || Histogram::new(lo - margin, hi + margin, ANGLE_BINS);
                all.push(JointAngleStats {
                    bone,
                    bone_name: BONE_NAMES[bone],
                    joint: joint_name(BONE_NAMES[bone]),
                    dof,
                    component,
                    limits_deg: [lo, hi],
                    hands: [histogram(), histogram()],
                    beyond_limits: [0; HANDS],
                });
            }
        }
        all
    }

    fn add(&mut self, hand: usize, angles: &JointAngles) {
        let value = components(angles)[self.component];
        self.hands[hand].add(value);
        let [lo, hi] = self.limits_deg;
        if !(lo - LIMIT_TOLERANCE_DEG..=hi + LIMIT_TOLERANCE_DEG).contains(&value) {
            self.beyond_limits[hand] += 1;
        }
    }
}

/// How often and how far the arms were pushed apart (`collision_push_m`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PushStats {
    /// Frames with a push above zero.
    pub frames_pushed: u64,
    /// The push (mm) of those frames.
    pub push_mm: Histogram,
    /// The largest push (m).
    pub max_m: f64,
}

/// How close the two hands came ([`CONTACT_DISTANCE_M`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ContactStats {
    /// The contact threshold (m): [`CONTACT_DISTANCE_M`].
    pub contact_distance_m: f64,
    /// Frames whose closest vertices of the two hands are nearer than it.
    pub frames_in_contact: u64,
    /// The distance (mm) between the closest vertices of the two hands; frames farther than
    /// [`GAP_RANGE_MM`] are in `above`.
    pub gap_mm: Histogram,
}

/// The scene parameters of the frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneStats {
    /// `scene.skin.melanin` (0 very light, 1 very dark skin).
    pub melanin: Histogram,
    /// `scene.skin.haemoglobin` (redness).
    pub haemoglobin: Histogram,
    /// Frames per environment map id ([`SKY`] for a sky, [`DEFAULT_WORLD`] for neither); every id of the dataset's
    /// configuration is listed, used or not.
    pub environments: BTreeMap<String, u64>,
    /// Frames per background plate id (frames without a plate are not counted).
    pub plates: BTreeMap<String, u64>,
    /// Frames with sleeves over the forearms.
    pub sleeves: u64,
}

/// Everything [`dataset_stats`] counts; see the module docs for where each number comes from.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatasetStats {
    /// Frames counted.
    pub frames: u64,
    /// Shards read.
    pub shards: u64,
    /// Per camera, in the rig's order (taken from the first frame; every frame must agree).
    pub cameras: Vec<CameraStats>,
    /// Per movable degree of freedom of the hand skeleton.
    pub joint_angles: Vec<JointAngleStats>,
    /// The arm push.
    pub push: PushStats,
    /// Hand–hand contact.
    pub contact: ContactStats,
    /// Skin, environment, sleeves, plates.
    pub scene: SceneStats,
}

/// Rates derived from [`DatasetStats`]' counts, each a share of the frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rates {
    /// Frames with a push.
    pub push: f64,
    /// Frames with hand–hand contact.
    pub contact: f64,
    /// Frames with sleeves.
    pub sleeve: f64,
    /// Per camera.
    pub cameras: Vec<CameraRates>,
}

/// One camera's rates, `[h]` per hand.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraRates {
    /// The camera's name.
    pub name: String,
    /// Share of frames in which keypoint `[h][k]` is visible.
    pub visible: [[f64; JOINTS_PER_HAND]; HANDS],
    /// The mean of `visible` over the 21 keypoints.
    pub visible_mean: [f64; HANDS],
    /// Share of frames in which keypoint `[h][k]` projects inside the image.
    pub in_image: [[f64; JOINTS_PER_HAND]; HANDS],
    /// Share of frames in which the hand has a bounding box.
    pub bbox_present: [f64; HANDS],
}

impl DatasetStats {
    /// Nothing counted yet; `environments` are the environment map ids the dataset was made
    /// with, so that unused ones show as zero.
    pub fn new(environments: &[String]) -> Self {
        DatasetStats {
            frames: 0,
            shards: 0,
            cameras: Vec::new(),
            joint_angles: JointAngleStats::all(),
            push: PushStats { frames_pushed: 0, push_mm: Histogram::new(0.0, PUSH_RANGE_MM, 40), max_m: 0.0 },
            contact: ContactStats { contact_distance_m: CONTACT_DISTANCE_M, frames_in_contact: 0, gap_mm: Histogram::new(0.0, GAP_RANGE_MM, 25) },
            scene: SceneStats {
                melanin: Histogram::new(0.0, 1.0, 20),
                haemoglobin: Histogram::new(0.0, 1.0, 20),
                environments: environments.iter().map(|id| (id.clone(), 0)).collect(),
                plates: BTreeMap::new(),
                sleeves: 0,
            },
        }
    }

    /// Counts one sample: its `json` and `verts.npy` members (no image is decoded).
    pub fn add_sample(&mut self, sample: &Sample) -> Result<(), DatasetError> {
        let labels: FrameLabels = sample.labels()?;
        let verts = sample.verts()?;
        self.add_frame(&labels, &verts).map_err(|detail| DatasetError::Labels { file: None, key: sample.key(), detail })
    }

    /// Counts one frame's labels and vertices; `Err` says what does not fit (a camera layout
    /// that differs from the frames before, a skeleton of another size).
    pub fn add_frame(&mut self, labels: &FrameLabels, verts: &[Vec<[f32; 3]>; HANDS]) -> Result<(), String> {
        if self.cameras.is_empty() {
            self.cameras = labels.cameras.iter().map(|c| CameraStats::new(&c.name, c.width, c.height)).collect();
        }
        let layout =
            |cameras: &mut dyn Iterator<Item = (&str, u32, u32)>| cameras.map(|(n, w, h)| format!("{n} {w}×{h}")).collect::<Vec<_>>().join(", ");
        if labels.cameras.len() != self.cameras.len()
            || labels.cameras.iter().zip(&self.cameras).any(|(a, b)| (&a.name, a.width, a.height) != (&b.name, b.width, b.height))
        {
            return Err(format!(
                "its cameras ({}) differ from the earlier frames' ({})",
                layout(&mut labels.cameras.iter().map(|c| (c.name.as_str(), c.width, c.height))),
                layout(&mut self.cameras.iter().map(|c| (c.name.as_str(), c.width, c.height)))
            ));
        }
        for (h, hand) in labels.hands.iter().enumerate() {
            if hand.joint_angles.len() != BONE_NAMES.len() {
                return Err(format!("hand {h} has {} joint angles, expected one per bone ({})", hand.joint_angles.len(), BONE_NAMES.len()));
            }
        }
        self.frames += 1;
        for (camera, stats) in labels.cameras.iter().zip(&mut self.cameras) {
            for h in 0..HANDS {
                let points = &camera.keypoints_2d[h];
                stats.wrist[h].add(points[0], camera.width, camera.height);
                for (k, point) in points.iter().enumerate() {
                    stats.visible[h][k] += u64::from(camera.keypoints_visible[h][k]);
                    stats.in_image[h][k] += u64::from(point.is_some_and(|p| in_image(p, camera.width, camera.height)));
                }
                if let Some([x0, y0, x1, y1]) = camera.bbox[h] {
                    stats.bbox_present[h] += 1;
                    stats.bbox_side_px[h].add((x1 - x0).max(y1 - y0));
                }
            }
        }
        for joint in &mut self.joint_angles {
            for (h, hand) in labels.hands.iter().enumerate() {
                joint.add(h, &hand.joint_angles[joint.bone]);
            }
        }
        let push = labels.collision_push_m;
        if push > 0.0 {
            self.push.frames_pushed += 1;
            self.push.push_mm.add(push * 1e3);
        }
        self.push.max_m = self.push.max_m.max(push);
        let gap = closest_gap(&verts[0], &verts[1], GAP_RANGE_MM * 1e-3);
        self.contact.gap_mm.add(gap.map_or(f64::INFINITY, |g| g * 1e3));
        self.contact.frames_in_contact += u64::from(gap.is_some_and(|g| g < CONTACT_DISTANCE_M));
        let scene = &labels.scene;
        self.scene.melanin.add(scene.skin.melanin);
        self.scene.haemoglobin.add(scene.skin.haemoglobin);
        let environment = match scene.environment.lighting() {
            Lighting::Sky(_) => SKY,
            Lighting::Map(id) => id,
            Lighting::DefaultWorld => DEFAULT_WORLD,
        };
        *self.scene.environments.entry(environment.to_owned()).or_default() += 1;
        if let Some(plate) = &scene.plate {
            *self.scene.plates.entry(plate.clone()).or_default() += 1;
        }
        self.scene.sleeves += u64::from(scene.sleeve.is_some());
        Ok(())
    }

    /// Adds `other`'s counts to these; `Err` when the two were counted over different cameras.
    pub fn merge(&mut self, other: &DatasetStats) -> Result<(), String> {
        if self.cameras.is_empty() {
            self.cameras = other.cameras.iter().map(|c| CameraStats::new(&c.name, c.width, c.height)).collect();
        }
        if !other.cameras.is_empty() {
            if other.cameras.len() != self.cameras.len() {
                return Err(format!("{} cameras and {} cameras do not add up", self.cameras.len(), other.cameras.len()));
            }
            for (a, b) in self.cameras.iter_mut().zip(&other.cameras) {
                a.merge(b)?;
            }
        }
        self.frames += other.frames;
        self.shards += other.shards;
        for (a, b) in self.joint_angles.iter_mut().zip(&other.joint_angles) {
            for h in 0..HANDS {
                a.hands[h].merge(&b.hands[h])?;
                a.beyond_limits[h] += b.beyond_limits[h];
            }
        }
        self.push.frames_pushed += other.push.frames_pushed;
        self.push.push_mm.merge(&other.push.push_mm)?;
        self.push.max_m = self.push.max_m.max(other.push.max_m);
        self.contact.frames_in_contact += other.contact.frames_in_contact;
        self.contact.gap_mm.merge(&other.contact.gap_mm)?;
        self.scene.melanin.merge(&other.scene.melanin)?;
        self.scene.haemoglobin.merge(&other.scene.haemoglobin)?;
        for (id, n) in &other.scene.environments {
            *self.scene.environments.entry(id.clone()).or_default() += n;
        }
        for (id, n) in &other.scene.plates {
            *self.scene.plates.entry(id.clone()).or_default() += n;
        }
        self.scene.sleeves += other.scene.sleeves;
        Ok(())
    }

    /// The counts as shares of the frames (0 when there are none).
    pub fn rates(&self) -> Rates {
        let share = |n: u64| if self.frames == 0 { 0.0 } else { n as f64 / self.frames as f64 };
        let cameras = self
            .cameras
            .iter()
            .map(|c| {
                let visible = c.visible.map(|hand| hand.map(share));
                CameraRates {
                    name: c.name.clone(),
                    visible_mean: visible.map(|hand| hand.iter().sum::<f64>() / JOINTS_PER_HAND as f64),
                    visible,
                    in_image: c.in_image.map(|hand| hand.map(share)),
                    bbox_present: c.bbox_present.map(share),
                }
            })
            .collect();
        Rates { push: share(self.push.frames_pushed), contact: share(self.contact.frames_in_contact), sleeve: share(self.scene.sleeves), cameras }
    }

    /// The counts and [`rates`](Self::rates) as one JSON object (what `synthgen stats --json`
    /// prints).
    pub fn to_json(&self) -> serde_json::Value {
        let mut value = serde_json::to_value(self).expect("plain data serialises");
        value["rates"] = serde_json::to_value(self.rates()).expect("plain data serialises");
        value
    }
}

/// The distance (m) between the closest vertices of `a` and `b`, when it is under `within`.
///
/// Only the vertices of each hand within `within` of the other's bounding box can be that
/// close; those of `b` are sorted along x and swept, so hands far apart cost one pass over
/// the vertices and touching ones a small window per vertex.
pub fn closest_gap(a: &[[f32; 3]], b: &[[f32; 3]], within: f64) -> Option<f64> {
    let point = |p: &[f32; 3]| p.map(f64::from);
    let bounds = |points: &[[f32; 3]]| {
        points.iter().map(point).fold(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]), |(lo, hi), p| {
            (std::array::from_fn(|k| lo[k].min(p[k])), std::array::from_fn(|k| hi[k].max(p[k])))
        })
    };
    let near = |points: &[[f32; 3]], (lo, hi): ([f64; 3], [f64; 3])| -> Vec<[f64; 3]> {
        points.iter().map(point).filter(|p| (0..3).all(|k| p[k] >= lo[k] - within && p[k] <= hi[k] + within)).collect()
    };
    let a_near = near(a, bounds(b));
    let mut b_near = near(b, bounds(a));
    b_near.sort_by(|p, q| p[0].total_cmp(&q[0]));
    let mut best = within;
    for p in &a_near {
        let start = b_near.partition_point(|q| q[0] < p[0] - best);
        for q in &b_near[start..] {
            if q[0] > p[0] + best {
                break;
            }
            best = best.min(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt());
        }
    }
    (best < within).then_some(best)
}

/// Which shards [`dataset_stats`] reads: the dataset's `shardindex.json`, or one split.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ShardSelection {
    /// Every shard of `shardindex.json`.
    All,
    /// The shards of `splits/NAME.json`.
    Split(String),
}

/// The shards `selection` names under `root`, checking that `root` is a dataset; with the
/// directory their URLs are relative to.
pub fn selected_shards(root: &Path, selection: &ShardSelection) -> Result<(DatasetManifest, PathBuf, Vec<ShardEntry>), DatasetError> {
    let manifest = DatasetManifest::read(root)?;
    let split = match selection {
        ShardSelection::All => None,
        ShardSelection::Split(name) => Some(name.as_str()),
    };
    let path = listing_path(root, split);
    if *selection == ShardSelection::All && !path.exists() {
        return Err(DatasetError::NoIndex { root: root.to_owned() });
    }
    let index = ShardIndex::read(&path)?;
    let dir = path.parent().expect("an index file is in a directory").to_owned();
    Ok((manifest, dir, index.shardlist))
}

/// Counts every sample of the shards `selection` names in the dataset at `root`, reading
/// shards on up to `threads` threads, each into its own [`DatasetStats`] (memory: one sample
/// and one accumulator per thread), and calling `on_frame` after each sample.
///
/// Fails on the first shard that cannot be read or whose labels do not parse, naming the
/// file (and the sample); nothing is counted from a partial read.
pub fn dataset_stats(root: &Path, selection: &ShardSelection, threads: usize, on_frame: &(dyn Fn() + Sync)) -> Result<DatasetStats, DatasetError> {
    let (manifest, dir, shards) = selected_shards(root, selection)?;
    let environments: Vec<String> = manifest.config["labels"]["scene"]["hdris"]
        .as_array()
        .map(|ids| ids.iter().filter_map(|id| id.as_str().map(str::to_owned)).collect())
        .unwrap_or_default();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    // The first error by shard order, so that the message does not depend on the threads.
    let first_error: Mutex<Option<(usize, DatasetError)>> = Mutex::new(None);
    let partials: Vec<DatasetStats> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.clamp(1, shards.len().max(1)))
            .map(|_| {
                scope.spawn(|| {
                    let mut stats = DatasetStats::new(&environments);
                    while !failed.load(Ordering::Relaxed) {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(entry) = shards.get(i) else { break };
                        if let Err(e) = add_shard(&mut stats, &entry.path(&dir), on_frame) {
                            failed.store(true, Ordering::Relaxed);
                            let mut first = first_error.lock().expect("no thread panics holding it");
                            if first.as_ref().is_none_or(|(j, _)| i < *j) {
                                *first = Some((i, e));
                            }
                        }
                    }
                    stats
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("a stats thread panicked")).collect()
    });
    if let Some((_, e)) = first_error.into_inner().expect("no thread panics holding it") {
        return Err(e);
    }
    let mut total = DatasetStats::new(&environments);
    for partial in &partials {
        total.merge(partial).map_err(|detail| DatasetError::Layout { root: root.to_owned(), detail })?;
    }
    Ok(total)
}

/// Counts every sample of the shard at `path` into `stats`, then checks the end of the archive.
fn add_shard(stats: &mut DatasetStats, path: &Path, on_frame: &(dyn Fn() + Sync)) -> Result<(), DatasetError> {
    let mut reader = ShardReader::open(path)?;
    let in_file = |e: DatasetError| match e {
        DatasetError::Format(e) => DatasetError::Format(e.in_file(path)),
        DatasetError::Labels { key, detail, .. } => DatasetError::Labels { file: Some(path.to_owned()), key, detail },
        other => other,
    };
    for sample in reader.by_ref() {
        stats.add_sample(&sample?).map_err(in_file)?;
        on_frame();
    }
    reader.finish()?;
    stats.shards += 1;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_histogram_bins_its_ends_and_counts_what_is_outside() {
        let mut h = Histogram::new(0.0, 1.0, 4);
        for v in [0.0, 0.24, 0.25, 0.99, 1.0, -0.1, 1.1, f64::NAN, f64::INFINITY] {
            h.add(v);
        }
        assert_eq!((h.counts.as_slice(), h.below, h.above), ([2, 1, 0, 2].as_slice(), 2, 2));
        assert_eq!(h.total(), 9);
        let mut sum = h.clone();
        sum.merge(&h).unwrap();
        assert_eq!(sum.counts, [4, 2, 0, 4]);
        assert!(sum.merge(&Histogram::new(0.0, 2.0, 4)).is_err());
    }

    #[test]
    fn the_closest_gap_is_the_nearest_pair_and_nothing_beyond_the_range() {
        let a = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.05, 0.0]];
        let b = [[0.13, 0.0, 0.004], [0.5, 0.0, 0.0], [0.2, 0.06, 0.0]];
        let gap = closest_gap(&a, &b, 0.05).unwrap();
        // The brute-force answer.
        let brute = a
            .iter()
            .flat_map(|p| b.iter().map(move |q| (0..3).map(|k| f64::from(p[k] - q[k]).powi(2)).sum::<f64>().sqrt()))
            .fold(f64::INFINITY, f64::min);
        assert!((gap - brute).abs() < 1e-9 && (gap - 0.01).abs() < 1e-6, "{gap} {brute}");
        assert_eq!(closest_gap(&a, &[[1.0, 1.0, 1.0]], 0.05), None);
    }

    #[test]
    fn every_movable_joint_has_its_own_anatomical_name() {
        let joints = JointAngleStats::all();
        let mut names: Vec<String> = joints.iter().map(|j| format!("{} {}", j.joint, j.dof)).collect();
        assert!(joints.iter().all(|j| !j.joint.starts_with("finger") && !j.joint.starts_with("metacarpal")), "{names:?}");
        names.sort();
        names.dedup();
        assert_eq!(names.len(), joints.len());
        assert_eq!(joint_name("finger1-1"), "thumb CMC");
        assert_eq!(joint_name("finger2-3"), "index DIP");
        assert_eq!(joint_name("metacarpal4"), "little CMC");
        // Every degree of freedom with a range in JOINT_LIMITS, and no other.
        let movable = JOINT_LIMITS.iter().flat_map(ranges).filter(|(lo, hi)| lo < hi).count();
        assert_eq!(joints.len(), movable);
    }
}
