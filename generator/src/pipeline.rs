//! `synthgen render` end to end: each frame's labels (Rust), its pixels (Blender workers),
//! and the shards they go into (`dataset_spec`).
//!
//! Frames are generated lazily, in order, as render workers become free, so at most one
//! frame per worker is in flight. Workers finish frames out of order; finished samples wait
//! in a small buffer and are written in frame order, one shard per sequence, each shard
//! renamed into place when its last frame is in ([`ShardWriter`]). A killed run leaves
//! complete shards and temporaries only, and re-running resumes (see [`crate::dataset`]).

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset_spec::{DepthMap, Member, RgbFormat, Sample, SampleKey, ShardWriter};
use indicatif::ProgressBar;
use rand::RngCore;
use rayon::prelude::*;

use crate::dataset::DatasetPlan;
use crate::labels::{FrameLabels, LabelGenerator};
use crate::random::{stream, Tag};
use crate::render::look::{skin_params, world_params};
use crate::render::{CameraFrame, FrameRequest, OutputPaths, PoolEvent, PoolSummary, RenderPool};
use crate::rig::blender::blender_camera;
use crate::rig::Rig;

/// The dataset sample of a frame's labels alone (verts, joints, json).
pub fn label_sample(labels: &FrameLabels) -> Result<Sample> {
    let mut sample = Sample::new(SampleKey::new(labels.sequence, labels.frame)?);
    sample.set_verts(&labels.vertices)?;
    sample.set_joints(&labels.keypoints.map(|hand| hand.to_vec()))?;
    sample.set_labels(labels)?;
    Ok(sample)
}

/// What turns labels into pixels: the pool of workers, the rig they were set up with, the
/// environment maps by id, and where the workers' files land before they go into a shard.
pub struct PixelStage<'a> {
    pub pool: &'a RenderPool,
    pub rig: &'a Rig,
    pub hdris: &'a BTreeMap<String, PathBuf>,
    /// Background plates by id.
    pub plates: &'a BTreeMap<String, PathBuf>,
    pub image_format: RgbFormat,
    /// A scratch directory; every frame's files are removed once they are in its sample.
    pub staging: PathBuf,
    /// The dataset's master seed, which Cycles' noise seeds derive from.
    pub seed: u64,
}

impl PixelStage<'_> {
    /// The worker request of a frame: both hands' vertices, the sequence's skin and world,
    /// and every camera with its own Cycles seed, at the pose its labels were computed from
    /// (the rig's camera at the labels' exact head pose, not a pose re-fitted to `T_cam_world`).
    pub fn request(&self, frame_id: u64, labels: &FrameLabels) -> Result<FrameRequest> {
        let environment = &labels.scene.environment;
        let id = environment.hdri.as_deref().context("the scene has no environment map; rendering needs one (an HDRI id)")?;
        let hdri = self.hdris.get(id).with_context(|| format!("environment map `{id}` of the labels is not among the maps of this run"))?;
        let plate = match &labels.scene.plate {
            Some(id) => Some(
                self.plates.get(id).with_context(|| format!("background plate `{id}` of the labels is not among the plates of this run"))?.clone(),
            ),
            None => None,
        };
        let skin = skin_params(&labels.scene.skin, labels.scene.sleeve.as_ref());
        let cameras = self
            .rig
            .cameras()
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let world_from_camera = self.rig.world_from_camera(camera, &labels.head);
                let file = |suffix: &str| self.staging.join(format!("f{frame_id}-cam{c}-{suffix}"));
                Ok(CameraFrame {
                    blender: blender_camera(camera, &world_from_camera)?,
                    seed: cycles_seed(self.seed, labels.sequence, labels.frame, c),
                    outputs: OutputPaths {
                        rgb: file(&format!("rgb.{}", self.image_format.extension())),
                        depth: file("depth.exr"),
                        mask: file("mask.png"),
                    },
                })
            })
            .collect::<Result<_>>()?;
        Ok(FrameRequest {
            frame_id,
            positions: labels.vertices.to_vec(),
            skins: vec![skin.clone(), skin],
            world: world_params(environment, &labels.scene.white_balance, hdri.clone(), plate),
            cameras,
        })
    }

    /// The full sample of a rendered frame: its labels and every camera's files, re-encoded
    /// in the dataset's formats and checked against the camera's size. Removes the files.
    pub fn sample(&self, labels: &FrameLabels, request: &FrameRequest) -> Result<Sample> {
        let mut sample = label_sample(labels)?;
        for (c, (frame, camera)) in request.cameras.iter().zip(&labels.cameras).enumerate() {
            let c = u8::try_from(c).context("more than 255 cameras")?;
            let OutputPaths { rgb, depth, mask } = &frame.outputs;
            let size = (camera.width, camera.height);
            let rgb_image = image::open(rgb).with_context(|| format!("reading the worker's image {}", rgb.display()))?.to_rgb8();
            let mask_image = image::open(mask).with_context(|| format!("reading the worker's mask {}", mask.display()))?.to_luma8();
            let depth_map = read_depth(depth)?;
            for (what, got) in [("image", rgb_image.dimensions()), ("mask", mask_image.dimensions()), ("depth", (depth_map.width, depth_map.height))]
            {
                anyhow::ensure!(got == size, "camera {}: the worker's {what} is {}×{}, expected {}×{}", camera.name, got.0, got.1, size.0, size.1);
            }
            match self.image_format {
                // Lossless: re-encoded by the dataset's own deterministic PNG encoder.
                RgbFormat::Png => sample.set_rgb(c, RgbFormat::Png, &rgb_image)?,
                // The worker's JPEG as it is: decoding and encoding again would lose quality twice.
                RgbFormat::Jpeg => {
                    let bytes = std::fs::read(rgb).with_context(|| format!("reading the worker's image {}", rgb.display()))?;
                    sample.insert(Member::Rgb { camera: c, format: RgbFormat::Jpeg }, bytes);
                }
            }
            sample.set_mask(c, &mask_image)?;
            sample.set_depth(c, &depth_map)?;
            for path in [rgb, depth, mask] {
                std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()))?;
            }
        }
        Ok(sample)
    }
}

