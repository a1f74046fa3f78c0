//! `synthgen model`: the bundled Spectral Graphormer (`synthgen-model`) on synthgen datasets.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use burn::prelude::Device;
use clap::{Args, Subcommand, ValueEnum};
use dataset_spec::{DatasetManifest, Templates};
use handmesh::TriMesh;
use indicatif::{ProgressBar, ProgressStyle};

use synthgen_model::backbone::ResNetDepth;
use synthgen_model::data::{batch, Example, ShardList};
use synthgen_model::model::{GraphormerConfig, HandNet, ModelConfig};
use synthgen_model::summary::Summary;
use synthgen_model::template::TemplateSet;
use synthgen_model::train::{evaluate, load_model, MetricsLog, RunFiles, TrainConfig, Trainer};

/// Train, evaluate and inspect the bundled model (CPU backend; `--features cuda` for GPUs).
#[derive(Debug, Args)]
pub struct ModelArgs {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Parameter counts of the network, part by part, against the paper's.
    Summary {
        /// A dataset whose templates to build the network on.
        #[arg(long)]
        data: PathBuf,
        #[arg(long, value_enum, default_value_t = Backbone::Resnet50)]
        backbone: Backbone,
    },
    /// Train on a dataset (or one of its splits), saving checkpoints to a run directory.
    Train(TrainArgs),
    /// MPVE, per hand and Procrustes-aligned, of a trained run on a dataset or split.
    Eval {
        #[arg(long)]
        data: PathBuf,
        /// A split of the dataset (`splits/NAME.json`); default all shards.
        #[arg(long)]
        split: Option<String>,
        /// The run directory `train` wrote.
        #[arg(long)]
        run: PathBuf,
        #[arg(long, default_value_t = 8)]
        batch_size: usize,
    },
}

