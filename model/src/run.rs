//! Whole runs, as a library user starts them: [`train`] (a new run, or one resumed from its
//! directory) on a dataset, [`evaluate_run`] on a split, [`infer`] from image files. Each
//! takes plain options and reports progress through a callback; `synthgen model` parses its
//! flags into these and draws the progress bars.

use std::path::{Path, PathBuf};

use burn::prelude::{Device, Tensor, TensorData};
use dataset_spec::{listing_path, DatasetManifest, Templates};
use handmesh::{RefineConfig, RefineReport, TriMesh};

use crate::augment::Augmentation;
use crate::curve::plot_loss_curve;
use crate::data::{batch, network_view, rig_labels, DataError, Loader, LoaderConfig, RigCameras, ShardList};
use crate::evaluate::{evaluate, refine_prediction};
use crate::label_models::{LabelModelError, LabelModels};
use crate::metrics::EvalReport;
use crate::model::ModelConfig;
use crate::pretrained::{load_torchvision, PretrainedError};
use crate::run_dir::{read_metrics, MetricsLog, RunFiles, TrainedRun};
use crate::template::{TemplateConfig, TemplateSet};
use crate::train::{StepMetrics, TrainConfig, Trainer};
use crate::ModelError;

/// Errors of a whole run; each says which run or dataset, the cause is its `source()`.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Building, saving or loading the network.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Reading the dataset's shards.
    #[error(transparent)]
    Data(#[from] DataError),
    /// Loading ImageNet weights into the backbone.
    #[error(transparent)]
    Pretrained(#[from] PretrainedError),
    /// The dataset's manifest or template meshes do not read.
    #[error("reading the dataset {}", data.display())]
    Dataset {
        /// The dataset directory.
        data: PathBuf,
        /// What failed.
        source: dataset_spec::Error,
    },
    /// A run directory with a checkpoint that cannot be resumed.
    #[error("resuming the run {}", run.display())]
    Resume {
        /// The run directory.
        run: PathBuf,
        /// What failed.
        source: ModelError,
    },
    /// A run directory that cannot be loaded for evaluation or inference.
    #[error("loading the run {}", run.display())]
    Load {
        /// The run directory.
        run: PathBuf,
        /// What failed.
        source: ModelError,
    },
    /// A configuration file given to resume a run that was started with another one.
    #[error("{}: differs from the configuration the run {} was started with (its config.json)", file.display(), run.display())]
    ConfigDiffers {
        /// The configuration file given.
        file: PathBuf,
        /// The run directory.
        run: PathBuf,
    },
    /// A dataset labelled with other template meshes than the run's network was built on.
    #[error("{}: its template meshes differ from the ones the run {} was trained on", data.display(), run.display())]
    Templates {
        /// The dataset directory.
        data: PathBuf,
        /// The run directory.
        run: PathBuf,
    },
    /// A dataset whose rig has another camera count than the network is laid out for.
    #[error(
        "{}: its rig has {cameras} cameras, the {} takes {views} views (`model.fusion.views`; a new run on this dataset: `views = {cameras}` under [model.fusion])",
        data.display(),
        run.as_deref().map_or_else(|| "configured network".to_string(), |r| format!("network of the run {}", r.display()))
    )]
    Views {
        /// The dataset directory.
        data: PathBuf,
        /// The run directory, for a trained network.
        run: Option<PathBuf>,
        /// The rig's cameras.
        cameras: usize,
        /// The views the network takes.
        views: usize,
    },
    /// `infer` given another number of images than the network takes views.
    #[error("{given} image file(s) given; the run's network takes one per camera of its rig ({views}), in the rig's camera order")]
    ImageCount {
        /// Images given.
        given: usize,
        /// The views the network takes.
        views: usize,
    },
    /// The label models of a new run (mean mesh, joint regressor, PCA) cannot be fitted.
    #[error("fitting the mean mesh, the joint regressor and (parametric) the PCA on the training labels (fewer PCA components need fewer samples)")]
    LabelModels(#[source] LabelModelError),
    /// A dataset or split whose epoch yields no batch.
    #[error("{} has no samples to train on", data.display())]
    NoSamples {
        /// The dataset directory.
        data: PathBuf,
    },
    /// An input image of `infer` that does not decode.
    #[error("reading the image {}", path.display())]
    Image {
        /// The image file.
        path: PathBuf,
        /// What failed.
        source: image::ImageError,
    },
    /// Refining a prediction failed.
    #[error("refining the predicted meshes")]
    Refine(#[source] ModelError),
}

/// synthgen's user cache: precomputed templates (`templates/`) and downloaded weights.
pub fn cache_dir() -> PathBuf {
    dirs::cache_dir().unwrap_or_else(std::env::temp_dir).join("synthgen")
}

/// The two template meshes a dataset was labelled with (its `templates/`).
pub fn dataset_template_meshes(data: &Path) -> Result<[TriMesh; 2], RunError> {
    let dataset = |source| RunError::Dataset { data: data.to_path_buf(), source };
    let manifest = DatasetManifest::read(data).map_err(dataset)?;
    let meshes = Templates::read(data, &manifest.templates).map_err(dataset)?;
    Ok(std::array::from_fn(|h| TriMesh::new(meshes.verts[h].clone(), meshes.faces[h].clone())))
}

/// The cameras of a dataset's first sample in its rig frame: the rig a network built for a
/// parameter count triangulates with (training fits it on the whole split, [`LabelModels::fit`]).
pub fn dataset_rig(data: &Path) -> Result<RigCameras, RunError> {
    let list = ShardList::open(data, None)?;
    let sample = list.samples().next().ok_or_else(|| DataError::Empty(listing_path(data, None)))??;
    Ok(rig_labels(&sample)?.1)
}

/// The precomputed templates of two meshes, from (or into) the user cache.
pub fn templates_of([left, right]: &[TriMesh; 2], config: &TemplateConfig) -> Result<TemplateSet, RunError> {
    Ok(TemplateSet::load_or_compute([left, right], config, &cache_dir().join("templates")).map_err(ModelError::from)?)
}

/// A run's network is tied to its template meshes (vertex count and order): refuses a dataset
/// made with other ones.
pub fn check_dataset_templates(data: &Path, templates: &TemplateSet, run: &Path) -> Result<(), RunError> {
    let [left, right] = dataset_template_meshes(data)?;
    if TemplateSet::cache_key([&left, &right], &templates.config) != templates.key {
        return Err(RunError::Templates { data: data.to_path_buf(), run: run.to_path_buf() });
    }
    Ok(())
}

/// A network laid out for a camera count ([`ModelConfig::views`]) refuses a dataset whose rig
/// has another; `run` names the trained run, `None` a new one.
pub fn check_dataset_views(data: &Path, model: &ModelConfig, run: Option<&Path>) -> Result<(), RunError> {
    let Some(views) = model.views() else { return Ok(()) };
    let manifest = DatasetManifest::read(data).map_err(|source| RunError::Dataset { data: data.to_path_buf(), source })?;
    let cameras = manifest.rig["cameras"].as_array().map_or(0, Vec::len);
    if cameras != views {
        return Err(RunError::Views { data: data.to_path_buf(), run: run.map(Path::to_path_buf), cameras, views });
    }
    Ok(())
}

/// How the data loader reads shards.
#[derive(Clone, Debug)]
pub struct LoaderOptions {
    /// Samples shuffled across sequences while training; 0 keeps the index order.
    pub shuffle_buffer: usize,
    /// Threads decoding and resizing images.
    pub threads: usize,
}

/// A training run: where its data and directory are and how long it trains.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The dataset directory.
    pub data: PathBuf,
    /// One of its splits (`splits/NAME.json`); `None` trains on every shard.
    pub split: Option<String>,
    /// The run directory; one holding a checkpoint is resumed with its saved configuration.
    pub out: PathBuf,
    /// The configuration of a new run.
    pub config: TrainConfig,
    /// The file `config` was read from, if any: a resumed run must have been started with it.
    pub config_file: Option<PathBuf>,
    /// Optimisation steps in all (a resumed run continues up to this count).
    pub steps: u64,
    /// A checkpoint (and a redrawn loss curve) every this many steps, and at the end.
    pub checkpoint_every: u64,
    /// Seed of the initial weights and of the data order.
    pub seed: u64,
    /// Labelled training samples the joint regressor is fitted on.
    pub joint_samples: usize,
    /// torchvision ImageNet weights for the backbone of a new run (a verified file).
    pub pretrained: Option<PathBuf>,
    /// How the shards are read.
    pub loader: LoaderOptions,
}