/// The Cycles seed of camera `camera` in a frame: distinct per frame and camera, a function
/// of the master seed and the frame's identity only (so a resumed run renders the same
/// noise, and two datasets of different seeds different noise). Cycles' seed is a
/// non-negative `int`.
fn cycles_seed(seed: u64, sequence: u32, frame: u32, camera: usize) -> u32 {
    stream(seed, Tag::Render, &[u64::from(sequence), u64::from(frame), camera as u64]).next_u32() & 0x7FFF_FFFF
}

/// The worker's depth: a single-channel float32 EXR.
fn read_depth(path: &Path) -> Result<DepthMap> {
    let context = || format!("reading the worker's depth {}", path.display());
    let bytes = std::fs::read(path).with_context(context)?;
    Ok(dataset_spec::codec::decode_single_channel(&bytes).with_context(context)?.1)
}

/// `w0 212 frames 810 MiB | w1 starting`: what each worker slot is doing.
fn worker_states(workers: &[(u32, Option<u64>)]) -> String {
    let state = |(slot, (frames, rss)): (usize, &(u32, Option<u64>))| match (frames, rss) {
        (0, _) => format!("w{slot} starting"),
        (n, Some(bytes)) => format!("w{slot} {n} frames {} MiB", bytes >> 20),
        (n, None) => format!("w{slot} {n} frames"),
    };
    workers.iter().enumerate().map(state).collect::<Vec<_>>().join(" | ")
}

/// Shards written as samples arrive in frame order; a shard is finished as soon as its last
/// frame is in.
struct ShardSink<'a> {
    out: &'a Path,
    plan: &'a DatasetPlan,
    members: &'a [Member],
    open: Option<(u32, ShardWriter)>,
}

impl ShardSink<'_> {
    fn write(&mut self, sample: &Sample) -> Result<()> {
        let sequence = sample.key().sequence();
        if self.open.as_ref().is_none_or(|(s, _)| *s != sequence) {
            anyhow::ensure!(self.open.is_none(), "internal: sequence {sequence} started before the previous shard was complete");
            self.open = Some((sequence, ShardWriter::create(self.out, sequence, self.members)?));
        }
        let (_, writer) = self.open.as_mut().expect("opened above");
        writer.write_sample(sample)?;
        if writer.nsamples() == u64::from(self.plan.frames_in(sequence).context("sequence outside the plan")?) {
            let (_, writer) = self.open.take().expect("open");
            writer.finish()?;
        }
        Ok(())
    }
}

