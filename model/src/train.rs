//! Training: the configuration of a run ([`TrainConfig`]) and the [`Trainer`], one Adam step
//! on a batch of plain tensors at a time, saved to and resumed from a run directory
//! ([`crate::run_dir`]). Data loading is [`crate::data`]; a whole run is [`crate::run::train`].

use std::path::{Path, PathBuf};

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::augment::Augmentation;
use crate::backbone::ResNetDepth;
use crate::label_models::LabelModels;
use crate::loss::{losses, Batch, LossWeights, RegionAnchors, ScoredMesh};
use crate::model::{GraphormerConfig, HandNet, ModelConfig};
use crate::norm::NormKind;
use crate::run_dir::{check_format, io_err, load_weights, read_json, read_label_models, write_json, RunFiles, TrainState, TrainedRun, RUN_FORMAT};
use crate::template::TemplateSet;
use crate::transformer::EncoderConfig;
use crate::ModelError;

/// Settings of a training run; saved as `config.json` in the run directory before training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The network and its settings.
    pub model: ModelConfig,
    /// Adam's peak learning rate (the paper's 1e-4 on synthetic data).
    pub learning_rate: f64,
    /// How the rate changes over the steps.
    pub schedule: Schedule,
    /// Weights of the loss terms.
    pub loss: LossWeights,
    /// Samples per batch, for the data loader.
    pub batch_size: usize,
    /// Side of the square network input per view (pixels): the data loader resizes to it.
    pub image_size: u32,
    /// Parts that keep their weights (and batch-norm statistics) during training.
    pub freeze: Freeze,
    /// What changes the training images from epoch to epoch (nothing by default).
    pub augment: Augmentation,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelConfig::default(),
            learning_rate: 1e-4,
            schedule: Schedule::default(),
            loss: LossWeights::default(),
            batch_size: 16,
            image_size: 224,
            freeze: Freeze::Nothing,
            augment: Augmentation::default(),
        }
    }
}

/// The learning rate over a run: a linear warm-up from zero, then constant or a cosine decay.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Schedule {
    /// Steps of linear warm-up, the peak reached at the last (post-LN transformers are unstable
    /// at the full rate from the first step).
    pub warmup_steps: u64,
    /// Step at which a cosine decay reaches `final_fraction` of the peak, and stays; 0 keeps
    /// the rate constant after the warm-up.
    pub decay_steps: u64,
    /// The rate at `decay_steps` and after, as a fraction of the peak (0 to 1).
    pub final_fraction: f64,
}

impl Schedule {
    /// The rate of (1-based) step `step` for peak rate `peak`.
    pub fn rate(&self, peak: f64, step: u64) -> f64 {
        if step < self.warmup_steps {
            return peak * step as f64 / self.warmup_steps as f64;
        }
        if self.decay_steps <= self.warmup_steps {
            return peak;
        }
        let t = ((step - self.warmup_steps) as f64 / (self.decay_steps - self.warmup_steps) as f64).min(1.0);
        let floor = peak * self.final_fraction;
        floor + (peak - floor) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

/// Which parameters a run leaves untouched.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Freeze {
    /// Everything trains.
    #[default]
    Nothing,
    /// The image backbone keeps its (pretrained) weights and statistics.
    Backbone,
    /// Only the backbone trains: the paper's synthetic-to-real fine-tuning, where a network
    /// trained on synthetic data adapts its image features to real images.
    AllButBackbone,
}

impl TrainConfig {
    /// A network that trains on two CPU cores: ResNet-18 at 128 × 128 with GroupNorm, a
    /// 64-channel fusion with K region features per hand, one transformer layer of 2 heads per
    /// block (hidden 64 → 32 → 16), no dropout, batch 8, and the paper's rate as the peak (1e-4
    /// after 20 warm-up steps, cosine decay to 1 % at step 500, the results table's budget):
    /// from 3e-4 up, batches that change from step to step collapse the fusion's output to the
    /// same for every frame and the network to the mean mesh. Per-hand regions and 128 px
    /// (a 10 × 10 fusion map instead of 2 × 2) make it memorise faster: six frames reach
    /// 46 mm at step 150 against 83 mm with neither (model/README.md). The attention term at
    /// 0.1 tells the masks where the hands are, which from scratch nothing else does: on 480
    /// one-frame placements it is what first moved the held-out error off the mean mesh's.
    /// The backbone's last stage is dilated (a 26 × 26 fusion map at 128 px): on those
    /// placements the held-out error at step 400 fell from 76.4 to 67.5 mm. The regions are
    /// triangulated and the images augmented: on 1440 placements, 1600 steps, the held-out
    /// error fell from 60.6 mm (augmented only) to 51.0, 53.4 without the augmentation.
    pub fn cpu_small() -> Self {
        let mut graphormer = GraphormerConfig {
            backbone: ResNetDepth::ResNet18,
            dilate_last_stage: true,
            regions_per_hand: true,
            norm: NormKind::Group,
            ..GraphormerConfig::default()
        };
        graphormer.fusion.channels = 64;
        graphormer.fusion.triangulate = true;
        graphormer.encoder = EncoderConfig { dropout: 0.0, ..EncoderConfig::with_widths(&[64, 32, 16], &[2, 2, 2], &[32, 16, 3], 1) };
        Self {
            model: ModelConfig::SpectralGraphormer(graphormer),
            learning_rate: 1e-4,
            schedule: Schedule { warmup_steps: 20, decay_steps: 500, final_fraction: 0.01 },
            batch_size: 8,
            image_size: 128,
            loss: LossWeights { attention: 0.1, ..LossWeights::default() },
            augment: Augmentation::photometric(),
            ..Self::default()
        }
    }

