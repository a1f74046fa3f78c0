//! `synthgen render`: generate the dataset: labels in Rust, pixels from persistent Blender
//! workers, one WebDataset shard per sequence. With `--labels-only` it writes the label
//! stream (verts.npy, joints.npy, json per frame) without Blender.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use dataset_spec::{list_shards, Counts, Member, RgbFormat, ShardInfo, Templates, INDEX_FILE};
use indicatif::{DecimalBytes, HumanDuration, ProgressBar, ProgressStyle};

use super::assets::JointMapArgs;
use synthgen::assets::{hand_pair, HandAsset};
use synthgen::dataset::{default_threads, open_output, plan_work, DatasetArgs, DatasetDescription, DatasetPlan, TaskAssignment};
use synthgen::labels::{LabelConfig, LabelGenerator};
use synthgen::motion::keyframes::KeyPoseLibrary;
use synthgen::pipeline::{write_shards, PixelStage, SceneFiles, Written};
use synthgen::poses::default_key_poses;
use synthgen::render::{
    Blender, BlenderInfo, CameraSetup, Device, HdriLibrary, MeshSetup, PoolConfig, Provisioner, RenderPool, RenderSettings, SceneSetup,
    DEFAULT_REPLY_TIMEOUT,
};
use synthgen::rig::{self, Rig, DEFAULT_PRESET};
use synthgen::scene::SceneConfig;

/// Generate the dataset into a directory (resumable; safe to run as many tasks).
#[derive(Debug, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Output dataset directory.
    #[arg(long)]
    out: PathBuf,
    /// Camera rig: a preset (see `synthgen rigs list`) or a .toml/.json rig file.
    #[arg(long, default_value = DEFAULT_PRESET)]
    rig: String,
    /// Resize every camera's image by this factor (same fields of view), e.g. 0.25 for quick looks.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Master seed: every frame is a function of (seed, sequence, frame).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames between two key-pose draws of a hand.
    #[arg(long, default_value_t = 10)]
    segment_frames: u32,
    /// The left hand: a skinned .glb/.gltf, or an .obj with its .skin.json beside it
    /// (`synthgen assets inspect --hand FILE` shows what is read off it). Alone, the right hand
    /// is its mirror image; without either flag, the embedded default hands.
    #[arg(long, value_name = "FILE")]
    hand_left: Option<PathBuf>,
    /// The right hand, as --hand-left; alone, the left hand is its mirror image.
    #[arg(long, value_name = "FILE")]
    hand_right: Option<PathBuf>,
    #[command(flatten)]
    joint_map: JointMapArgs,
    /// Add every .hdr/.exr in this directory to the environment maps (id DIRNAME/STEM; repeatable).
    /// Every map and plate is decoded before the first frame: one that does not decode stops
    /// the run, named.
    #[arg(long = "hdri-dir", value_name = "DIR")]
    hdri_dirs: Vec<PathBuf>,
    /// Leave out the eight HDRIs Blender ships (hdri/manifest.toml); needs --hdri-dir.
    #[arg(long)]
    no_default_hdris: bool,
    /// Show a random .png/.jpg of this directory behind the hands of each sequence instead of
    /// the environment map, which still lights them (id DIRNAME/STEM; repeatable).
    #[arg(long = "plate-dir", value_name = "DIR")]
    plate_dirs: Vec<PathBuf>,
    /// Multiply a random .png/.jpg of this directory into each sequence's skin, an albedo map
    /// in the hand templates' UV layout (the glTF's TEXCOORD_0; id DIRNAME/STEM;
    /// repeatable). Decoded before the first frame like the maps and plates.
    #[arg(long = "skin-texture-dir", value_name = "DIR")]
    skin_texture_dirs: Vec<PathBuf>,
    /// Half-range of each sequence's exposure offset, in stops (0: every sequence at the
    /// renderer's exposure).
    #[arg(long, default_value_t = SceneConfig::default().exposure_ev)]
    exposure_ev: f64,
    /// Share of sequences outdoors under a procedural sky (Blender's physical sky: sun height,
    /// altitude, air, dust and ozone drawn per sequence) instead of an environment map.
    #[arg(long, default_value_t = SceneConfig::default().sky_probability)]
    sky_probability: f64,
    /// Images without sensor noise (shot and read noise, drawn per sequence).
    #[arg(long)]
    no_sensor_noise: bool,
    /// Write only the labels (verts.npy, joints.npy, json), no images; needs no Blender.
    #[arg(long)]
    labels_only: bool,
    /// Print what the run will cost and exit, writing nothing under --out: sequences and
    /// shards, and disk and time measured on a warm-up sequence of a few frames made by the
    /// same code, in a scratch directory.
    #[arg(long)]
    plan: bool,
    #[command(flatten)]
    cycles: CyclesArgs,
}

