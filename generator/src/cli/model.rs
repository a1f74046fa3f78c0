//! `synthgen model`: the bundled Spectral Graphormer (`synthgen-model`) on synthgen datasets.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use burn::prelude::{Device, Tensor, TensorData};
use clap::{Args, Subcommand, ValueEnum};
use dataset_spec::{DatasetManifest, Templates};
use handmesh::{RefineConfig, TriMesh};
use indicatif::{ProgressBar, ProgressStyle};

use synthgen_model::backbone::ResNetDepth;
use synthgen_model::baselines::{GlobalPooling, MetroConfig, ParametricConfig, PcaModel};
use synthgen_model::curve::plot_loss_curve;
use synthgen_model::data::{batch, network_view, Loader, LoaderConfig, ShardList};
use synthgen_model::device::ComputeDevice;
use synthgen_model::label_models::{LabelModels, MeanMesh};
use synthgen_model::model::{GraphormerConfig, HandNet, ModelConfig};
use synthgen_model::norm::NormKind;
use synthgen_model::pretrained::{load_torchvision, TorchvisionWeights, TORCHVISION_BASE_URL};
use synthgen_model::summary::Summary;
use synthgen_model::template::{SpectralFilter, TemplateConfig, TemplateSet};
use synthgen_model::train::{
    evaluate, read_metrics, refine_prediction, Freeze, MetricsLog, RunFiles, TrainConfig, TrainedRun, Trainer, REFINE_MAX_SIZE_RATIO,
};

use synthgen::assets::obj_io::write_meshes;
use synthgen::assets::{HandAsset, HandSide};
use synthgen::download::{verify, Checksum, Download, Downloader, Fetched};