    /// The paper's setting: ResNet-50 at 224 × 224, four transformer layers per block with
    /// dropout 0.1, Adam at 1e-4, batch 16 (a GPU's).
    pub fn paper() -> Self {
        Self::default()
    }

    /// Rejects settings no run can use, naming the field.
    pub fn check(&self) -> Result<(), ModelError> {
        let invalid = |field: &'static str, value: String, expected: &'static str| Err(ModelError::Config { field, value, expected });
        // The backbone halves the image five times; the fusion needs at least a 2×2 map.
        if self.image_size < 64 || self.image_size % 32 != 0 {
            return invalid("image_size", self.image_size.to_string(), "a multiple of 32, at least 64 (the paper's is 224)");
        }
        if self.batch_size == 0 {
            return invalid("batch_size", "0".into(), "at least 1");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return invalid("learning_rate", self.learning_rate.to_string(), "a positive number");
        }
        if !(0.0..=1.0).contains(&self.schedule.final_fraction) {
            return invalid("schedule.final_fraction", self.schedule.final_fraction.to_string(), "between 0 and 1");
        }
        self.augment.check()
    }
}

/// Loss values of one step, and how long it took.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// Steps taken, this one included (its 1-based number).
    pub step: u64,
    /// The weighted total ([`crate::loss::Losses::total`]) before the update.
    pub loss: f32,
    /// The vertex term, unweighted (metres).
    pub vertices: f32,
    /// The reprojection term, unweighted (focal lengths).
    pub reprojection: f32,
    /// The edge-length term, unweighted (m²).
    pub edge: f32,
    /// The attention term, unweighted (0 where it is not weighted).
    #[serde(default)]
    pub attention: f32,
    /// Wall time of the step (forward, backward, optimiser; not data loading, which the
    /// loader overlaps), so that a run's log gives its training throughput.
    #[serde(default)]
    pub seconds: f32,
    /// The learning rate the step was taken with.
    #[serde(default)]
    pub learning_rate: f64,
}

/// A model with its optimiser, on an autodiff device.
pub struct Trainer {
    /// The network being trained, on the autodiff device.
    pub model: HandNet,
    optimizer: ModuleOptimizer,
    scored: ScoredMesh,
    /// Where the attention masks should look, for networks that have them.
    anchors: Option<RegionAnchors>,
    /// The run's settings.
    pub config: TrainConfig,
    /// The template precomputation the network is built on.
    pub templates: TemplateSet,
    /// The label models fitted on the training split.
    pub labels: LabelModels,
    device: Device,
    /// Optimisation steps taken (restored on resume).
    pub step: u64,
    /// The run directory this trainer was resumed from or last saved to, and the step saved
    /// there: the directory already holds the run's constant files.
    saved: Option<(PathBuf, u64)>,
}

impl Trainer {
    /// A fresh model on `device` (made autodiff here), built on the label models fitted on
    /// the training split ([`LabelModels::fit`]), its initial weights drawn from `seed`.
    /// (burn draws them from the backend's generator, which is otherwise seeded from the
    /// system: two runs with one `--seed` started from different weights. On the CPU that
    /// generator is one per process, so trainers built at once on several threads share it.)
    pub fn new(config: TrainConfig, templates: TemplateSet, labels: LabelModels, seed: u64, device: &Device) -> Result<Self, ModelError> {
        config.check()?;
        let device = device.clone().autodiff();
        device.seed(seed);
        let model = HandNet::new(&config.model, &templates, &labels, &device)?.frozen(config.freeze);
        Ok(Self {
            model,
            optimizer: AdamConfig::new().init(),
            scored: ScoredMesh::new(&templates, config.model.hands(), &device),
            anchors: match &config.model {
                ModelConfig::SpectralGraphormer(c) => Some(RegionAnchors::new(&templates, c.regions_per_hand, &device)),
                _ => None,
            },
            config,
            templates,
            labels,
            device,
            step: 0,
            saved: None,
        })
    }