/// How the pixels are made.
#[derive(Debug, Args)]
struct CyclesArgs {
    /// A Blender 4.5 executable, or a Python with the `bpy` 4.5 module; default: find one or
    /// install `bpy` into the user cache.
    #[arg(long, env = "SYNTHGEN_BLENDER", value_name = "PATH")]
    blender: Option<PathBuf>,
    /// Cycles samples per pixel (the most, with adaptive sampling).
    #[arg(long, default_value_t = 64)]
    samples: u32,
    /// Adaptive sampling noise threshold; 0 renders every pixel with all samples.
    #[arg(long, default_value_t = 0.02)]
    adaptive_threshold: f64,
    /// Turn off OpenImageDenoise.
    #[arg(long)]
    no_denoise: bool,
    /// Cycles device; GPU kinds need a GPU the worker can see.
    #[arg(long, value_enum, default_value_t = Device::Cpu, env = "SYNTHGEN_RENDER_DEVICE")]
    device: Device,
    /// RGB image format.
    #[arg(long, default_value = "png", value_parser = rgb_format_parser())]
    image_format: RgbFormat,
    /// JPEG quality (1-100).
    #[arg(long, default_value_t = 90, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
    /// Greyscale images (the scene's luminance), like a headset's tracking cameras.
    #[arg(long)]
    monochrome: bool,
    /// Blur each RGB image by the hands' and arms' motion relative to the head during an
    /// exposure of SHUTTER frames (above 0, at most 1: 0.5 is 1/60 s at 30 frames/s);
    /// depth, mask and labels stay the frame's instant. The motion comes from each frame's
    /// neighbours, so sequences need two frames or more.
    #[arg(long, value_name = "SHUTTER")]
    motion_blur: Option<f64>,
    /// Worker processes at once; default one per four threads.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    workers: Option<usize>,
    /// CPU threads of all workers together; default all of this machine's.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    threads: Option<usize>,
    /// Replace each worker after this many frames (bounds Blender's memory growth).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u32).range(1..))]
    frames_per_worker: u32,
    /// Seconds without a reply (starting, or rendering one frame of every camera) after
    /// which a worker is taken to hang, killed, and its frame retried.
    #[arg(long, default_value_t = DEFAULT_REPLY_TIMEOUT.as_secs(), value_parser = clap::value_parser!(u64).range(1..))]
    reply_timeout: u64,
}

