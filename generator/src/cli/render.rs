//! `synthgen render`: generate the dataset. With `--labels-only` it writes the
//! label stream (verts.npy, joints.npy, json per frame; one shard per sequence)
//! without Blender.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use dataset_spec::{Member, Sample, SampleKey, ShardWriter, Templates};
use indicatif::{ProgressBar, ProgressStyle};

use synthgen::assets::{HandAsset, HandSide};
use synthgen::dataset::{open_output, plan_work, DatasetArgs, DatasetDescription};
use synthgen::labels::{FrameLabels, LabelConfig, LabelGenerator};
use synthgen::motion::keyframes::KeyPoseLibrary;
use synthgen::poses::default_key_poses;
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
    /// Master seed: every frame is a function of (seed, sequence, frame).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames between two key-pose draws of a hand.
    #[arg(long, default_value_t = 10)]
    segment_frames: u32,
    /// Environment map ids the scene sampler draws from (repeat the flag).
    #[arg(long = "hdri")]
    hdris: Vec<String>,
    /// Write only the labels (verts.npy, joints.npy, json), no images; needs no Blender.
    #[arg(long)]
    labels_only: bool,
}

pub fn run(args: RenderArgs) -> Result<()> {
    if !args.labels_only {
        bail!("rendering images is not wired into `synthgen render` yet; pass --labels-only to write the label stream");
    }
    let plan = args.dataset.plan()?;
    let assignment = args.dataset.assignment()?;
    let rig = rig::resolve(&args.rig)?;
    let mut config = LabelConfig::default();
    config.motion.sequence_length = plan.frames_per_sequence();
    config.motion.segment_frames = args.segment_frames;
    config.scene.hdris = args.hdris.clone();

    let assets = [HandAsset::default_hand(HandSide::Left)?, HandAsset::default_hand(HandSide::Right)?];
    let library = KeyPoseLibrary::new(&default_key_poses())?;
    let generator = LabelGenerator::new(args.seed, &config, &rig, [&assets[0], &assets[1]], &library)?;

    let members = vec![Member::Joints, Member::Labels, Member::Verts];
    let description = DatasetDescription {
        generator: DatasetDescription::this_generator(),
        seed: args.seed,
        config: serde_json::to_value(&config)?,
        rig: serde_json::to_value(&rig)?,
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
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames {per_sec} eta {eta}")
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    bar.set_message(format!("{assignment}, {} shards done", work.done.len()));
    for &sequence in &work.todo {
        let frames = plan.frames_in(sequence).expect("planned");
        let mut writer = ShardWriter::create(&args.out, sequence, &members)?;
        for labels in generator.sequence_frames(sequence).take(frames as usize) {
            writer.write_sample(&sample(&labels?)?)?;
            bar.inc(1);
        }
        writer.finish()?;
    }
    bar.finish();
    Ok(())
}

/// The dataset sample of a frame's labels.
pub fn sample(labels: &FrameLabels) -> Result<Sample> {
    let mut sample = Sample::new(SampleKey::new(labels.sequence, labels.frame)?);
    sample.set_verts(&labels.vertices)?;
    sample.set_joints(&labels.keypoints.map(|hand| hand.to_vec()))?;
    sample.set_labels(labels)?;
    Ok(sample)
}
