//! A run directory: its files and format, the JSON-lines metrics log, and the run loaded
//! back for evaluation and inference ([`TrainedRun`]). The [`crate::train::Trainer`] writes it.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::label_models::LabelModels;
use crate::metrics::host_points;
use crate::model::HandNet;
use crate::template::TemplateSet;
use crate::train::{StepMetrics, TrainConfig};
use crate::ModelError;

/// Files of a run directory.
pub struct RunFiles;

impl RunFiles {
    /// The [`TrainConfig`], written before the first step.
    pub const CONFIG: &'static str = "config.json";
    /// The network's weights (burn's record format).
    pub const MODEL: &'static str = "model.bpk";
    /// Adam's moments, so that a resumed run continues the same optimisation.
    pub const OPTIMIZER: &'static str = "optimizer.bpk";
    /// The step of the checkpoint and the run format; written last, so its presence means a
    /// complete checkpoint.
    pub const STATE: &'static str = "state.json";
    /// The parametric baseline's PCA shape space.
    pub const PCA: &'static str = "pca.json";
    /// The training split's mean mesh, rig frame: the network's base and eval's reference.
    pub const MEAN_MESH: &'static str = "mean_mesh.json";
    /// The training split's cameras in the rig frame (a triangulating network's geometry).
    pub const RIG: &'static str = "rig.json";
    /// One [`StepMetrics`] per line.
    pub const METRICS: &'static str = "metrics.jsonl";
    /// The template precomputation the network was built on (so a run infers on its own).
    pub const TEMPLATES: &'static str = "templates.bin";
    /// The keypoint regressor behind MPJPE.
    pub const JOINTS: &'static str = "joint_regressor.json";
    /// The loss terms against the step, redrawn at every checkpoint.
    pub const LOSS_CURVE: &'static str = "loss.png";
}

/// The layout and conventions of a run directory, recorded in `state.json`. Format 5: the
/// training split's rig in `rig.json`, which a triangulating network is built on. Format 4: the
/// Spectral Graphormer's region features carry each view's image position (`C + 2N`
/// channels, N = `model.fusion.views`), not their max over the views. Format 3: the
/// parametric baseline's PCA is of the right hand alone. Format 2: targets, metrics and
/// predictions in the rig frame of each frame, outputs offsets from `mean_mesh.json`.
/// Format 1 (no field): the sequence's world frame.
pub const RUN_FORMAT: u32 = 5;

/// `state.json`: the step a checkpoint holds, and its run format.
#[derive(Serialize, Deserialize)]
pub(crate) struct TrainState {
    pub(crate) step: u64,
    #[serde(default = "first_format")]
    pub(crate) format: u32,
}

fn first_format() -> u32 {
    1
}

/// Refuses a run directory written by another run format, saying what to do.
pub(crate) fn check_format(dir: &Path) -> Result<TrainState, ModelError> {
    let state: TrainState = read_json(&dir.join(RunFiles::STATE))?;
    if state.format != RUN_FORMAT {
        return Err(ModelError::RunFormat { dir: dir.to_path_buf(), found: state.format, expected: RUN_FORMAT });
    }
    Ok(state)
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io { path: path.to_path_buf(), source }
}

pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ModelError> {
    let text = serde_json::to_string_pretty(value).expect("serialisable");
    Ok(dataset_spec::write_atomic(path, text.as_bytes())?)
}

pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ModelError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|source| ModelError::Json { path: path.to_path_buf(), line: None, source })
}

fn read_optional<T: for<'de> Deserialize<'de>>(dir: &Path, name: &str) -> Result<Option<T>, ModelError> {
    let path = dir.join(name);
    if path.exists() {
        read_json(&path).map(Some)
    } else {
        Ok(None)
    }
}

pub(crate) fn read_label_models(dir: &Path) -> Result<LabelModels, ModelError> {
    Ok(LabelModels {
        mean_mesh: read_json(&dir.join(RunFiles::MEAN_MESH))?,
        joints: read_optional(dir, RunFiles::JOINTS)?,
        pca: read_optional(dir, RunFiles::PCA)?,
        rig: read_optional(dir, RunFiles::RIG)?,
    })
}

pub(crate) fn load_weights(model: HandNet, dir: &Path) -> Result<HandNet, ModelError> {
    let path = dir.join(RunFiles::MODEL);
    model.try_load_file(&path).map_err(|e| ModelError::Record { path, source: e.into() })
}

/// A run directory loaded for evaluation and inference: the trained network in inference
/// mode with what it was trained with.
pub struct TrainedRun {
    /// What the run was trained with.
    pub config: TrainConfig,
    /// The network, in inference mode.
    pub model: HandNet,
    /// The template precomputation the network was built on.
    pub templates: TemplateSet,
    /// The training split's mean mesh, joint regressor and (parametric) PCA.
    pub labels: LabelModels,
}

impl TrainedRun {
    /// Loads a run directory written by [`crate::train::Trainer::save`], refusing another
    /// run format.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, ModelError> {
        check_format(dir)?;
        let config: TrainConfig = read_json(&dir.join(RunFiles::CONFIG))?;
        let templates = TemplateSet::load(&dir.join(RunFiles::TEMPLATES))?;
        let labels = read_label_models(dir)?;
        let model = HandNet::new(&config.model, &templates, &labels, device)?;
        let model = load_weights(model, dir)?.valid();
        Ok(Self { config, model, templates, labels })
    }

    /// Both hands' predicted vertices for every sample of `images` (`[B, N, 3, H, W]`).
    pub fn predict(&self, images: Tensor<5>) -> Vec<[Vec<[f32; 3]>; 2]> {
        let split = self.templates.hands[0].vertex_count();
        host_points(self.model.forward(images))
            .into_iter()
            .map(|mut both| {
                let right = both.split_off(split);
                [both, right]
            })
            .collect()
    }
}

/// The step records of a run's `metrics.jsonl`.
pub fn read_metrics(dir: &Path) -> Result<Vec<StepMetrics>, ModelError> {
    let path = dir.join(RunFiles::METRICS);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|source| ModelError::Json { path: path.clone(), line: Some(i + 1), source }))
        .collect()
}

/// Appends one JSON object per line to `metrics.jsonl`.
pub struct MetricsLog {
    file: File,
    path: PathBuf,
}

impl MetricsLog {
    /// Opens `dir/metrics.jsonl` to continue a run whose checkpoint is at `step`. Records past it
    /// (steps a killed run took after its last checkpoint, which the resumed run takes again) are
    /// dropped first, so the log holds each step once.
    pub fn open_at(dir: &Path, step: u64) -> Result<Self, ModelError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let path = dir.join(RunFiles::METRICS);
        if path.exists() {
            let logged = read_metrics(dir)?;
            if logged.iter().any(|m| m.step > step) {
                let kept: String = logged.iter().filter(|m| m.step <= step).map(|m| serde_json::to_string(m).expect("serialisable") + "\n").collect();
                dataset_spec::write_atomic(&path, kept.as_bytes())?;
            }
        }
        let file = OpenOptions::new().create(true).append(true).open(&path).map_err(io_err(&path))?;
        Ok(Self { file, path })
    }

    /// Writes `record` as one line.
    pub fn append<T: Serialize>(&mut self, record: &T) -> Result<(), ModelError> {
        let line = serde_json::to_string(record).expect("serialisable");
        writeln!(self.file, "{line}").map_err(io_err(&self.path))
    }
}