pub fn run(args: RenderArgs) -> Result<()> {
    let plan = args.dataset.plan()?;
    let assignment = args.dataset.assignment()?;
    let rig = rig::resolve(&args.rig)?.scaled(args.scale).context("--scale")?;
    let hdris = HdriLibrary::new(!args.no_default_hdris, &args.hdri_dirs)?;
    let mut config = LabelConfig::default();
    config.motion.sequence_length = plan.frames_per_sequence();
    config.motion.segment_frames = args.segment_frames;
    config.scene.hdris = hdris.ids();
    let plates = synthgen::render::hdri::plates(&args.plate_dirs)?;
    config.scene.plates = plates.keys().cloned().collect();
    let skin_textures = synthgen::render::hdri::skin_textures(&args.skin_texture_dirs)?;
    config.scene.skin_textures = skin_textures.keys().cloned().collect();
    config.scene.exposure_ev = args.exposure_ev;
    config.scene.sensor_noise = !args.no_sensor_noise;
    config.scene.sky_probability = args.sky_probability;
    let render = args.cycles.settings()?;
    if render.motion_blur.is_some() && !args.labels_only && plan.frames_per_sequence() < 2 {
        anyhow::bail!(
            "--motion-blur takes each frame's motion from its neighbours in the sequence, and these sequences have one frame: \
             render sequences of 2 or more frames (--sequence-length) or leave --motion-blur out"
        );
    }

    let hand_files = [args.hand_left.as_deref(), args.hand_right.as_deref()];
    let assets = hand_pair(hand_files, args.joint_map.read()?.as_ref())?;
    let library = KeyPoseLibrary::new(&default_key_poses())?;
    let generator = LabelGenerator::new(args.seed, &config, &rig, [&assets[0], &assets[1]], &library)?;

    let cameras = u8::try_from(rig.cameras().len()).context("rigs of more than 255 cameras")?;
    let members = match args.labels_only {
        true => vec![Member::Joints, Member::Labels, Member::Verts],
        false => Member::full_set(cameras, render.image_format),
    };
    // The Blender comes first: the dataset records it, and a resumed dataset must match it.
    let blender = match args.labels_only {
        true => None,
        false => {
            let provisioner = Provisioner::new(args.cycles.blender.clone())?;
            let blender = provisioner.provide(&mut |line| eprintln!("{line}"))?;
            let info = blender.probe()?;
            Some((provisioner, blender, info))
        }
    };
    // Every map, plate and texture is found and decoded before anything is written.
    let files = SceneFiles {
        hdris: match &blender {
            Some((_, _, info)) => hdris.resolve(info)?,
            None => Default::default(),
        },
        plates,
        skin_textures,
    };
    let description = DatasetDescription {
        generator: DatasetDescription::this_generator(),
        seed: args.seed,
        config: serde_json::json!({
            "hands": hand_records(hand_files, &assets)?,
            "labels": config,
            "render": (!args.labels_only).then_some(&render),
        }),
        rig: serde_json::to_value(&rig)?,
        renderer: blender.as_ref().map(|(_, _, info)| info.renderer(&render)),
        members: members.clone(),
        plan,
        templates: Templates {
            verts: [assets[0].mesh.positions.clone(), assets[1].mesh.positions.clone()],
            faces: [assets[0].mesh.triangles.clone(), assets[1].mesh.triangles.clone()],
        },
    };
    let job = Job {
        args: &args,
        assignment: &assignment,
        rig: &rig,
        render: &render,
        generator: &generator,
        members: &members,
        assets: &assets,
        files: &files,
        blender: blender.as_ref(),
    };
    if args.plan {
        return print_plan(&job, &description);
    }
    open_output(&args.out, &description).with_context(|| format!("opening {}", args.out.display()))?;
    let work = plan_work(&args.out, &plan, &assignment, args.dataset.resume_check())?;
    for rejected in &work.rejected {
        eprintln!("re-rendering: {rejected}");
    }
    let total: u64 = work.todo.iter().map(|&s| u64::from(plan.frames_in(s).expect("planned"))).sum();
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames {per_sec} eta {eta} {prefix}")
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    bar.set_message(format!("{assignment}, {} shards done", work.done.len()));
    let written = job.write(&args.out, &plan, &work.todo, &bar)?;
    bar.finish();
    index_if_complete(&args.out, &plan.counts(), &written.shards)
}

/// What `dataset.json` says of each hand (SPEC.md, `config.hands`): which file it came from
/// and its MD5, so that a dataset names its hands and a resume with others is refused.
fn hand_records(files: [Option<&Path>; 2], assets: &[HandAsset; 2]) -> Result<Vec<serde_json::Value>> {
    use md5::{Digest, Md5};
    let md5s = files
        .iter()
        .map(|file| {
            file.map(|f| std::fs::read(f).with_context(|| format!("reading {}", f.display())).map(|b| format!("{:x}", Md5::digest(b)))).transpose()
        })
        .collect::<Result<Vec<_>>>()?;
    let mut records = Vec::with_capacity(2);
    for (side, hand) in assets.iter().enumerate() {
        // A hand given by no file of its own is the embedded default or the other file's mirror.
        let (from, mirrored) = match files[side] {
            Some(_) => (side, false),
            None => (1 - side, files[1 - side].is_some()),
        };
        let (file, md5) = (files[from], &md5s[from]);
        records.push(serde_json::json!({
            "side": hand.side.name(),
            // The file's name, not its path: the same hand sits under other paths on other
            // nodes and from other working directories, and its MD5 says which it is.
            "source": file.map_or_else(|| "embedded".to_owned(), |f| f.file_name().map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().into_owned())),
            "mirrored": mirrored,
            "vertices": hand.mesh.positions.len(),
            "md5": md5,
        }));
    }
    Ok(records)
}

/// Everything a render needs besides where it writes and which sequences.
struct Job<'a> {
    args: &'a RenderArgs,
    assignment: &'a TaskAssignment,
    rig: &'a Rig,
    render: &'a RenderSettings,
    generator: &'a LabelGenerator<'a>,
    members: &'a [Member],
    assets: &'a [HandAsset; 2],
    /// The images the labels name (no environment maps with --labels-only).
    files: &'a SceneFiles,
    /// None with --labels-only.
    blender: Option<&'a (Provisioner, Blender, BlenderInfo)>,
}

