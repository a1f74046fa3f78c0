//! Training pieces: one optimisation step on a batch of plain tensors, checkpoints (config,
//! weights, optimiser state, step counter) and a JSON-lines metrics log; evaluation over
//! batches. The data loading from shards is wired by the caller.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::baselines::PcaModel;
use crate::loss::{losses, Batch, EdgeIndex, LossWeights};
use crate::metrics::{EvalReport, MetricSums};
use crate::model::{HandNet, ModelConfig};
use crate::template::TemplateSet;
use crate::ModelError;

/// Settings of a training run; saved as `config.json` in the run directory before training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    pub model: ModelConfig,
    /// Adam's learning rate (the paper's 1e-4 on synthetic data).
    pub learning_rate: f64,
    pub loss: LossWeights,
    /// Samples per batch, for the data loader.
    pub batch_size: usize,
    /// Side of the square network input per view (pixels): the data loader resizes to it.
    pub image_size: u32,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self { model: ModelConfig::default(), learning_rate: 1e-4, loss: LossWeights::default(), batch_size: 16, image_size: 224 }
    }
}

/// Loss values of one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    pub step: u64,
    pub loss: f32,
    pub vertices: f32,
    pub reprojection: f32,
    pub edge: f32,
}

/// Files of a run directory.
pub struct RunFiles;

impl RunFiles {
    pub const CONFIG: &'static str = "config.json";
    pub const MODEL: &'static str = "model.bpk";
    pub const OPTIMIZER: &'static str = "optimizer.bpk";
    pub const STATE: &'static str = "state.json";
    pub const PCA: &'static str = "pca.json";
    pub const METRICS: &'static str = "metrics.jsonl";
}

#[derive(Serialize, Deserialize)]
struct TrainState {
    step: u64,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io { path: path.to_path_buf(), source }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ModelError> {
    let text = serde_json::to_string_pretty(value).expect("serialisable");
    std::fs::write(path, text).map_err(io_err(path))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ModelError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|e| ModelError::Json { path: path.to_path_buf(), reason: e.to_string() })
}

/// A model with its optimiser, on an autodiff device.
pub struct Trainer {
    pub model: HandNet,
    optimizer: ModuleOptimizer,
    edges: EdgeIndex,
    pub config: TrainConfig,
    pca: Option<PcaModel>,
    device: Device,
    pub step: u64,
}

impl Trainer {
    /// A fresh model on `device` (made autodiff here).
    pub fn new(config: TrainConfig, templates: &TemplateSet, pca: Option<PcaModel>, device: &Device) -> Result<Self, ModelError> {
        let device = device.clone().autodiff();
        let model = HandNet::new(&config.model, templates, pca.as_ref(), &device)?;
        Ok(Self {
            model,
            optimizer: AdamConfig::new().init(),
            edges: EdgeIndex::new(templates, &device),
            config,
            pca,
            device,
            step: 0,
        })
    }

    /// One Adam step on `batch`; returns the losses before the update.
    pub fn step(&mut self, batch: &Batch) -> StepMetrics {
        let batch = batch.to_device(&self.device);
        let predicted = self.model.forward(batch.images.clone());
        let l = losses(predicted, &batch, &self.edges, &self.config.loss);
        let value = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        self.step += 1;
        let metrics = StepMetrics {
            step: self.step,
            loss: value(&l.total),
            vertices: value(&l.vertices),
            reprojection: value(&l.reprojection),
            edge: value(&l.edge),
        };
        let grads = GradientsParams::from_grads(l.total.backward(), &self.model);
        self.model = self.optimizer.step(self.config.learning_rate, self.model.clone(), grads);
        metrics
    }

