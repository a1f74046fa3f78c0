//! `synthgen render` end to end: each frame's labels (Rust), its pixels (Blender workers),
//! and the shards they go into (`dataset_spec`).
//!
//! Frames are generated lazily, in order, as render workers become free, so at most one
//! frame per worker is in flight. Workers finish frames out of order; finished samples wait
//! in a small buffer and are written in frame order, one shard per sequence, each shard
//! renamed into place when its last frame is in ([`ShardWriter`]). A killed run leaves
//! complete shards and temporaries only, and re-running resumes (see [`crate::dataset`]).
//!
//! Pixels come through the [`PixelSource`] trait, which [`RenderPool`] implements: the
//! ordering and shard logic here is tested with a fake source, without Blender.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset_spec::{DepthMap, Lighting, Member, RgbFormat, Sample, SampleKey, ShardInfo, ShardWriter};
use indicatif::ProgressBar;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::RngCore;
use rayon::prelude::*;

use crate::dataset::DatasetPlan;
use crate::labels::{LabelGenerator, LabelledFrame};
use crate::random::{stream, Tag};
use crate::render::camera::blender_camera;
use crate::render::look::{sensor_params, shirt_params, skin_params, world_params};
use crate::render::{CameraFrame, FrameRequest, OutputPaths, PoolEvent, PoolSummary, RenderError, RenderPool};
use crate::rig::Rig;

/// The dataset sample of a frame's labels alone (verts, joints, json).
pub fn label_sample(frame: &LabelledFrame) -> Result<Sample> {
    let mut sample = Sample::new(SampleKey::new(frame.labels.sequence, frame.labels.frame)?);
    sample.set_verts(&frame.vertices)?;
    sample.set_joints(&frame.keypoints.map(|hand| hand.to_vec()))?;
    sample.set_labels(&frame.labels)?;
    Ok(sample)
}

/// What renders frame requests into files: the seam between this pipeline and Blender.
///
/// [`RenderPool`] is the real one; the pipeline needs only this, so that its reorder buffer
/// and shard completion can be tested with a source that writes files itself.
pub trait PixelSource {
    /// Frames rendered at once, one per slot: every event's `slot` is below this.
    fn slots(&self) -> usize;

    /// Renders every request of `frames`, taken lazily (one when a slot is free), writing
    /// each camera's files at the request's [`OutputPaths`] and calling `on_event` on this
    /// thread for each event (a frame counts as done at its [`PoolEvent::FrameRendered`]).
    /// An error stops the run.
    fn render(&self, frames: &mut dyn Iterator<Item = FrameRequest>, on_event: &mut dyn FnMut(&PoolEvent)) -> Result<PoolSummary, RenderError>;
}

impl PixelSource for RenderPool {
    fn slots(&self) -> usize {
        self.config().workers
    }

    fn render(&self, frames: &mut dyn Iterator<Item = FrameRequest>, on_event: &mut dyn FnMut(&PoolEvent)) -> Result<PoolSummary, RenderError> {
        RenderPool::render(self, frames, on_event)
    }
}

/// The image files a run's labels name by id (the ids of its scene config), resolved.
#[derive(Debug, Default)]
pub struct SceneFiles {
    /// Environment maps (none with `--labels-only`).
    pub hdris: BTreeMap<String, PathBuf>,
    /// Background plates.
    pub plates: BTreeMap<String, PathBuf>,
    /// Skin albedo maps in the templates' UV layout.
    pub skin_textures: BTreeMap<String, PathBuf>,
}

/// The file of `id` in `files`, or an error naming it as a `what` the labels refer to.
fn file_of(files: &BTreeMap<String, PathBuf>, what: &str, id: &str) -> Result<PathBuf> {
    files.get(id).cloned().with_context(|| format!("{what} `{id}` of the labels is not among the {what}s of this run"))
}