impl Job<'_> {
    /// Writes the shards of `sequences` of `plan` under `out`: the labels alone, or rendered
    /// by a pool of Blender workers.
    fn write(&self, out: &Path, plan: &DatasetPlan, sequences: &[u32], bar: &ProgressBar) -> Result<Written> {
        let Some((provisioner, blender, info)) = self.blender.filter(|_| !sequences.is_empty()) else {
            return write_shards(out, plan, sequences, self.generator, self.members, None, bar);
        };
        let cycles = &self.args.cycles;
        let setup = SceneSetup {
            render: self.render.clone(),
            meshes: MeshSetup::scene_meshes(self.assets),
            cameras: self.rig.cameras().iter().map(CameraSetup::for_camera).collect(),
        };
        let pool = RenderPool::new(blender.clone(), provisioner.worker_script()?, setup, cycles.pool_config(out));
        let staging = scratch_dir(out, &format!(".render-task{}of{}-", self.assignment.index(), self.assignment.count()))?;
        let pixels = PixelStage {
            source: &pool,
            rig: self.rig,
            files: self.files,
            image_format: cycles.image_format,
            staging: staging.path().to_path_buf(),
            seed: self.args.seed,
            motion_blur: cycles.motion_blur.is_some(),
        };
        bar.suspend(|| {
            eprintln!("rendering with Blender {} ({} workers × {} threads)", info.version, pool.config().workers, pool.config().threads_per_worker())
        });
        write_shards(out, plan, sequences, self.generator, self.members, Some(&pixels), bar)
    }
}

/// Frames of the longer warm-up `--plan` measures: rendered, and labels only (a few
/// milliseconds each, so that their sum stands well above the timing's noise).
const WARM_UP_FRAMES: [u32; 2] = [3, 200];

/// `--plan`: writes the first frame of sequence 0, then its first few frames, into scratch
/// directories with the run's settings. The difference splits the time into a cost per
/// frame and one per sequence (a sequence's motion is planned, and its scene set up, once);
/// bytes come from the longer warm-up.
fn print_plan(job: &Job, description: &DatasetDescription) -> Result<()> {
    let counts = description.plan.counts();
    let long = WARM_UP_FRAMES[usize::from(job.blender.is_none())].min(counts.frames_per_sequence);
    eprintln!("measuring warm-ups of 1 and {long} frames");
    let short_run = warm_up(job, description, 1)?;
    let long_run = if long > 1 { warm_up(job, description, long)? } else { short_run.clone() };
    let per_frame = match long {
        1 => short_run.seconds,
        _ => ((long_run.seconds - short_run.seconds) / f64::from(long - 1)).max(0.0),
    };
    let per_sequence = (short_run.seconds - per_frame).max(0.0);
    let bytes_per_frame = long_run.bytes as f64 / f64::from(long);
    let what = if job.blender.is_some() { "rendering" } else { "labels" };
    let workers = job.args.cycles.pool_config(&job.args.out).workers;
    let total = per_frame * counts.frames as f64 + per_sequence * f64::from(counts.sequences);
    println!("{} frames in {} sequences of {}: {} shards", counts.frames, counts.sequences, counts.frames_per_sequence, counts.sequences);
    println!("members of every frame: {}", job.members.iter().map(|m| m.name()).collect::<Vec<_>>().join(" "));
    let bytes = |n: f64| DecimalBytes(n as u64);
    println!("disk: {} ({} a frame)", bytes(bytes_per_frame * counts.frames as f64), bytes(bytes_per_frame));
    println!("time: {per_frame:.4} s a frame and {per_sequence:.2} s a sequence of {what} on this machine");
    let duration = |seconds: f64| HumanDuration(std::time::Duration::from_secs_f64(seconds));
    match job.blender {
        Some(_) => println!(
            "      {} of one Blender worker's time; {} for one task with this machine's {workers} workers (tasks divide it: --shard-count)",
            duration(total),
            duration(total / workers as f64)
        ),
        None => println!("      {} for one task (tasks divide it: --shard-count)", duration(total)),
    }
    Ok(())
}