    /// Writes `config.json`, the weights, the optimiser state, the step and (for the
    /// parametric baseline) the PCA model into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        write_json(&dir.join(RunFiles::CONFIG), &self.config)?;
        write_json(&dir.join(RunFiles::STATE), &TrainState { step: self.step })?;
        if let Some(pca) = &self.pca {
            write_json(&dir.join(RunFiles::PCA), pca)?;
        }
        let model_path = dir.join(RunFiles::MODEL);
        self.model
            .valid()
            .save_file(&model_path)
            .map_err(|e| ModelError::Record { path: model_path, reason: e.to_string() })?;
        let optim_path = dir.join(RunFiles::OPTIMIZER);
        self.optimizer.save(&optim_path).map_err(|e| ModelError::Record { path: optim_path, reason: e.to_string() })
    }

    /// Continues a run saved by [`Trainer::save`].
    pub fn resume(dir: &Path, templates: &TemplateSet, device: &Device) -> Result<Self, ModelError> {
        let config: TrainConfig = read_json(&dir.join(RunFiles::CONFIG))?;
        let state: TrainState = read_json(&dir.join(RunFiles::STATE))?;
        let pca = load_pca(dir)?;
        let mut trainer = Self::new(config, templates, pca, device)?;
        trainer.model = load_weights(trainer.model, dir)?;
        let optim_path = dir.join(RunFiles::OPTIMIZER);
        trainer.optimizer = trainer
            .optimizer
            .load(&optim_path)
            .map_err(|e| ModelError::Record { path: optim_path, reason: e.to_string() })?;
        trainer.step = state.step;
        Ok(trainer)
    }

    /// Predictions of the current weights in inference mode (no dropout, running batch-norm
    /// statistics, no autodiff).
    ///
    /// # Shapes
    /// `[B, N, 3, H, W]` → `[B, V_left + V_right, 3]`
    pub fn predict(&self, images: Tensor<5>) -> Tensor<3> {
        let model = self.model.valid();
        let device = model.devices().first().cloned().unwrap_or_else(|| self.device.clone());
        model.forward(images.to_device(&device))
    }
}

fn load_pca(dir: &Path) -> Result<Option<PcaModel>, ModelError> {
    let path = dir.join(RunFiles::PCA);
    if path.exists() { read_json(&path).map(Some) } else { Ok(None) }
}

fn load_weights(model: HandNet, dir: &Path) -> Result<HandNet, ModelError> {
    let path = dir.join(RunFiles::MODEL);
    model.try_load_file(&path).map_err(|e| ModelError::Record { path, reason: e.to_string() })
}

/// The trained model of a run directory, for evaluation and inference.
pub fn load_model(dir: &Path, templates: &TemplateSet, device: &Device) -> Result<HandNet, ModelError> {
    let config: TrainConfig = read_json(&dir.join(RunFiles::CONFIG))?;
    let pca = load_pca(dir)?;
    let model = HandNet::new(&config.model, templates, pca.as_ref(), device)?;
    Ok(load_weights(model, dir)?.valid())
}

/// Evaluates `model` over batches (vertices; joints are added by the caller through
/// [`MetricSums::add_joints`] where a joint regressor exists).
pub fn evaluate(model: &HandNet, batches: impl IntoIterator<Item = Batch>, templates: &TemplateSet) -> EvalReport {
    let mut sums = MetricSums::default();
    let split = templates.hands[0].vertex_count();
    for batch in batches {
        let predicted = model.forward(batch.images.clone());
        sums.add_vertices(predicted, batch.vertices, split);
    }
    sums.report()
}

/// Appends one JSON object per line to `metrics.jsonl`.
pub struct MetricsLog {
    file: File,
    path: PathBuf,
}

impl MetricsLog {
    /// Opens (appending, so a resumed run continues the log) `dir/metrics.jsonl`.
    pub fn open(dir: &Path) -> Result<Self, ModelError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let path = dir.join(RunFiles::METRICS);
        let file = OpenOptions::new().create(true).append(true).open(&path).map_err(io_err(&path))?;
        Ok(Self { file, path })
    }

    pub fn append<T: Serialize>(&mut self, record: &T) -> Result<(), ModelError> {
        let line = serde_json::to_string(record).expect("serialisable");
        writeln!(self.file, "{line}").map_err(io_err(&self.path))
    }
}