/// Writes the shards of `sequences`: labels only when `pixels` is `None`, else rendered (and
/// then returns the pool's totals). `progress` counts frames.
pub fn write_shards(
    out: &Path,
    plan: &DatasetPlan,
    sequences: &[u32],
    generator: &LabelGenerator,
    members: &[Member],
    pixels: Option<&PixelStage>,
    progress: &ProgressBar,
) -> Result<Option<PoolSummary>> {
    let frames_of = |s: u32| {
        let n = plan.frames_in(s).expect("planned sequences have frames") as usize;
        generator.sequence_frames(s).take(n)
    };
    let Some(pixels) = pixels else {
        // Labels alone: a sequence is a shard and a pure function of the seed, so sequences
        // are made on all cores at once, each into its own shard.
        sequences.par_iter().try_for_each(|&s| -> Result<()> {
            let mut sink = ShardSink { out, plan, members, open: None };
            for labels in frames_of(s) {
                sink.write(&label_sample(&labels?)?)?;
                progress.inc(1);
            }
            Ok(())
        })?;
        return Ok(None);
    };
    let mut sink = ShardSink { out, plan, members, open: None };
    let frames = sequences.iter().flat_map(|&s| frames_of(s));

    // Pool thread only: the frame source and the event handler share these.
    struct InFlight {
        frames: HashMap<u64, (FrameLabels, FrameRequest)>,
        done: BTreeMap<u64, Sample>,
        next_to_write: u64,
        error: Option<anyhow::Error>,
    }
    let state = RefCell::new(InFlight { frames: HashMap::new(), done: BTreeMap::new(), next_to_write: 0, error: None });
    let requests = frames.enumerate().map_while(|(id, labels)| {
        let id = id as u64;
        let made = labels.map_err(anyhow::Error::from).and_then(|labels| Ok((pixels.request(id, &labels)?, labels)));
        let mut s = state.borrow_mut();
        if s.error.is_some() {
            return None;
        }
        match made {
            Ok((request, labels)) => {
                s.frames.insert(id, (labels, request.clone()));
                Some(request)
            }
            Err(e) => {
                s.error = Some(e);
                None
            }
        }
    });
    let mut on_done = |id: u64| -> Result<()> {
        let mut s = state.borrow_mut();
        let (labels, request) = s.frames.remove(&id).context("internal: a frame finished that was not sent")?;
        let sample = pixels.sample(&labels, &request)?;
        s.done.insert(id, sample);
        loop {
            let next = s.next_to_write;
            let Some(sample) = s.done.remove(&next) else { break };
            sink.write(&sample)?;
            s.next_to_write += 1;
            progress.inc(1);
        }
        Ok(())
    };
    // Per worker slot, for the progress bar's prefix: frames since its start and its memory.
    let mut workers: Vec<(u32, Option<u64>)> = vec![(0, None); pixels.pool.config().workers];
    let rendered = pixels.pool.render(requests, |event| {
        match event {
            PoolEvent::FrameRendered { slot, done } => {
                workers[*slot] = (workers[*slot].0 + 1, done.rss_bytes);
                if let Err(e) = on_done(done.frame_id) {
                    state.borrow_mut().error.get_or_insert(e);
                }
            }
            PoolEvent::FrameFailed { frame_id, attempt, error, .. } => {
                progress.suspend(|| eprintln!("frame {frame_id}: try {attempt} failed, retrying on a fresh worker: {error}"));
            }
            PoolEvent::WorkerStarted { slot, .. } => workers[*slot] = (0, None),
        }
        progress.set_prefix(worker_states(&workers));
    });
    if let Some(error) = state.into_inner().error {
        return Err(error);
    }
    let summary = rendered?;
    anyhow::ensure!(sink.open.is_none(), "internal: the last shard was left incomplete");
    Ok(Some(summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycles_seeds_differ_per_master_seed_frame_and_camera() {
        let base = cycles_seed(1, 3, 5, 0);
        assert_eq!(base, cycles_seed(1, 3, 5, 0));
        for other in [cycles_seed(2, 3, 5, 0), cycles_seed(1, 4, 5, 0), cycles_seed(1, 3, 6, 0), cycles_seed(1, 3, 5, 1)] {
            assert_ne!(base, other);
        }
        assert!((0..64).all(|s| i32::try_from(cycles_seed(s, 0, 0, 0)).is_ok()), "Cycles' seed is a non-negative int");
    }
}