/// What a training run reports as it goes.
#[derive(Debug)]
pub enum TrainEvent<'a> {
    /// Training starts (or resumes) at this step.
    Start {
        /// Steps already taken (0 for a new run).
        step: u64,
    },
    /// Pretrained backbone tensors loaded into a new run.
    Pretrained {
        /// Tensors loaded.
        tensors: usize,
        /// The weights file.
        path: &'a Path,
    },
    /// A step was taken.
    Step(&'a StepMetrics),
}

/// Trains (or resumes) a run up to `options.steps`, saving checkpoints into `options.out`.
/// An epoch's order is a function of the seed and the step it starts at, so a resumed run is
/// as reproducible as an uninterrupted one from the same checkpoint.
pub fn train(options: &TrainOptions, device: &Device, mut on_event: impl FnMut(TrainEvent)) -> Result<Trainer, RunError> {
    let out = &options.out;
    let list = ShardList::open(&options.data, options.split.as_deref())?;
    let mut trainer = if Trainer::has_checkpoint(out) {
        let trainer = Trainer::resume(out, device).map_err(|source| RunError::Resume { run: out.clone(), source })?;
        if let Some(file) = &options.config_file {
            if trainer.config != options.config {
                return Err(RunError::ConfigDiffers { file: file.clone(), run: out.clone() });
            }
        }
        check_dataset_templates(&options.data, &trainer.templates, out)?;
        check_dataset_views(&options.data, &trainer.config.model, Some(out))?;
        trainer
    } else {
        let config = options.config.clone();
        check_dataset_views(&options.data, &config.model, None)?;
        let templates = templates_of(&dataset_template_meshes(&options.data)?, config.model.template())?;
        let labels = LabelModels::fit(&list, &config.model, options.joint_samples).map_err(RunError::LabelModels)?;
        let mut trainer = Trainer::new(config, templates, labels, options.seed, device)?;
        if let Some(path) = &options.pretrained {
            let tensors = load_torchvision(trainer.model.backbone_mut(), path)?;
            on_event(TrainEvent::Pretrained { tensors, path });
        }
        trainer
    };
    let loader = Loader::new(
        list,
        LoaderConfig {
            batch_size: trainer.config.batch_size,
            image_size: trainer.config.image_size,
            shuffle_buffer: options.loader.shuffle_buffer,
            seed: options.seed,
            threads: options.loader.threads,
            augment: trainer.config.augment.clone(),
        },
    )?;
    let mut log = MetricsLog::open_at(out, trainer.step)?;
    let checkpoint = |trainer: &mut Trainer| -> Result<(), ModelError> {
        trainer.save(out)?;
        plot_loss_curve(&read_metrics(out)?, &out.join(RunFiles::LOSS_CURVE))
    };
    on_event(TrainEvent::Start { step: trainer.step });
    while trainer.step < options.steps {
        let mut any = false;
        for examples in loader.epoch(trainer.step) {
            let metrics = trainer.step(&batch(&examples?, device));
            any = true;
            log.append(&metrics)?;
            on_event(TrainEvent::Step(&metrics));
            if trainer.step % options.checkpoint_every == 0 {
                checkpoint(&mut trainer)?;
            }
            if trainer.step >= options.steps {
                break;
            }
        }
        if !any {
            return Err(RunError::NoSamples { data: options.data.clone() });
        }
    }
    if !trainer.is_saved_in(out) {
        checkpoint(&mut trainer)?;
    }
    Ok(trainer)
}