/// What turns labels into pixels: the source of pixels, the rig it was set up with, the
/// scene's image files by id, and where the source's files land before they go into a shard.
pub struct PixelStage<'a> {
    /// What renders the requests: a [`RenderPool`], or a fake in tests.
    pub source: &'a dyn PixelSource,
    /// The rig whose cameras the source was set up with, in the same order; each frame's
    /// camera poses come from it and the frame's head pose.
    pub rig: &'a Rig,
    /// The environment maps, plates and skin textures the labels name.
    pub files: &'a SceneFiles,
    /// The RGB encoding the source writes and the shards store; JPEG files go in as written.
    pub image_format: RgbFormat,
    /// A scratch directory; every frame's files are removed once they are in its sample.
    pub staging: PathBuf,
    /// The dataset's master seed, which Cycles' noise seeds derive from.
    pub seed: u64,
    /// Whether the source blurs the images by motion ([`crate::render::RenderSettings::motion_blur`]):
    /// then each request carries its meshes' velocities.
    pub motion_blur: bool,
}

impl PixelStage<'_> {
    /// The worker request of a frame: both hands' vertices, the sequence's skin and world,
    /// and every camera with its own Cycles seed, at the pose its labels were computed from
    /// (the rig's camera at the labels' exact head pose, not a pose re-fitted to `T_cam_world`),
    /// with `velocities` ([`FrameRequest::velocities`]).
    pub fn request(&self, frame_id: u64, frame: &LabelledFrame, velocities: Velocities) -> Result<FrameRequest> {
        let scene = &frame.labels.scene;
        let environment = &scene.environment;
        let hdri = match environment.lighting() {
            Lighting::Sky(_) => None,
            Lighting::Map(id) => Some(file_of(&self.files.hdris, "environment map", id)?),
            Lighting::DefaultWorld => anyhow::bail!("the scene has neither an environment map nor a sky; rendering needs one"),
        };
        let plate = scene.plate.as_deref().map(|id| file_of(&self.files.plates, "background plate", id)).transpose()?;
        let texture = scene.skin.texture.as_deref().map(|id| file_of(&self.files.skin_textures, "skin texture", id)).transpose()?;
        let skin = skin_params(&scene.skin, scene.sleeve.as_ref(), texture);
        let cameras = self
            .rig
            .cameras()
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let world_from_camera = self.rig.world_from_camera(camera, &frame.head);
                let file = |suffix: &str| self.staging.join(format!("f{frame_id}-cam{c}-{suffix}"));
                Ok(CameraFrame {
                    blender: blender_camera(camera, &world_from_camera)?,
                    seed: frame_seed(self.seed, Tag::Render, frame.labels.sequence, frame.labels.frame, c),
                    noise_seed: frame_seed(self.seed, Tag::SensorNoise, frame.labels.sequence, frame.labels.frame, c),
                    outputs: OutputPaths {
                        rgb: file(&format!("rgb.{}", self.image_format.extension())),
                        depth: file("depth.exr"),
                        mask: file("mask.png"),
                    },
                })
            })
            .collect::<Result<_>>()?;
        let positions: Vec<_> = scene_positions(frame).cloned().collect();
        // The torso, the last mesh where there is one, wears the shirt; hands and arms the skin.
        let mut skins = vec![skin; positions.len()];
        if frame.torso.is_some() {
            let shirt = scene.shirt.as_ref().context("the scene has a torso but no shirt for it (a dataset before spec version 8)")?;
            let last = skins.last_mut().expect("the torso is a mesh");
            *last = shirt_params(last, shirt);
        }
        Ok(FrameRequest {
            frame_id,
            skins,
            positions,
            velocities,
            world: world_params(environment, &scene.white_balance, hdri, plate),
            sensor: sensor_params(&scene.sensor),
            cameras,
        })
    }

    /// The full sample of a rendered frame: its labels and every camera's files, re-encoded
    /// in the dataset's formats and checked against the camera's size. Removes the files.
    pub fn sample(&self, frame: &LabelledFrame, request: &FrameRequest) -> Result<Sample> {
        let mut sample = label_sample(frame)?;
        for (c, (output, camera)) in request.cameras.iter().zip(&frame.labels.cameras).enumerate() {
            let c = u8::try_from(c).context("more than 255 cameras")?;
            let OutputPaths { rgb, depth, mask } = &output.outputs;
            let size = (camera.width, camera.height);
            let rgb_image = image::open(rgb).with_context(|| format!("reading the worker's image {}", rgb.display()))?;
            let mask_image = image::open(mask).with_context(|| format!("reading the worker's mask {}", mask.display()))?.to_luma8();
            let depth_map = read_depth(depth)?;
            for (what, got) in [
                ("image", (rgb_image.width(), rgb_image.height())),
                ("mask", mask_image.dimensions()),
                ("depth", (depth_map.width, depth_map.height)),
            ] {
                anyhow::ensure!(got == size, "camera {}: the worker's {what} is {}×{}, expected {}×{}", camera.name, got.0, got.1, size.0, size.1);
            }
            match self.image_format {
                // Lossless: re-encoded by the dataset's own deterministic PNG encoder, in the
                // channels the worker wrote (one for a monochrome rig).
                RgbFormat::Png => match rgb_image {
                    image::DynamicImage::ImageLuma8(grey) => sample.set_grey(c, RgbFormat::Png, &grey)?,
                    colour => sample.set_rgb(c, RgbFormat::Png, &colour.to_rgb8())?,
                },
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

/// Per mesh of a frame's scene and vertex, its velocity ([`FrameRequest::velocities`]).
type Velocities = Vec<Vec<[f32; 3]>>;

/// The vertices of every mesh of a frame's scene ([`crate::render::MeshSetup::scene_meshes`]):
/// the hands, then the arms there are, then the torso if there is one.
fn scene_positions(frame: &LabelledFrame) -> impl Iterator<Item = &Vec<[f32; 3]>> {
    frame.vertices.iter().chain(frame.arms.iter().filter(|arm| !arm.is_empty())).chain(frame.torso.as_ref())
}

/// A frame's scene meshes in its head's frame: what motion relative to the cameras is a
/// difference of.
struct HeadRelative {
    sequence: u32,
    positions: Vec<Vec<Vector3<f64>>>,
}

impl HeadRelative {
    fn of(frame: &LabelledFrame) -> HeadRelative {
        let head_from_world = frame.head.inverse();
        let positions = scene_positions(frame)
            .map(|mesh| mesh.iter().map(|p| head_from_world * Point3::new(p[0].into(), p[1].into(), p[2].into())).map(|p| p.coords).collect())
            .collect();
        HeadRelative { sequence: frame.labels.sequence, positions }
    }
}

/// Per mesh and vertex, the velocity (m per frame) of `now`'s meshes relative to the head,
/// in the world frame at `head` (now's pose), so that a camera fixed in the world where the
/// frame's camera is sees the motion the head-mounted one does: the central difference of the
/// frames before and after in the same sequence, one-sided at its ends, zero for a sequence
/// of one frame.
fn head_relative_velocities(before: Option<&HeadRelative>, now: &HeadRelative, after: Option<&HeadRelative>, head: &Isometry3<f64>) -> Velocities {
    let span = f64::from(u8::from(before.is_some()) + u8::from(after.is_some())).max(1.0);
    let (from, to) = (before.unwrap_or(now), after.unwrap_or(now));
    from.positions
        .iter()
        .zip(&to.positions)
        .map(|(a, b)| a.iter().zip(b).map(|(a, b)| (head.rotation * (b - a) / span).map(|x| x as f32).into()).collect())
        .collect()
}

/// Each frame with its meshes' velocities ([`head_relative_velocities`]) where `blur` asks
/// for them, else with none. Keeps one frame's meshes from before and looks one frame ahead.
fn with_velocities<E>(
    frames: impl Iterator<Item = Result<LabelledFrame, E>>,
    blur: bool,
) -> impl Iterator<Item = Result<(LabelledFrame, Velocities), E>> {
    let mut frames = frames.peekable();
    // The last frame's meshes, and this frame's, made when the last one looked ahead.
    let (mut before, mut ahead): (Option<HeadRelative>, Option<HeadRelative>) = (None, None);
    std::iter::from_fn(move || {
        let frame = match frames.next()? {
            Ok(frame) => frame,
            Err(e) => return Some(Err(e)),
        };
        if !blur {
            return Some(Ok((frame, Vec::new())));
        }
        let now = ahead.take().unwrap_or_else(|| HeadRelative::of(&frame));
        let after = match frames.peek() {
            Some(Ok(next)) if next.labels.sequence == now.sequence => Some(HeadRelative::of(next)),
            _ => None,
        };
        let previous = before.take().filter(|b| b.sequence == now.sequence);
        let velocities = head_relative_velocities(previous.as_ref(), &now, after.as_ref(), &frame.head);
        (before, ahead) = (Some(now), after);
        Some(Ok((frame, velocities)))
    })
}

/// A seed of camera `camera` in a frame (`tag`: Cycles' sampling or the sensor noise):
/// distinct per frame and camera, a function of the master seed and the frame's identity
/// only (so a resumed run renders the same noise, and two datasets of different seeds
/// different noise). Non-negative as an `int`, which Cycles' seed is.
fn frame_seed(seed: u64, tag: Tag, sequence: u32, frame: u32, camera: usize) -> u32 {
    stream(seed, tag, &[u64::from(sequence), u64::from(frame), camera as u64]).next_u32() & 0x7FFF_FFFF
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
    finished: Vec<ShardInfo>,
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
            self.finished.push(writer.finish()?);
        }
        Ok(())
    }
}

/// What [`write_shards`] wrote.
#[derive(Debug)]
pub struct Written {
    /// The finished shards, as their writers saw them (an index need not read them again).
    pub shards: Vec<ShardInfo>,
    /// The render pool's totals; `None` for labels only.
    pub pool: Option<PoolSummary>,
}

/// Writes the shards of `sequences`: labels only when `pixels` is `None`, else rendered.
/// `progress` counts frames.
pub fn write_shards(
    out: &Path,
    plan: &DatasetPlan,
    sequences: &[u32],
    generator: &LabelGenerator,
    members: &[Member],
    pixels: Option<&PixelStage>,
    progress: &ProgressBar,
) -> Result<Written> {
    let frames_of = |s: u32| {
        let n = plan.frames_in(s).expect("planned sequences have frames") as usize;
        generator.sequence_frames(s).take(n)
    };
    let Some(pixels) = pixels else {
        // Labels alone: a sequence is a shard and a pure function of the seed, so sequences
        // are made on all cores at once, each into its own shard.
        let shards = sequences.par_iter().map(|&s| -> Result<Vec<ShardInfo>> {
            let mut sink = ShardSink { out, plan, members, open: None, finished: Vec::new() };
            for frame in frames_of(s) {
                sink.write(&label_sample(&frame?)?)?;
                progress.inc(1);
            }
            Ok(sink.finished)
        });
        return Ok(Written { shards: shards.collect::<Result<Vec<_>>>()?.concat(), pool: None });
    };
    let mut sink = ShardSink { out, plan, members, open: None, finished: Vec::new() };
    let frames = with_velocities(sequences.iter().flat_map(|&s| frames_of(s)), pixels.motion_blur);

    // Pool thread only: the frame source and the event handler share these.
    struct InFlight {
        frames: HashMap<u64, (LabelledFrame, FrameRequest)>,
        done: BTreeMap<u64, Sample>,
        next_to_write: u64,
        error: Option<anyhow::Error>,
    }
    let state = RefCell::new(InFlight { frames: HashMap::new(), done: BTreeMap::new(), next_to_write: 0, error: None });
    let mut requests = frames.enumerate().map_while(|(id, frame)| {
        let id = id as u64;
        let made = frame.map_err(anyhow::Error::from).and_then(|(frame, velocities)| Ok((pixels.request(id, &frame, velocities)?, frame)));
        let mut s = state.borrow_mut();
        if s.error.is_some() {
            return None;
        }
        match made {
            Ok((request, frame)) => {
                s.frames.insert(id, (frame, request.clone()));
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
        let (frame, request) = s.frames.remove(&id).context("internal: a frame finished that was not sent")?;
        let sample = pixels.sample(&frame, &request)?;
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
    let mut workers: Vec<(u32, Option<u64>)> = vec![(0, None); pixels.source.slots()];
    let rendered = pixels.source.render(&mut requests, &mut |event| {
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
    Ok(Written { shards: sink.finished, pool: Some(summary) })
}

#[cfg(test)]
mod tests {
    use std::sync::OnceLock;

    use dataset_spec::{shard_path, ShardReader};
    use image::{GrayImage, Rgb, RgbImage};

    use super::*;
    use crate::assets::{HandAsset, HandSide};
    use crate::labels::{LabelConfig, LabelError};
    use crate::motion::keyframes::KeyPoseLibrary;
    use crate::poses::default_key_poses;
    use crate::render::{FrameDone, WorkerError};

    /// Frames of every sequence but the last (which has the remainder).
    const SEQUENCE_FRAMES: u32 = 3;
    /// The only environment map id of the fake scenes.
    const HDRI: &str = "fake-map";

    struct Fixture {
        assets: [HandAsset; 2],
        library: KeyPoseLibrary,
        rig: Rig,
        config: LabelConfig,
    }

    fn fixture() -> &'static Fixture {
        static F: OnceLock<Fixture> = OnceLock::new();
        F.get_or_init(|| {
            let mut config = LabelConfig::default();
            config.motion.sequence_length = SEQUENCE_FRAMES;
            config.scene.hdris = vec![HDRI.to_owned()];
            Fixture {
                assets: [HandAsset::default_hand(HandSide::Left).unwrap(), HandAsset::default_hand(HandSide::Right).unwrap()],
                library: KeyPoseLibrary::new(&default_key_poses()).unwrap(),
                // Tiny images: the fake writes every pixel of every camera.
                rig: crate::rig::preset("stereo-headset").unwrap().scaled(0.025).unwrap(),
                config,
            }
        })
    }

    /// How the fake source goes wrong, at one frame.
    #[derive(Clone, Copy)]
    enum Fault {
        /// The frame fails for good, as a frame does after its last try on a fresh worker.
        Fails(u64),
        /// The frame's image comes back one pixel too wide, which reading its sample rejects.
        WrongSize(u64),
    }

    /// A pixel source without Blender. It takes requests `WINDOW` at a time and finishes each
    /// window in reverse order, so every frame but a window's first waits for earlier ones;
    /// it writes tiny valid files of each camera's size, every RGB pixel set to the frame id.
    /// After each finished frame it notes which sequences' shards are under their final name.
    struct FakeSource {
        out: PathBuf,
        sequences: Vec<u32>,
        fault: Option<Fault>,
        /// Frame ids in the order they were taken from the pipeline.
        taken: RefCell<Vec<u64>>,
        /// Per finished frame: its id and the sequences whose shards then exist.
        finished: RefCell<Vec<(u64, Vec<u32>)>>,
    }

    const WINDOW: usize = 4;

    impl FakeSource {
        fn new(out: &Path, sequences: &[u32], fault: Option<Fault>) -> FakeSource {
            FakeSource { out: out.to_owned(), sequences: sequences.to_vec(), fault, taken: RefCell::default(), finished: RefCell::default() }
        }

        fn write_files(&self, request: &FrameRequest) {
            let wrong = matches!(self.fault, Some(Fault::WrongSize(id)) if id == request.frame_id);
            for camera in &request.cameras {
                let (width, height) = (camera.blender.resolution_x + u32::from(wrong), camera.blender.resolution_y);
                RgbImage::from_pixel(width, height, Rgb([request.frame_id as u8; 3])).save(&camera.outputs.rgb).unwrap();
                GrayImage::from_pixel(width, height, image::Luma([1])).save(&camera.outputs.mask).unwrap();
                let depth = DepthMap { width, height, metres: vec![0.4; (width * height) as usize] };
                std::fs::write(&camera.outputs.depth, dataset_spec::codec::encode_depth(&depth).unwrap()).unwrap();
            }
        }
    }

    impl PixelSource for FakeSource {
        fn slots(&self) -> usize {
            WINDOW
        }

        fn render(&self, frames: &mut dyn Iterator<Item = FrameRequest>, on_event: &mut dyn FnMut(&PoolEvent)) -> Result<PoolSummary, RenderError> {
            let mut summary = PoolSummary::default();
            loop {
                let window: Vec<FrameRequest> = (&mut *frames).take(WINDOW).collect();
                if window.is_empty() {
                    return Ok(summary);
                }
                self.taken.borrow_mut().extend(window.iter().map(|r| r.frame_id));
                for (slot, request) in window.iter().enumerate().rev() {
                    let frame_id = request.frame_id;
                    let log = self.out.join("fake.log");
                    if matches!(self.fault, Some(Fault::Fails(id)) if id == frame_id) {
                        let last = WorkerError::Exited { status: "signal 9".into(), during: "rendering", log: log.clone() };
                        return Err(RenderError::FrameFailed { frame_id, attempts: 3, log, last });
                    }
                    if frame_id == 1 {
                        // A retried frame: its failed try changes nothing in the output.
                        let error = WorkerError::Exited { status: "signal 9".into(), during: "rendering", log };
                        on_event(&PoolEvent::FrameFailed { slot, frame_id, attempt: 1, error });
                    }
                    self.write_files(request);
                    on_event(&PoolEvent::FrameRendered { slot, done: FrameDone { frame_id, render_s: vec![], total_s: 0.0, rss_bytes: None } });
                    summary.frames += 1;
                    let present = self.sequences.iter().copied().filter(|&s| shard_path(&self.out, s).exists()).collect();
                    self.finished.borrow_mut().push((frame_id, present));
                }
            }
        }
    }

    /// What one run left behind.
    struct Run {
        result: Result<Written>,
        source: FakeSource,
        plan: DatasetPlan,
        members: Vec<Member>,
        out: tempfile::TempDir,
    }

    /// Renders `frames` frames in sequences of [`SEQUENCE_FRAMES`] through a [`FakeSource`].
    fn run(frames: u64, fault: Option<Fault>) -> Run {
        let f = fixture();
        let generator = LabelGenerator::new(7, &f.config, &f.rig, [&f.assets[0], &f.assets[1]], &f.library).unwrap();
        let plan = DatasetPlan::new(frames, SEQUENCE_FRAMES).unwrap();
        let sequences: Vec<u32> = (0..plan.sequences()).collect();
        let out = tempfile::tempdir().unwrap();
        let staging = tempfile::tempdir().unwrap();
        let members = Member::full_set(f.rig.cameras().len() as u8, RgbFormat::Png);
        let source = FakeSource::new(out.path(), &sequences, fault);
        let files = SceneFiles { hdris: BTreeMap::from([(HDRI.to_owned(), PathBuf::from("never-read.exr"))]), ..SceneFiles::default() };
        let pixels = PixelStage {
            source: &source,
            rig: &f.rig,
            files: &files,
            image_format: RgbFormat::Png,
            staging: staging.path().to_owned(),
            seed: 7,
            motion_blur: false,
        };
        let result = write_shards(out.path(), &plan, &sequences, &generator, &members, Some(&pixels), &ProgressBar::hidden());
        Run { result, source, plan, members, out }
    }

    /// The files under `shards/`, temporaries included.
    fn shard_files(out: &Path) -> Vec<String> {
        let mut names: Vec<String> = match std::fs::read_dir(out.join("shards")) {
            Ok(entries) => entries.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect(),
            Err(_) => Vec::new(),
        };
        names.sort();
        names
    }

    /// Sequence `sequence`'s shard is complete: every frame in order, each with the dataset's
    /// members and the pixels of its own frame.
    fn assert_complete(run: &Run, sequence: u32) {
        let mut reader = ShardReader::open(&shard_path(run.out.path(), sequence)).unwrap();
        let mut frames = 0;
        for (k, sample) in reader.by_ref().enumerate() {
            let sample = sample.unwrap();
            assert_eq!((sample.key().sequence(), sample.key().frame()), (sequence, k as u32), "samples in frame order");
            assert_eq!(sample.members().map(|(m, _)| m).collect::<Vec<_>>(), run.members, "key {}", sample.key());
            let id = run.plan.first_frame(sequence) + k as u64;
            assert_eq!(sample.rgb(0).unwrap().get_pixel(0, 0).0, [id as u8; 3], "key {} holds the pixels of frame {id}", sample.key());
            frames += 1;
        }
        reader.finish().unwrap();
        assert_eq!(frames, run.plan.frames_in(sequence).unwrap(), "shard {sequence} is complete");
    }

    #[test]
    fn frames_finished_out_of_order_go_into_shards_in_order_each_finished_with_its_last_frame() {
        // Sequences of 3, 3 and 2 frames; windows of 4 finished backwards: 3 2 1 0 7 6 5 4.
        let run = run(8, None);
        let written = run.result.as_ref().unwrap();
        assert_eq!(written.pool.as_ref().unwrap().frames, 8);
        let finished = run.source.finished.borrow();
        assert_eq!(finished.iter().map(|(id, _)| *id).collect::<Vec<_>>(), [3, 2, 1, 0, 7, 6, 5, 4], "the source finished frames out of order");
        let mut done = Vec::new();
        for (id, present) in finished.iter() {
            done.push(*id);
            // Frames before the first one missing are written; a shard exists once all of its are.
            let written = (0..).find(|k| !done.contains(k)).unwrap();
            let expected: Vec<u32> =
                (0..run.plan.sequences()).filter(|&s| run.plan.first_frame(s) + u64::from(run.plan.frames_in(s).unwrap()) <= written).collect();
            assert_eq!(present, &expected, "shards under their final name after frame {id}");
        }
        assert_eq!(shard_files(run.out.path()), ["seq-000000.tar", "seq-000001.tar", "seq-000002.tar"]);
        for sequence in 0..3 {
            assert_complete(&run, sequence);
        }
        // What the writers saw is what reading the shards finds (an index takes it unread).
        let read: Vec<_> = (0..3).map(|s| ShardReader::open(&shard_path(run.out.path(), s)).unwrap().finish().unwrap()).collect();
        assert_eq!(written.shards, read);
    }

    #[test]
    fn a_frame_that_fails_for_good_stops_the_run_and_leaves_no_incomplete_shard() {
        // Frames 7, 6, 5 are done when 4 fails: sequence 1 has frame 3 written, 4 missing.
        let run = run(11, Some(Fault::Fails(4)));
        let error = run.result.as_ref().unwrap_err();
        assert!(matches!(error.downcast_ref::<RenderError>(), Some(RenderError::FrameFailed { frame_id: 4, .. })), "{error:#}");
        assert_eq!(shard_files(run.out.path()), ["seq-000000.tar"], "no shard of sequence 1 or later, not even a temporary");
        assert_complete(&run, 0);
    }

    #[test]
    fn a_frame_whose_files_are_unusable_stops_the_run_with_its_error_and_leaves_no_incomplete_shard() {
        let run = run(11, Some(Fault::WrongSize(4)));
        let error = format!("{:#}", run.result.as_ref().unwrap_err());
        assert!(error.contains("the worker's image is") && error.contains("expected"), "{error}");
        assert_eq!(*run.source.taken.borrow(), (0..8).collect::<Vec<_>>(), "no frame is sent after the error");
        assert_eq!(shard_files(run.out.path()), ["seq-000000.tar"], "no shard of sequence 1 or later, not even a temporary");
        assert_complete(&run, 0);
    }

    #[test]
    fn frame_seeds_differ_per_master_seed_frame_camera_and_use() {
        let seed = |s, tag, q, f, c| frame_seed(s, tag, q, f, c);
        let base = seed(1, Tag::Render, 3, 5, 0);
        assert_eq!(base, seed(1, Tag::Render, 3, 5, 0));
        for other in [
            seed(2, Tag::Render, 3, 5, 0),
            seed(1, Tag::Render, 4, 5, 0),
            seed(1, Tag::Render, 3, 6, 0),
            seed(1, Tag::Render, 3, 5, 1),
            seed(1, Tag::SensorNoise, 3, 5, 0),
        ] {
            assert_ne!(base, other);
        }
        assert!((0..64).all(|s| i32::try_from(seed(s, Tag::Render, 0, 0, 0)).is_ok()), "Cycles' seed is a non-negative int");
    }

    #[test]
    fn velocities_are_the_meshes_motion_relative_to_the_head_within_their_sequence() {
        let f = fixture();
        let generator = LabelGenerator::new(7, &f.config, &f.rig, [&f.assets[0], &f.assets[1]], &f.library).unwrap();
        let first = generator.sequence_frames(0).next().unwrap().unwrap();
        let carried = |frame: &LabelledFrame, motion: &Isometry3<f64>, shift: Vector3<f64>| {
            let mut moved = frame.clone();
            let apply = |p: &mut [f32; 3]| *p = (motion * Point3::from(Vector3::from(*p).cast::<f64>()) + shift).coords.cast::<f32>().into();
            moved.vertices.iter_mut().chain(moved.arms.iter_mut()).chain(moved.torso.iter_mut()).flatten().for_each(apply);
            moved.head = motion * frame.head;
            moved
        };
        // Frame b is frame a carried with its head by a rigid motion (no motion relative to
        // the head); frame c moves b's meshes by d in the world, the head staying; frame x is
        // a sequence of its own.
        let motion = Isometry3::new(Vector3::new(0.05, -0.02, 0.01), Vector3::new(0.1, 0.3, -0.2));
        let d = Vector3::new(0.004, -0.001, 0.002);
        let b = carried(&first, &motion, Vector3::zeros());
        let c = carried(&b, &Isometry3::identity(), d);
        let mut x = first.clone();
        x.labels.sequence = 1;
        let frames = [first.clone(), b, c, x].map(Ok::<_, LabelError>);
        let out: Vec<_> = with_velocities(frames.into_iter(), true).map(Result::unwrap).collect();
        let meshes = scene_positions(&first).count();
        assert_eq!(meshes, 5, "two hands, two arms and the torso");
        let expect = |frame: usize, velocity: Vector3<f64>| {
            let velocities = &out[frame].1;
            assert_eq!(velocities.len(), meshes);
            for v in velocities.iter().flatten() {
                assert!((Vector3::from(*v).cast::<f64>() - velocity).norm() < 1e-6, "frame {frame}: velocity {v:?}, expected {velocity}");
            }
        };
        expect(0, Vector3::zeros()); // one-sided to b: no motion relative to the head
        expect(1, d / 2.0); // central: (c − a) / 2
        expect(2, d); // one-sided from b
        expect(3, Vector3::zeros()); // a sequence of one frame
        assert!(with_velocities([Ok::<_, LabelError>(first)].into_iter(), false).all(|r| r.unwrap().1.is_empty()), "velocities without motion blur");
    }
}