#[derive(Debug, Args)]
struct TrainArgs {
    #[arg(long)]
    data: PathBuf,
    /// A split of the dataset (`splits/NAME.json`), e.g. `train` from `synthgen split`.
    #[arg(long)]
    split: Option<String>,
    /// Run directory: config, weights, optimiser state, metrics.jsonl. An existing run resumes
    /// with its saved config (the model and batch flags here are then not used).
    #[arg(long)]
    out: PathBuf,
    /// Optimisation steps in all (a resumed run continues up to this count).
    #[arg(long, default_value_t = 1000)]
    steps: u64,
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    /// Side of the square network input per view, pixels (kept in the run's config).
    #[arg(long, default_value_t = 224)]
    image_size: u32,
    #[arg(long, value_enum, default_value_t = Backbone::Resnet50)]
    backbone: Backbone,
    #[arg(long, default_value_t = 1e-4)]
    learning_rate: f64,
    /// Save a checkpoint every this many steps (and at the end).
    #[arg(long, default_value_t = 500)]
    checkpoint_every: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backbone {
    Resnet18,
    Resnet34,
    Resnet50,
}

impl Backbone {
    fn depth(self) -> ResNetDepth {
        match self {
            Backbone::Resnet18 => ResNetDepth::ResNet18,
            Backbone::Resnet34 => ResNetDepth::ResNet34,
            Backbone::Resnet50 => ResNetDepth::ResNet50,
        }
    }
}

pub fn run(args: ModelArgs) -> Result<()> {
    let device = Device::default();
    match args.command {
        ModelCommand::Summary { data, backbone } => {
            let config = ModelConfig::SpectralGraphormer(GraphormerConfig { backbone: backbone.depth(), ..GraphormerConfig::default() });
            let templates = templates(&data, &config)?;
            let net = HandNet::new(&config, &templates, None, &device)?;
            print!("{}", Summary::of(&net, &config).render());
            Ok(())
        }
        ModelCommand::Train(args) => train(args, &device),
        ModelCommand::Eval { data, split, run, batch_size } => {
            let config = run_config(&run)?;
            let templates = templates(&data, &config.model)?;
            let model = load_model(&run, &templates, &device)?;
            let size = config.image_size;
            let list = ShardList::open(&data, split.as_deref())?;
            let examples = list.samples().map(|s| Ok(Example::from_sample(&s?, size)?));
            // Streamed: a test split does not fit in memory as tensors.
            let mut failure = None;
            let stream = batches(examples, batch_size, &device).map_while(|b| b.map_err(|e| failure = Some(e)).ok());
            let report = evaluate(&model, stream, &templates);
            if let Some(e) = failure {
                return Err(e);
            }
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(())
        }
    }
}

fn train(args: TrainArgs, device: &Device) -> Result<()> {
    // The backbone halves the image five times; the fusion needs at least a 2×2 map.
    if args.image_size < 64 || args.image_size % 32 != 0 {
        bail!("--image-size {}: expected a multiple of 32, at least 64 (the paper's is 224)", args.image_size);
    }
    let mut trainer = if args.out.join(RunFiles::CONFIG).exists() {
        let config = run_config(&args.out)?;
        Trainer::resume(&args.out, &templates(&args.data, &config.model)?, device)?
    } else {
        let model = ModelConfig::SpectralGraphormer(GraphormerConfig { backbone: args.backbone.depth(), ..GraphormerConfig::default() });
        let config = TrainConfig { model, learning_rate: args.learning_rate, batch_size: args.batch_size, image_size: args.image_size, ..TrainConfig::default() };
        Trainer::new(config.clone(), &templates(&args.data, &config.model)?, None, device)?
    };
    let size = trainer.config.image_size;
    let list = ShardList::open(&args.data, args.split.as_deref())?;
    let mut log = MetricsLog::open(&args.out)?;
    let bar = ProgressBar::new(args.steps);
    bar.set_style(ProgressStyle::with_template("training [{bar:40}] {pos}/{len} steps {per_sec} eta {eta} {msg}").expect("valid template"));
    bar.set_position(trainer.step);
    while trainer.step < args.steps {
        // Epoch after epoch over the shards, in order (sequences are already shuffled by the seed).
        let examples = list.samples().map(|s| Ok(Example::from_sample(&s?, size)?));
        let mut any = false;
        for b in batches(examples, trainer.config.batch_size, device) {
            let metrics = trainer.step(&b?);
            any = true;
            log.append(&metrics)?;
            bar.set_position(trainer.step);
            bar.set_message(format!("loss {:.4}", metrics.loss));
            if trainer.step % args.checkpoint_every == 0 || trainer.step >= args.steps {
                trainer.save(&args.out)?;
            }
            if trainer.step >= args.steps {
                break;
            }
        }
        if !any {
            bail!("{} has no samples to train on", args.data.display());
        }
    }
    trainer.save(&args.out)?;
    bar.finish();
    Ok(())
}

/// The training config a run directory holds.
fn run_config(run: &Path) -> Result<TrainConfig> {
    let path = run.join(RunFiles::CONFIG);
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading the run's {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a training config", path.display()))
}

/// Batches of `size` examples (the last one may be smaller).
fn batches<'a>(examples: impl Iterator<Item = Result<Example>> + 'a, size: usize, device: &'a Device) -> impl Iterator<Item = Result<synthgen_model::loss::Batch>> + 'a {
    let mut examples = examples.peekable();
    std::iter::from_fn(move || {
        examples.peek()?;
        let chunk: Result<Vec<Example>> = examples.by_ref().take(size.max(1)).collect();
        Some(chunk.map(|c| batch(&c, device)))
    })
}

/// The precomputed templates of a dataset's two template meshes, cached in the user cache.
fn templates(data: &Path, config: &ModelConfig) -> Result<TemplateSet> {
    let manifest = DatasetManifest::read(data).with_context(|| format!("reading the dataset {}", data.display()))?;
    let meshes = Templates::read(data, &manifest.templates)?;
    let mesh = |h: usize| TriMesh::new(meshes.verts[h].clone(), meshes.faces[h].clone());
    let (left, right) = (mesh(0), mesh(1));
    let cache = dirs::cache_dir().unwrap_or_else(std::env::temp_dir).join("synthgen").join("templates");
    Ok(TemplateSet::load_or_compute([&left, &right], config.template(), &cache)?)
}