/// Train, evaluate and run the bundled model (`--device cpu|cuda|wgpu`).
#[derive(Debug, Args)]
pub struct ModelArgs {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Parameter counts of a network, part by part, against the paper's.
    Summary {
        /// A dataset whose templates to build the network on (default: the embedded hands).
        #[arg(long)]
        data: Option<PathBuf>,
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// Print the training configuration (TOML) that `train` would use with these flags: a
    /// file to edit and pass back with `--config` (transformer depth and dropout, filters,
    /// clusters, loss weights, ...).
    Config(ConfigArgs),
    /// Train on a dataset (or one of its splits), saving checkpoints to a run directory.
    Train(TrainArgs),
    /// MPVE (both hands, each hand), PA-MPVPE and MPJPE of a trained run on a dataset or
    /// split, as JSON; with `--refine`, also after refinement, with penetration and
    /// intersection volume before and after.
    Eval(EvalArgs),
    /// Meshes of the predicted hands from one image per camera, as an OBJ with objects `left` and
    /// `right` (the parametric baseline predicts `right` alone).
    Infer(InferArgs),
    /// Download torchvision's ImageNet weights of a backbone into the user cache (verified
    /// against the SHA-256 prefix in their file name), for `train --pretrained imagenet`.
    FetchWeights(FetchWeightsArgs),
}

#[derive(Debug, Args)]
struct FetchWeightsArgs {
    #[arg(value_enum)]
    backbone: Backbone,
    /// Directory to keep them in (default: the user cache, where `--pretrained imagenet`
    /// looks).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where the files are published (a mirror's URL, or a test server's).
    #[arg(long, default_value = TORCHVISION_BASE_URL)]
    base_url: String,
}

/// Which network.
#[derive(Debug, Args)]
struct NetworkArgs {
    #[arg(long = "model", value_enum, default_value_t = Architecture::Ours)]
    architecture: Architecture,
    #[arg(long, value_enum, default_value_t = Backbone::Resnet50)]
    backbone: Backbone,
    /// Components of the parametric baseline's PCA shape space (the paper's 200).
    #[arg(long, default_value_t = 200)]
    pca_components: usize,
}

/// The networks of the paper's comparison (Table "main_syn").
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Architecture {
    /// The Spectral Graphormer.
    Ours,
    /// Ours without the graph decoder's spectral filtering: FC upsampling along the vertex
    /// hierarchy only (our reading of the paper's "w/o graph decoder").
    OursNoFilter,
    /// METRO extended to multi-view by max-pooling the views' global features.
    MetroMax,
    /// The same with average pooling.
    MetroAvg,
    /// ResNet, MLP head and a PCA shape space fitted on 25 % of the training meshes.
    Parametric,
}

impl NetworkArgs {
    fn config(&self) -> ModelConfig {
        let backbone = self.backbone.depth();
        match self.architecture {
            Architecture::Ours => ModelConfig::SpectralGraphormer(GraphormerConfig { backbone, ..GraphormerConfig::default() }),
            Architecture::OursNoFilter => {
                let template = TemplateConfig { filter: SpectralFilter::None, ..TemplateConfig::default() };
                ModelConfig::SpectralGraphormer(GraphormerConfig { backbone, template, ..GraphormerConfig::default() })
            }
            Architecture::MetroMax | Architecture::MetroAvg => {
                let pooling = if self.architecture == Architecture::MetroMax { GlobalPooling::Max } else { GlobalPooling::Avg };
                ModelConfig::Metro(MetroConfig { backbone, pooling, ..MetroConfig::default() })
            }
            Architecture::Parametric => {
                ModelConfig::Parametric(ParametricConfig { backbone, components: self.pca_components, ..ParametricConfig::default() })
            }
        }
    }
}

/// The training configuration: a TOML file, or flags for its most used fields.
#[derive(Debug, Args)]
struct ConfigArgs {
    /// A training configuration in TOML, as `synthgen model config` prints: the network with
    /// all its settings, loss weights, learning rate, batch and image size. Replaces the
    /// network and batch flags.
    #[arg(long, conflicts_with_all = ["preset", "architecture", "backbone", "pca_components", "batch_size", "image_size", "learning_rate", "freeze"])]
    config: Option<PathBuf>,
    /// A named configuration: `cpu-small` (trains on two CPU cores in minutes to hours) or
    /// `paper` (the paper's ResNet-50 at 224 px, for a GPU). Replaces the network and batch flags.
    #[arg(long, value_enum, conflicts_with_all = ["architecture", "backbone", "pca_components", "batch_size", "image_size", "learning_rate", "freeze"])]
    preset: Option<Preset>,
    #[command(flatten)]
    network: NetworkArgs,
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    /// Side of the square network input per view, pixels.
    #[arg(long, default_value_t = 224)]
    image_size: u32,
    #[arg(long, default_value_t = 1e-4)]
    learning_rate: f64,
    /// Parts whose weights stay as they are: `backbone` (keep pretrained image features),
    /// `all-but-backbone` (only the backbone trains: the paper's synthetic-to-real fine-tuning
    /// of a trained run's network on real images).
    #[arg(long, value_enum, default_value_t = FreezeArg::Nothing)]
    freeze: FreezeArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Preset {
    CpuSmall,
    Paper,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FreezeArg {
    Nothing,
    Backbone,
    AllButBackbone,
}

impl ConfigArgs {
    fn resolve(&self) -> Result<TrainConfig> {
        let (config, source) = match (&self.config, self.preset) {
            (_, Some(preset)) => {
                let config = match preset {
                    Preset::CpuSmall => TrainConfig::cpu_small(),
                    Preset::Paper => TrainConfig::paper(),
                };
                (config, "the preset".to_owned())
            }
            (Some(path), None) => {
                let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
                let config: TrainConfig = toml::from_str(&text).with_context(|| format!("{}: not a training configuration", path.display()))?;
                (config, path.display().to_string())
            }
            (None, None) => {
                let config = TrainConfig {
                    model: self.network.config(),
                    learning_rate: self.learning_rate,
                    batch_size: self.batch_size,
                    image_size: self.image_size,
                    freeze: match self.freeze {
                        FreezeArg::Nothing => Freeze::Nothing,
                        FreezeArg::Backbone => Freeze::Backbone,
                        FreezeArg::AllButBackbone => Freeze::AllButBackbone,
                    },
                    ..TrainConfig::default()
                };
                (config, "the flags --image-size, --batch-size, --learning-rate, --freeze".to_owned())
            }
        };
        config.check().with_context(|| format!("checking {source}"))?;
        Ok(config)
    }
}

#[derive(Debug, Args)]
struct TrainArgs {
    #[arg(long)]
    data: PathBuf,
    /// A split of the dataset (`splits/NAME.json`), e.g. `train` from `synthgen split`.
    #[arg(long)]
    split: Option<String>,
    /// Run directory: config, weights, optimiser state, templates, joint regressor,
    /// metrics.jsonl, loss.png. An existing run resumes with its saved config (the network
    /// and batch flags here are then not used; a `--config` must equal the saved one).
    #[arg(long)]
    out: PathBuf,
    /// Optimisation steps in all (a resumed run continues up to this count).
    #[arg(long, default_value_t = 1000)]
    steps: u64,
    #[command(flatten)]
    config: ConfigArgs,
    /// Save a checkpoint (and redraw loss.png) every this many steps, and at the end.
    #[arg(long, default_value_t = 500)]
    checkpoint_every: u64,
    #[command(flatten)]
    loader: LoaderArgs,
    /// Samples shuffled across sequences (each epoch also visits the shards in a new order);
    /// 0 reads the shards in index order.
    #[arg(long, default_value_t = 256)]
    shuffle_buffer: usize,
    /// Seed of the initial weights and of the data order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// ImageNet weights for the backbone, loaded before the first step of a new run:
    /// `imagenet` (torchvision's, from `synthgen model fetch-weights BACKBONE`), or a file
    /// (`resnet50-*.pth` or a `.safetensors` conversion of the same state dict).
    #[arg(long)]
    pretrained: Option<PathBuf>,
    /// Labelled training samples the joint regressor (MPJPE) is fitted on.
    #[arg(long, default_value_t = 256)]
    joint_samples: usize,
    #[command(flatten)]
    device: DeviceArgs,
}

/// Where the network computes.
#[derive(Debug, Args)]
struct DeviceArgs {
    /// `cuda` and `wgpu` need a binary built with that cargo feature
    /// (`cargo build --release -p synthgen --features cuda`).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DeviceArg {
    /// burn's CPU backend (flex).
    Cpu,
    /// The first NVIDIA GPU.
    Cuda,
    /// The default GPU adapter through wgpu (Vulkan, Metal, DX12).
    Wgpu,
}

impl DeviceArgs {
    fn device(&self) -> Result<Device> {
        let kind = match self.device {
            DeviceArg::Cpu => ComputeDevice::Cpu,
            DeviceArg::Cuda => ComputeDevice::Cuda,
            DeviceArg::Wgpu => ComputeDevice::Wgpu,
        };
        Ok(kind.device()?)
    }
}

#[derive(Debug, Args)]
struct LoaderArgs {
    /// Threads decoding and resizing images (default: the available cores).
    #[arg(long)]
    loader_threads: Option<usize>,
}

impl LoaderArgs {
    fn threads(&self) -> usize {
        self.loader_threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }
}

#[derive(Debug, Args)]
struct EvalArgs {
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
    /// Evaluate at most this many samples (in index order).
    #[arg(long)]
    limit: Option<usize>,
    #[command(flatten)]
    loader: LoaderArgs,
    #[command(flatten)]
    refine: RefineFlags,
    /// Also write the JSON report to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    device: DeviceArgs,
}

#[derive(Debug, Args)]
struct RefineFlags {
    /// Refine the predictions (collision loss + ARAP, as `synthgen refine`).
    #[arg(long)]
    refine: bool,
    /// Most detect-and-deform iterations of the refinement.
    #[arg(long, default_value_t = RefineConfig::default().max_iterations)]
    refine_iterations: usize,
    /// Voxel sizes (cm) of the intersection volumes, comma-separated: the paper's 0.5 and a
    /// finer 0.1 (slow on meshes far larger than a hand, as an untrained network's).
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 0.1])]
    voxel_cm: Vec<f64>,
}

