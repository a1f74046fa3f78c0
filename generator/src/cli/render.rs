//! `synthgen render`: generate the dataset: labels in Rust, pixels from persistent Blender
//! workers, one WebDataset shard per sequence. With `--labels-only` it writes the label
//! stream (verts.npy, joints.npy, json per frame) without Blender.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use dataset_spec::{list_shards, Counts, Member, RgbFormat, Templates, INDEX_FILE};
use indicatif::{ProgressBar, ProgressStyle};

use synthgen::assets::{HandAsset, HandSide};
use synthgen::dataset::{default_threads, open_output, plan_work, DatasetArgs, DatasetDescription};
use synthgen::labels::{LabelConfig, LabelGenerator};
use synthgen::motion::keyframes::KeyPoseLibrary;
use synthgen::pipeline::{write_shards, PixelStage};
use synthgen::poses::default_key_poses;
use synthgen::render::{
    CameraSetup, Device, HdriLibrary, MeshSetup, PoolConfig, Provisioner, RenderPool, RenderSettings, SceneSetup, DEFAULT_REPLY_TIMEOUT,
};
use synthgen::rig::{self, DEFAULT_PRESET};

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
    /// Add every .hdr/.exr in this directory to the environment maps (id DIRNAME/STEM; repeatable).
    #[arg(long = "hdri-dir", value_name = "DIR")]
    hdri_dirs: Vec<PathBuf>,
    /// Leave out the eight HDRIs Blender ships (hdri/manifest.toml); needs --hdri-dir.
    #[arg(long)]
    no_default_hdris: bool,
    /// Show a random .png/.jpg of this directory behind the hands of each sequence instead of
    /// the environment map, which still lights them (id DIRNAME/STEM; repeatable).
    #[arg(long = "plate-dir", value_name = "DIR")]
    plate_dirs: Vec<PathBuf>,
    /// Write only the labels (verts.npy, joints.npy, json), no images; needs no Blender.
    #[arg(long)]
    labels_only: bool,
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
    #[arg(long, value_enum, default_value_t = Device::Cpu)]
    device: Device,
    /// RGB image format.
    #[arg(long, default_value = "png", value_parser = rgb_format_parser())]
    image_format: RgbFormat,
    /// JPEG quality (1-100).
    #[arg(long, default_value_t = 90, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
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
    let render = args.cycles.settings()?;

    let assets = [HandAsset::default_hand(HandSide::Left)?, HandAsset::default_hand(HandSide::Right)?];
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
    let description = DatasetDescription {
        generator: DatasetDescription::this_generator(),
        seed: args.seed,
        config: serde_json::json!({ "labels": config, "render": (!args.labels_only).then_some(&render) }),
        rig: serde_json::to_value(&rig)?,
        renderer: blender.as_ref().map(|(_, _, info)| info.renderer(&render)),
        members: members.clone(),
        plan,
        templates: Templates {
            verts: [assets[0].mesh.positions.clone(), assets[1].mesh.positions.clone()],
            faces: [assets[0].mesh.triangles.clone(), assets[1].mesh.triangles.clone()],
        },
    };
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
    let Some((provisioner, blender, info)) = blender.filter(|_| !work.todo.is_empty()) else {
        write_shards(&args.out, &plan, &work.todo, &generator, &members, None, &bar)?;
        bar.finish();
        return index_if_complete(&args.out, &plan.counts());
    };
    let hdri_paths = hdris.resolve(&info)?;
    let setup = SceneSetup {
        render,
        meshes: assets.iter().map(MeshSetup::from_hand).collect(),
        cameras: rig.cameras().iter().map(CameraSetup::for_camera).collect(),
    };
    let mut pool_config = PoolConfig::for_machine(args.out.join("logs"));
    pool_config.total_threads = args.cycles.threads.unwrap_or(pool_config.total_threads);
    pool_config.workers = args.cycles.workers.unwrap_or(pool_config.total_threads.div_ceil(4));
    pool_config.frames_per_worker = args.cycles.frames_per_worker;
    pool_config.reply_timeout = std::time::Duration::from_secs(args.cycles.reply_timeout);
    let pool = RenderPool::new(blender, provisioner.worker_script()?, setup, pool_config);
    let staging = scratch_dir(&args.out, &format!(".render-task{}of{}-", assignment.index(), assignment.count()))?;
    let pixels = PixelStage {
        pool: &pool,
        rig: &rig,
        hdris: &hdri_paths,
        plates: &plates,
        image_format: args.cycles.image_format,
        staging: staging.path().to_path_buf(),
        seed: args.seed,
    };
    bar.suspend(|| {
        eprintln!("rendering with Blender {} ({} workers × {} threads)", info.version, pool.config().workers, pool.config().threads_per_worker())
    });
    write_shards(&args.out, &plan, &work.todo, &generator, &members, Some(&pixels), &bar)?;
    bar.finish();
    index_if_complete(&args.out, &plan.counts())
}

/// Writes `shardindex.json` when every planned sequence has its shard: the process that
/// finishes a dataset (the only one, or the last task of a sharded run) leaves it ready for
/// `wids`, `verify` and `split`. Any other task says what is left to do.
fn index_if_complete(out: &std::path::Path, counts: &Counts) -> Result<()> {
    let listing = list_shards(out, counts)?;
    let present = listing.shards.len();
    if present < counts.sequences as usize {
        eprintln!("{present} of {} shards are present; once every task has finished, run `synthgen index {}`", counts.sequences, out.display());
        return Ok(());
    }
    let report = super::index::write_index(out, counts, listing, default_threads())?;
    match report.is_complete() {
        true => eprintln!("every shard is present: wrote {}", out.join(INDEX_FILE).display()),
        false => {
            eprintln!("wrote {} without {} invalid shards; resume the render to redo them", out.join(INDEX_FILE).display(), report.invalid.len())
        }
    }
    Ok(())
}

impl CyclesArgs {
    /// The Cycles settings of these flags, checked before anything is written.
    fn settings(&self) -> Result<RenderSettings> {
        let settings = RenderSettings {
            samples: self.samples,
            adaptive_threshold: (self.adaptive_threshold != 0.0).then_some(self.adaptive_threshold),
            denoise: !self.no_denoise,
            device: self.device,
            image_format: self.image_format,
            jpeg_quality: self.jpeg_quality,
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