    /// One Adam step on `batch`; returns the losses before the update.
    pub fn step(&mut self, batch: &Batch) -> StepMetrics {
        let start = std::time::Instant::now();
        let batch = batch.to_device(&self.device);
        let predicted = self.model.predict(batch.images.clone());
        let l = losses(predicted, &batch, &self.scored, self.anchors.as_ref(), &self.config.loss);
        let value = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        let [loss, vertices, reprojection, edge, attention] = [&l.total, &l.vertices, &l.reprojection, &l.edge, &l.attention].map(value);
        let grads = GradientsParams::from_grads(l.total.backward(), &self.model);
        let rate = self.config.schedule.rate(self.config.learning_rate, self.step + 1);
        self.model = self.optimizer.step(rate, self.model.clone(), grads);
        self.step += 1;
        StepMetrics { step: self.step, loss, vertices, reprojection, edge, attention, seconds: start.elapsed().as_secs_f32(), learning_rate: rate }
    }

    /// Writes a checkpoint into `dir`: unless this trainer was resumed from or saved to `dir`
    /// before, `config.json`, the templates, the mean mesh and (where there are) the PCA model
    /// and the joint regressor, which stay the same for the whole run; on every save the weights,
    /// the optimiser state and last the step. The weights are written by burn in place, so
    /// `state.json` is removed before they are and written (atomically) after: a run killed
    /// while saving never looks resumable with half-written weights; it resumes from a
    /// complete checkpoint or starts afresh.
    pub fn save(&mut self, dir: &Path) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let state = dir.join(RunFiles::STATE);
        if state.exists() {
            std::fs::remove_file(&state).map_err(io_err(&state))?;
        }
        if self.saved.as_ref().is_none_or(|(saved, _)| saved != dir) {
            write_json(&dir.join(RunFiles::CONFIG), &self.config)?;
            self.templates.save(&dir.join(RunFiles::TEMPLATES))?;
            write_json(&dir.join(RunFiles::MEAN_MESH), &self.labels.mean_mesh)?;
            if let Some(pca) = &self.labels.pca {
                write_json(&dir.join(RunFiles::PCA), pca)?;
            }
            if let Some(joints) = &self.labels.joints {
                write_json(&dir.join(RunFiles::JOINTS), joints)?;
            }
            if let Some(rig) = &self.labels.rig {
                write_json(&dir.join(RunFiles::RIG), rig)?;
            }
        }
        let model_path = dir.join(RunFiles::MODEL);
        self.model.valid().save_file(&model_path).map_err(|e| ModelError::Record { path: model_path, source: e.into() })?;
        let optim_path = dir.join(RunFiles::OPTIMIZER);
        self.optimizer.save(&optim_path).map_err(|e| ModelError::Record { path: optim_path, source: e.into() })?;
        write_json(&state, &TrainState { step: self.step, format: RUN_FORMAT })?;
        self.saved = Some((dir.to_path_buf(), self.step));
        Ok(())
    }

    /// Whether `dir` holds this trainer's current step (it was saved or resumed there since
    /// its last optimisation step).
    pub fn is_saved_in(&self, dir: &Path) -> bool {
        self.saved.as_ref().is_some_and(|(saved, step)| saved == dir && *step == self.step)
    }

    /// Whether `dir` holds a complete checkpoint to resume.
    pub fn has_checkpoint(dir: &Path) -> bool {
        dir.join(RunFiles::STATE).exists()
    }

    /// Continues a run saved by [`Trainer::save`].
    pub fn resume(dir: &Path, device: &Device) -> Result<Self, ModelError> {
        let state = check_format(dir)?;
        let config: TrainConfig = read_json(&dir.join(RunFiles::CONFIG))?;
        let templates = TemplateSet::load(&dir.join(RunFiles::TEMPLATES))?;
        // The seed only draws weights that the checkpoint's then replace.
        let mut trainer = Self::new(config, templates, read_label_models(dir)?, 0, device)?;
        trainer.model = load_weights(trainer.model, dir)?;
        let optim_path = dir.join(RunFiles::OPTIMIZER);
        trainer.optimizer = trainer.optimizer.load(&optim_path).map_err(|e| ModelError::Record { path: optim_path, source: e.into() })?;
        trainer.step = state.step;
        trainer.saved = Some((dir.to_path_buf(), state.step));
        Ok(trainer)
    }

    /// The current weights in inference mode with what they were trained with, as a loaded
    /// run directory would give them (for evaluating during training).
    pub fn to_run(&self) -> TrainedRun {
        TrainedRun { config: self.config.clone(), model: self.model.valid(), templates: self.templates.clone(), labels: self.labels.clone() }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_warms_up_linearly_then_decays_by_a_cosine_to_its_floor() {
        let schedule = Schedule { warmup_steps: 10, decay_steps: 110, final_fraction: 0.1 };
        let rate = |step| schedule.rate(1.0, step);
        assert!((rate(1) - 0.1).abs() < 1e-12 && (rate(5) - 0.5).abs() < 1e-12);
        assert!((rate(10) - 1.0).abs() < 1e-12, "the peak at the end of the warm-up");
        assert!((rate(60) - 0.55).abs() < 1e-12, "half way down the cosine: (1 + 0.1) / 2");
        assert!((rate(110) - 0.1).abs() < 1e-12 && (rate(10_000) - 0.1).abs() < 1e-12);
        assert_eq!(Schedule::default().rate(3e-4, 1), 3e-4, "constant by default");
    }
}