impl RefineFlags {
    fn config(&self) -> Result<Option<RefineConfig>> {
        if let Some(bad) = self.voxel_cm.iter().find(|&&v| !(v > 0.0 && v.is_finite())) {
            bail!("--voxel-cm {bad}: expected positive voxel sizes in centimetres");
        }
        let voxel_sizes = self.voxel_cm.iter().map(|cm| cm / 100.0).collect();
        Ok(self.refine.then(|| RefineConfig { max_iterations: self.refine_iterations, voxel_sizes, ..RefineConfig::default() }))
    }
}

#[derive(Debug, Args)]
struct InferArgs {
    /// The run directory `train` wrote.
    #[arg(long)]
    run: PathBuf,
    /// One RGB image per camera of the rig, in the rig's camera order.
    #[arg(long, num_args = 1.., required = true)]
    images: Vec<PathBuf>,
    /// The OBJ to write (metres, the rig frame: the headset's, x right, y down, z forward).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    refine: RefineFlags,
    #[command(flatten)]
    device: DeviceArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backbone {
    Resnet18,
    Resnet34,
    Resnet50,
}

impl Backbone {
    fn of(depth: ResNetDepth) -> Self {
        match depth {
            ResNetDepth::ResNet18 => Backbone::Resnet18,
            ResNetDepth::ResNet34 => Backbone::Resnet34,
            ResNetDepth::ResNet50 => Backbone::Resnet50,
        }
    }