/// What one warm-up took: seconds of work (the workers' own time when rendering, so that
/// starting Blender is left out) and the shard's bytes.
#[derive(Clone)]
struct WarmUp {
    seconds: f64,
    bytes: u64,
}

/// Writes the first `frames` frames of sequence 0 into a scratch directory.
fn warm_up(job: &Job, description: &DatasetDescription, frames: u32) -> Result<WarmUp> {
    let plan = DatasetPlan::new(u64::from(frames), description.plan.frames_per_sequence())?;
    let scratch = tempfile::tempdir().context("creating the warm-up directory")?;
    open_output(scratch.path(), &DatasetDescription { plan, ..description.clone() })?;
    let started = Instant::now();
    let summary = job.write(scratch.path(), &plan, &[0], &ProgressBar::hidden())?.pool;
    let seconds = summary.map_or_else(|| started.elapsed().as_secs_f64(), |s| s.busy_s);
    Ok(WarmUp { seconds, bytes: list_shards(scratch.path(), &plan.counts())?.bytes() })
}

/// Writes `shardindex.json` and the dataset card when every planned sequence has its shard: the process that
/// finishes a dataset (the only one, or the last task of a sharded run) leaves it ready for
/// `wids`, `verify` and `split`. Any other task says what is left to do. The shards this
/// process has `written` are not read again.
fn index_if_complete(out: &std::path::Path, counts: &Counts, written: &[ShardInfo]) -> Result<()> {
    let listing = list_shards(out, counts)?;
    let present = listing.shards.len();
    if present < counts.sequences as usize {
        eprintln!("{present} of {} shards are present; once every task has finished, run `synthgen index {}`", counts.sequences, out.display());
        return Ok(());
    }
    let report = super::index::write_index(out, counts, listing, written, default_threads())?;
    match report.is_complete() {
        true => eprintln!("every shard is present: wrote {} and the dataset card", out.join(INDEX_FILE).display()),
        false => {
            eprintln!("wrote {} without {} invalid shards; resume the render to redo them", out.join(INDEX_FILE).display(), report.invalid.len())
        }
    }
    Ok(())
}

impl CyclesArgs {
    /// The worker pool of these flags for a dataset under `out` (worker logs in `out/logs`).
    fn pool_config(&self, out: &Path) -> PoolConfig {
        let mut config = PoolConfig::for_machine(out.join("logs"));
        config.total_threads = self.threads.unwrap_or(config.total_threads);
        config.workers = self.workers.unwrap_or(config.total_threads.div_ceil(4));
        config.frames_per_worker = self.frames_per_worker;
        config.reply_timeout = std::time::Duration::from_secs(self.reply_timeout);
        config
    }

    /// The Cycles settings of these flags, checked before anything is written.
    fn settings(&self) -> Result<RenderSettings> {
        let settings = RenderSettings {
            samples: self.samples,
            adaptive_threshold: (self.adaptive_threshold != 0.0).then_some(self.adaptive_threshold),
            denoise: !self.no_denoise,
            device: self.device,
            image_format: self.image_format,
            jpeg_quality: self.jpeg_quality,
            monochrome: self.monochrome,
            motion_blur: self.motion_blur,
            ..RenderSettings::default()
        };
        // Every checked field the flags set is named like its flag.
        settings.check().map_err(|e| anyhow::anyhow!("--{} {}: expected {}", e.setting.replace('_', "-"), e.value, e.expected))?;
        Ok(settings)
    }
}

/// A fresh scratch directory for the workers' files, named after this task, after removing
/// the ones an earlier run of the same task left when it was killed. (Other tasks' scratch
/// directories in a shared output directory are theirs, in use or not.)
fn scratch_dir(out: &std::path::Path, prefix: &str) -> Result<tempfile::TempDir> {
    for entry in std::fs::read_dir(out).with_context(|| format!("listing {}", out.display()))? {
        let path = entry?.path();
        if path.is_dir() && path.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with(prefix)) {
            std::fs::remove_dir_all(&path).with_context(|| format!("removing the stale scratch directory {}", path.display()))?;
        }
    }
    tempfile::Builder::new().prefix(prefix).tempdir_in(out).context("creating the render scratch directory")
}

/// `--image-format`: the dataset's RGB encodings, by name.
fn rgb_format_parser() -> impl clap::builder::TypedValueParser<Value = RgbFormat> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(RgbFormat::ALL.map(RgbFormat::name))
        .map(|name| name.parse::<RgbFormat>().expect("one of the possible values"))
}
