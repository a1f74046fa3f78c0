//! `synthgen model`: the bundled Spectral Graphormer (`synthgen-model`) on synthgen datasets.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use burn::prelude::Device;
use clap::{Args, Subcommand, ValueEnum};
use handmesh::{RefineConfig, TriMesh};
use indicatif::{ProgressBar, ProgressStyle};

use synthgen_model::backbone::ResNetDepth;
use synthgen_model::baselines::{GlobalPooling, MetroConfig, ParametricConfig, PcaModel};
use synthgen_model::data::{RigCamera, RigCameras};
use synthgen_model::device::ComputeDevice;
use synthgen_model::evaluate::REFINE_MAX_SIZE_RATIO;
use synthgen_model::label_models::{LabelModels, MeanMesh};
use synthgen_model::model::{GraphormerConfig, HandNet, ModelConfig};
use synthgen_model::norm::NormKind;
use synthgen_model::pretrained::{TorchvisionWeights, TORCHVISION_BASE_URL};
use synthgen_model::run::{self, EvalOptions, LoaderOptions, Refinement, TrainEvent, TrainOptions};
use synthgen_model::summary::Summary;
use synthgen_model::template::{SpectralFilter, TemplateConfig};
use synthgen_model::train::{Freeze, TrainConfig};

use synthgen::assets::obj_io::write_meshes;
use synthgen::assets::{HandAsset, HandSide};
use synthgen::download::{verify, Checksum, Download, Downloader, Fetched};

/// Train, evaluate and run the bundled model (`--device cpu|torch|cuda|wgpu`).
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
    /// `torch`, `cuda` and `wgpu` need a binary built with that cargo feature
    /// (`cargo build --release -p synthgen --features cuda`; `torch` is feature `tch`,
    /// see model/README.md).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DeviceArg {
    /// burn's CPU backend (flex).
    Cpu,
    /// libtorch's CPU kernels (feature `tch`, linked against an installed PyTorch 2.9).
    Torch,
    /// The first NVIDIA GPU.
    Cuda,
    /// The default GPU adapter through wgpu (Vulkan, Metal, DX12).
    Wgpu,
}

impl DeviceArgs {
    fn device(&self) -> Result<Device> {
        let kind = match self.device {
            DeviceArg::Cpu => ComputeDevice::Cpu,
            DeviceArg::Torch => ComputeDevice::Torch,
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
            let templates = run::templates_of(&meshes_or_embedded(data.as_deref())?, config.template())?;
            let mean_mesh = MeanMesh::of_templates(&templates);
            let pca = match &config {
                ModelConfig::Parametric(c) => Some(PcaModel::zeros(templates.hands[1].positions.iter().flatten().copied().collect(), c.components)),
                _ => None,
            };
            let rig = config.triangulates().then(|| rig_or_default(data.as_deref())).transpose()?;
            let net = HandNet::new(&config, &templates, &LabelModels { mean_mesh, joints: None, pca, rig }, &Device::default())?;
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
    let options = TrainOptions {
        data: args.data,
        split: args.split,
        out: args.out,
        config,
        config_file: args.config.config,
        steps: args.steps,
        checkpoint_every: args.checkpoint_every,
        seed: args.seed,
        joint_samples: args.joint_samples,
        pretrained,
        loader: LoaderOptions { shuffle_buffer: args.shuffle_buffer, threads: args.loader.threads() },
    };
    let bar = ProgressBar::new(options.steps);
    bar.set_style(ProgressStyle::with_template("training [{bar:40}] {pos}/{len} steps {per_sec} eta {eta} {msg}").expect("valid template"));
    run::train(&options, device, |event| match event {
        TrainEvent::Start { step } => bar.set_position(step),
        TrainEvent::Pretrained { tensors, path } => eprintln!("loaded {tensors} backbone tensors from {}", path.display()),
        TrainEvent::Step(metrics) => {
            bar.set_position(metrics.step);
            bar.set_message(format!("loss {:.4}", metrics.loss));
        }
    })?;
    bar.finish();
    Ok(())
}

fn eval(device: &Device, args: EvalArgs) -> Result<()> {
    let options = EvalOptions {
        refine: args.refine.config()?,
        data: args.data,
        split: args.split,
        run: args.run,
        limit: args.limit,
        batch_size: args.batch_size,
        loader_threads: args.loader.threads(),
    };
    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template("evaluating [{bar:40}] {pos}/{len} samples {per_sec} eta {eta}").expect("valid template"));
    let report = run::evaluate_run(&options, device, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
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
    let trained = run::load(&args.run, device)?;
    let inference = run::infer(&trained, &args.images, refine_config.as_ref(), device)?;
    match &inference.refinement {
        Refinement::NotAsked => {}
        Refinement::Refined(report) => eprint!("before refinement:\n{}after:\n{}", report.before, report.after),
        Refinement::NotHandSized => {
            eprintln!("warning: not refined: a predicted hand is over {REFINE_MAX_SIZE_RATIO} times its template's size (is the run trained?)")
        }
    }
    // The parametric baseline predicts the right hand alone: its left hand is a constant.
    let predicted: Vec<(&str, &TriMesh)> = trained.config.model.hands().indices().map(|h| (["left", "right"][h], &inference.meshes[h])).collect();
    write_meshes(&args.out, &predicted, "predicted by synthgen model infer")?;
    let described: Vec<String> = predicted.iter().map(|(name, mesh)| format!("{name}: {} vertices", mesh.positions.len())).collect();
    println!("wrote {} ({})", args.out.display(), described.join(", "));
    Ok(())
}

/// `--pretrained`: a file as given, or for `imagenet` torchvision's weights of `backbone`
/// from the cache, verified again (a damaged file is never loaded).
fn pretrained_file(given: &Path, backbone: ResNetDepth) -> Result<PathBuf> {
    if given != Path::new("imagenet") {
        return Ok(given.to_path_buf());
    }
    let weights = TorchvisionWeights::of(backbone);
    let path = weights.cached_path(&run::cache_dir());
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
        None => weights.cached_path(&run::cache_dir()),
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

/// The dataset's rig, or without one the default rig (a parameter count does not depend on it).
/// The default rig's cameras go through the label writer's `K` ([`synthgen::rig::Intrinsics::spec_k`]), so
/// that they are what a dataset of it records.
fn rig_or_default(data: Option<&Path>) -> Result<RigCameras> {
    if let Some(data) = data {
        return Ok(run::dataset_rig(data)?);
    }
    let rig = synthgen::rig::preset(synthgen::rig::DEFAULT_PRESET)?;
    let cameras = rig.cameras().iter().map(|camera| {
        let k = camera.intrinsics();
        RigCamera::from_labels(&k.spec_k(), k.width, k.height, &camera.rig_from_camera().inverse().to_homogeneous())
    });
    Ok(RigCameras { cameras: cameras.collect() })
}

/// A dataset's template meshes, or without one the embedded hands (what `render` writes as
/// a dataset's templates).
fn meshes_or_embedded(data: Option<&Path>) -> Result<[TriMesh; 2]> {
    match data {
        Some(data) => Ok(run::dataset_template_meshes(data)?),
        None => Ok([HandAsset::default_hand(HandSide::Left)?.mesh, HandAsset::default_hand(HandSide::Right)?.mesh]),
    }
}