/// Loads a run directory for evaluation or inference, naming it when it does not load.
pub fn load(run: &Path, device: &Device) -> Result<TrainedRun, RunError> {
    TrainedRun::load(run, device).map_err(|source| RunError::Load { run: run.to_path_buf(), source })
}

/// An evaluation: a run directory on a dataset or one of its splits.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// The dataset directory.
    pub data: PathBuf,
    /// One of its splits (`splits/NAME.json`); `None` evaluates every shard.
    pub split: Option<String>,
    /// The run directory.
    pub run: PathBuf,
    /// Evaluates only the first this many samples.
    pub limit: Option<usize>,
    /// Samples per forward pass.
    pub batch_size: usize,
    /// Threads decoding and resizing images.
    pub loader_threads: usize,
    /// Also refines every prediction and measures it again.
    pub refine: Option<RefineConfig>,
}

/// Evaluates a run, streaming the split (a test split does not fit in memory as tensors);
/// `progress` gets the samples done and the samples in all.
pub fn evaluate_run(options: &EvalOptions, device: &Device, mut progress: impl FnMut(usize, usize)) -> Result<EvalReport, RunError> {
    let run = load(&options.run, device)?;
    check_dataset_templates(&options.data, &run.templates, &options.run)?;
    check_dataset_views(&options.data, &run.config.model, Some(&options.run))?;
    let list = ShardList::open(&options.data, options.split.as_deref())?;
    let total = options.limit.unwrap_or(usize::MAX).min(list.samples as usize);
    let loader = Loader::new(
        list,
        LoaderConfig {
            batch_size: options.batch_size,
            image_size: run.config.image_size,
            shuffle_buffer: 0,
            seed: 0,
            threads: options.loader_threads,
            augment: Augmentation::default(),
        },
    )?;
    let mut failure = None;
    let mut left = total;
    let chunks = loader.epoch(0).map_while(|chunk| chunk.map_err(|e| failure = Some(e)).ok()).map_while(|mut chunk| {
        chunk.truncate(left);
        left -= chunk.len();
        (!chunk.is_empty()).then_some(chunk)
    });
    let report = evaluate(&run, chunks, options.refine.as_ref(), device, |done| progress(done, total))?;
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(report),
    }
}