    /// The name on the command line.
    fn name(self) -> String {
        self.to_possible_value().map(|v| v.get_name().to_owned()).unwrap_or_default()
    }

    fn depth(self) -> ResNetDepth {
        match self {
            Backbone::Resnet18 => ResNetDepth::ResNet18,
            Backbone::Resnet34 => ResNetDepth::ResNet34,
            Backbone::Resnet50 => ResNetDepth::ResNet50,
        }
    }
}

pub fn run(args: ModelArgs) -> Result<()> {
    match args.command {
        ModelCommand::Summary { data, config } => {
            let config = config.resolve()?.model;
            let templates = templates_of(&meshes_or_embedded(data.as_deref())?, config.template())?;
            let mean_mesh = MeanMesh::of_templates(&templates);
            let pca = match &config {
                ModelConfig::Parametric(c) => Some(PcaModel::zeros(templates.hands[1].positions.iter().flatten().copied().collect(), c.components)),
                _ => None,
            };
            let net = HandNet::new(&config, &templates, &LabelModels { mean_mesh, joints: None, pca }, &Device::default())?;
            print!("{}", Summary::of(&net, &config).render());
            Ok(())
        }
        ModelCommand::Config(config) => {
            print!("{}", toml::to_string(&config.resolve()?).context("writing the configuration as TOML")?);
            Ok(())
        }
        ModelCommand::Train(args) => train(&args.device.device()?, args),
        ModelCommand::Eval(args) => eval(&args.device.device()?, args),
        ModelCommand::Infer(args) => infer(&args.device.device()?, args),
        ModelCommand::FetchWeights(args) => fetch_weights(args),
    }
}

fn train(device: &Device, args: TrainArgs) -> Result<()> {
    let config = args.config.resolve()?;
    if let (Some(_), ModelConfig::SpectralGraphormer(GraphormerConfig { norm: NormKind::Group, .. })) = (&args.pretrained, &config.model) {
        bail!("--pretrained: ImageNet weights are trained with batch norm; `model.norm = \"group\"` trains from scratch (use `norm = \"batch\"` with pretrained weights)");
    }
    // Before any data is read: a missing or damaged weights file is the first thing to fix.
    let pretrained = args.pretrained.as_deref().map(|p| pretrained_file(p, config.model.backbone())).transpose()?;
    let list = ShardList::open(&args.data, args.split.as_deref())?;
    let mut trainer = if Trainer::has_checkpoint(&args.out) {
        let trainer = Trainer::resume(&args.out, device).with_context(|| format!("resuming the run {}", args.out.display()))?;
        if let Some(path) = &args.config.config {
            if trainer.config != config {
                bail!("{}: differs from the configuration the run {} was started with (its config.json)", path.display(), args.out.display());
            }
        }
        check_dataset_templates(&args.data, &trainer.templates, &args.out)?;
        trainer
    } else {
        let templates = templates(&args.data, config.model.template())?;
        let labels = LabelModels::fit(&list, &config.model, args.joint_samples)
            .context("fitting the mean mesh, the joint regressor and (parametric) the PCA on the training labels (try a smaller --pca-components)")?;
        let mut trainer = Trainer::new(config, templates, labels, args.seed, device)?;
        if let Some(path) = &pretrained {
            let applied = load_torchvision(trainer.model.backbone_mut(), path)?;
            eprintln!("loaded {applied} backbone tensors from {}", path.display());
        }
        trainer
    };
    let loader = Loader::new(
        list,
        LoaderConfig {
            batch_size: trainer.config.batch_size,
            image_size: trainer.config.image_size,
            shuffle_buffer: args.shuffle_buffer,
            seed: args.seed,
            threads: args.loader.threads(),
        },
    )?;
    let mut log = MetricsLog::open(&args.out)?;
    let bar = ProgressBar::new(args.steps);
    bar.set_style(ProgressStyle::with_template("training [{bar:40}] {pos}/{len} steps {per_sec} eta {eta} {msg}").expect("valid template"));
    bar.set_position(trainer.step);
    let checkpoint = |trainer: &mut Trainer| -> Result<()> {
        trainer.save(&args.out)?;
        plot_loss_curve(&read_metrics(&args.out)?, &args.out.join(RunFiles::LOSS_CURVE))?;
        Ok(())
    };
    while trainer.step < args.steps {
        // An epoch's order is a function of the seed and the step it starts at, so a resumed
        // run is as reproducible as an uninterrupted one from the same checkpoint.
        let mut any = false;
        for examples in loader.epoch(trainer.step) {
            let metrics = trainer.step(&batch(&examples?, device));
            any = true;
            log.append(&metrics)?;
            bar.set_position(trainer.step);
            bar.set_message(format!("loss {:.4}", metrics.loss));
            if trainer.step % args.checkpoint_every == 0 {
                checkpoint(&mut trainer)?;
            }
            if trainer.step >= args.steps {
                break;
            }
        }
        if !any {
            bail!("{} has no samples to train on", args.data.display());
        }
    }
    if !trainer.is_saved_in(&args.out) {
        checkpoint(&mut trainer)?;
    }
    bar.finish();
    Ok(())
}

fn eval(device: &Device, args: EvalArgs) -> Result<()> {
    let refine_config = args.refine.config()?;
    let run = TrainedRun::load(&args.run, device).with_context(|| format!("loading the run {}", args.run.display()))?;
    check_dataset_templates(&args.data, &run.templates, &args.run)?;
    let list = ShardList::open(&args.data, args.split.as_deref())?;
    let total = args.limit.unwrap_or(usize::MAX).min(list.samples as usize);
    let loader = Loader::new(
        list,
        LoaderConfig { batch_size: args.batch_size, image_size: run.config.image_size, shuffle_buffer: 0, seed: 0, threads: args.loader.threads() },
    )?;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(ProgressStyle::with_template("evaluating [{bar:40}] {pos}/{len} samples {per_sec} eta {eta}").expect("valid template"));
    // Streamed: a test split does not fit in memory as tensors.
    let mut failure = None;
    let mut left = total;
    let chunks = loader.epoch(0).map_while(|chunk| chunk.map_err(|e| failure = Some(e)).ok()).map_while(|mut chunk| {
        chunk.truncate(left);
        left -= chunk.len();
        (!chunk.is_empty()).then_some(chunk)
    });
    let report = evaluate(&run, chunks, refine_config.as_ref(), device, |done| bar.set_position(done as u64))?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    bar.finish_and_clear();
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(out) = &args.out {
        dataset_spec::write_atomic(out, format!("{json}\n").as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    }
    println!("{json}");
    Ok(())
}

fn infer(device: &Device, args: InferArgs) -> Result<()> {
    let refine_config = args.refine.config()?;
    let run = TrainedRun::load(&args.run, device).with_context(|| format!("loading the run {}", args.run.display()))?;
    let size = run.config.image_size;
    let mut pixels = Vec::new();
    for path in &args.images {
        let image = image::open(path).with_context(|| format!("reading the image {}", path.display()))?;
        pixels.extend(network_view(&image.to_rgb8(), size));
    }
    let shape = [1, args.images.len(), 3, size as usize, size as usize];
    let images = Tensor::from_data(TensorData::new(pixels, shape), device);
    let mut hands = run.predict(images).pop().expect("one sample");
    if let Some(config) = &refine_config {
        match refine_prediction(&run.templates, hands.clone(), config).context("refining the predicted meshes")? {
            Some((refined, report)) => {
                eprint!("before refinement:\n{}after:\n{}", report.before, report.after);
                hands = refined;
            }
            None => {
                eprintln!("warning: not refined: a predicted hand is over {REFINE_MAX_SIZE_RATIO} times its template's size (is the run trained?)")
            }
        }
    }
    let meshes = run.templates.meshes(hands);
    // The parametric baseline predicts the right hand alone: its left hand is a constant.
    let predicted: Vec<(&str, &TriMesh)> = run.config.model.hands().indices().map(|h| (["left", "right"][h], &meshes[h])).collect();
    write_meshes(&args.out, &predicted, "predicted by synthgen model infer")?;
    let described: Vec<String> = predicted.iter().map(|(name, mesh)| format!("{name}: {} vertices", mesh.positions.len())).collect();
    println!("wrote {} ({})", args.out.display(), described.join(", "));
    Ok(())
}

/// The user cache of synthgen (templates, weights).
fn cache_dir() -> PathBuf {
    dirs::cache_dir().unwrap_or_else(std::env::temp_dir).join("synthgen")
}

/// `--pretrained`: a file as given, or for `imagenet` torchvision's weights of `backbone`
/// from the cache, verified again (a damaged file is never loaded).
fn pretrained_file(given: &Path, backbone: ResNetDepth) -> Result<PathBuf> {
    if given != Path::new("imagenet") {
        return Ok(given.to_path_buf());
    }
    let weights = TorchvisionWeights::of(backbone);
    let path = weights.cached_path(&cache_dir());
    let name = Backbone::of(backbone).name();
    if !path.exists() {
        bail!("--pretrained imagenet: {} is not downloaded yet; run `synthgen model fetch-weights {name}` first", path.display());
    }
    if let Err(actual) = verify(&path, &Checksum::Sha256Prefix(weights.sha256_prefix().into()))? {
        bail!(
            "--pretrained imagenet: {} is damaged (SHA-256 {actual}, expected one starting {}); run `synthgen model fetch-weights {name}` again",
            path.display(),
            weights.sha256_prefix()
        );
    }
    Ok(path)
}

fn fetch_weights(args: FetchWeightsArgs) -> Result<()> {
    let weights = TorchvisionWeights::of(args.backbone.depth());
    let dest = match &args.out {
        Some(dir) => dir.join(weights.file_name),
        None => weights.cached_path(&cache_dir()),
    };
    let download = Download {
        url: weights.url(&args.base_url),
        dest: dest.clone(),
        checksum: Checksum::Sha256Prefix(weights.sha256_prefix().into()),
        size: None,
    };
    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template("{msg} [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec} eta {eta}").expect("valid template"));
    bar.set_message(weights.file_name);
    let fetched = Downloader::default().fetch(&download, &bar)?;
    bar.finish_and_clear();
    match fetched {
        Fetched::Present => println!("{} is already downloaded and verified", dest.display()),
        Fetched::Downloaded { bytes, resumed } => {
            println!("downloaded {} ({bytes} bytes{}), SHA-256 verified", dest.display(), if resumed { ", resumed" } else { "" })
        }
    }
    Ok(())
}

/// The two template meshes of a dataset.
fn template_meshes(data: &Path) -> Result<[TriMesh; 2]> {
    let manifest = DatasetManifest::read(data).with_context(|| format!("reading the dataset {}", data.display()))?;
    let meshes = Templates::read(data, &manifest.templates)?;
    Ok(std::array::from_fn(|h| TriMesh::new(meshes.verts[h].clone(), meshes.faces[h].clone())))
}

/// The precomputed templates of a dataset's two template meshes, cached in the user cache.
fn templates(data: &Path, config: &TemplateConfig) -> Result<TemplateSet> {
    templates_of(&template_meshes(data)?, config)
}

/// The precomputed templates of two meshes, cached in the user cache.
fn templates_of([left, right]: &[TriMesh; 2], config: &TemplateConfig) -> Result<TemplateSet> {
    Ok(TemplateSet::load_or_compute([left, right], config, &cache_dir().join("templates"))?)
}

/// A dataset's template meshes, or without one the embedded hands (what `render` writes as
/// a dataset's templates).
fn meshes_or_embedded(data: Option<&Path>) -> Result<[TriMesh; 2]> {
    match data {
        Some(data) => template_meshes(data),
        None => Ok([HandAsset::default_hand(HandSide::Left)?.mesh, HandAsset::default_hand(HandSide::Right)?.mesh]),
    }
}

/// A run's network is tied to its template meshes (vertex count and order): refuse a dataset
/// made with other ones.
fn check_dataset_templates(data: &Path, templates: &TemplateSet, run: &Path) -> Result<()> {
    let [left, right] = template_meshes(data)?;
    if TemplateSet::cache_key([&left, &right], &templates.config) != templates.key {
        bail!("{}: its template meshes differ from the ones the run {} was trained on", data.display(), run.display());
    }
    Ok(())
}