/// What became of a prediction's refinement.
#[derive(Debug)]
pub enum Refinement {
    /// None was asked for.
    NotAsked,
    /// Refined; the report compares before and after.
    Refined(Box<RefineReport>),
    /// A predicted hand is not hand-sized (an untrained run's), so it was left as predicted.
    NotHandSized,
}

/// Both hands predicted from one sample's views.
#[derive(Debug)]
pub struct Inference {
    /// The hands as meshes on the templates' faces, left then right.
    pub meshes: [TriMesh; 2],
    /// Whether the meshes were refined, and how that went.
    pub refinement: Refinement,
}

/// Predicts both hands from image files, one per view in the rig's camera order, resized as
/// in training; optionally refined.
pub fn infer(run: &TrainedRun, images: &[PathBuf], refine: Option<&RefineConfig>, device: &Device) -> Result<Inference, RunError> {
    if let Some(views) = run.config.model.views().filter(|&views| views != images.len()) {
        return Err(RunError::ImageCount { given: images.len(), views });
    }
    let size = run.config.image_size;
    let mut pixels = Vec::new();
    for path in images {
        let image = image::open(path).map_err(|source| RunError::Image { path: path.clone(), source })?;
        pixels.extend(network_view(&image.to_rgb8(), size));
    }
    let shape = [1, images.len(), 3, size as usize, size as usize];
    let mut hands = run.predict(Tensor::from_data(TensorData::new(pixels, shape), device)).pop().expect("one sample");
    let mut refinement = Refinement::NotAsked;
    if let Some(config) = refine {
        refinement = match refine_prediction(&run.templates, hands.clone(), config).map_err(RunError::Refine)? {
            Some((refined, report)) => {
                hands = refined;
                Refinement::Refined(Box::new(report))
            }
            None => Refinement::NotHandSized,
        };
    }
    Ok(Inference { meshes: run.templates.meshes(hands), refinement })
}
