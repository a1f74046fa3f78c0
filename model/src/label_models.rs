//! What a run fits on its training labels before the first step: the mean mesh (the
//! network's starting point, and the trivial predictor every evaluation reports beside the
//! network), the joint regressor behind MPJPE, and the parametric baseline's PCA.

use serde::{Deserialize, Serialize};

use crate::baselines::{PcaAccumulator, PcaModel};
use crate::data::{rig_labels, DataError, RigCameras, ShardList};
use crate::joints::{HandLabels, JointRegressor};
use crate::model::ModelConfig;
use crate::template::TemplateSet;
use crate::ModelError;

/// The parametric baseline's PCA reads every 4th training sample (the paper fits it on 25 %).
pub const PCA_SAMPLE_EVERY: usize = 4;

/// How far (rotation entries, metres, fractions of the image) a training sample's cameras may
/// lie from the first sample's for a triangulating network: float noise of the label writer.
const RIG_TOLERANCE: f32 = 1e-4;

/// Vertices of both hands (left first), rig frame, metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanMesh {
    /// `[V_left + V_right]` points (model space for [`MeanMesh::of_templates`]).
    pub vertices: Vec<[f32; 3]>,
}

impl MeanMesh {
    /// The templates' own vertices (model space): the base of a network that has no training
    /// labels, e.g. one built only to count its parameters.
    pub fn of_templates(templates: &TemplateSet) -> Self {
        Self { vertices: templates.hands.iter().flat_map(|h| h.positions.iter().copied()).collect() }
    }

    /// The flattened coordinates, `[V_left + V_right, 3]` row-major.
    pub fn flat(&self) -> Vec<f32> {
        self.vertices.iter().flatten().copied().collect()
    }
}

/// The run's label models.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelModels {
    /// The mean of the training samples' rig-frame vertices: the networks' base mesh, and the
    /// trivial predictor that evaluations report beside them.
    pub mean_mesh: MeanMesh,
    /// `None` only for runs built without labelled joints (tests, benchmarks).
    pub joints: Option<JointRegressor>,
    /// The parametric baseline's shape space; `None` for the other networks.
    pub pca: Option<PcaModel>,
    /// The training split's cameras in the rig frame, which the triangulating network
    /// ([`crate::fusion::FusionConfig::triangulate`]) is built on; `None` for runs built
    /// without a dataset (parameter counts, benchmarks).
    pub rig: Option<RigCameras>,
}

/// Why the label models cannot be fitted.
#[derive(Debug, thiserror::Error)]
pub enum LabelModelError {
    /// A training sample that does not read, or whose `head` is not a rigid pose.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The joint regressor or the PCA cannot be fitted (too few samples, a singular system,
    /// meshes of another size, an SVD that fails).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The shard list yields no sample.
    #[error("the training split has no samples")]
    Empty,
}

impl LabelModels {
    /// Streams the rig-frame labels of every sample of `list` once: the mean mesh over all of
    /// them, the joint regressor from `joint_samples` spread evenly over the list (every
    /// `samples / joint_samples`th: the first ones would be the first sequences' frames,
    /// nearly the same pose), and for the parametric
    /// baseline its right-hand PCA from every [`PCA_SAMPLE_EVERY`]th sample (a quarter, spread
    /// evenly over the sequences, whose samples the list holds in order), by
    /// [`PcaAccumulator`] so that no sample is held after it has been read.
    pub fn fit(list: &ShardList, model: &ModelConfig, joint_samples: usize) -> Result<Self, LabelModelError> {
        let mut pca = match model {
            ModelConfig::Parametric(c) => Some(PcaAccumulator::new(c.components)),
            _ => None,
        };
        let mut sum: Vec<[f64; 3]> = Vec::new();
        let mut count = 0usize;
        let mut kept: Vec<[Vec<[f32; 3]>; 2]> = Vec::new();
        let mut kept_joints: Vec<[Vec<[f32; 3]>; 2]> = Vec::new();
        let joint_every = (list.samples as usize / joint_samples.max(1)).max(1);
        let mut rig: Option<RigCameras> = None;
        for sample in list.samples() {
            let sample = sample?;
            let (points, cameras) = rig_labels(&sample)?;
            match &rig {
                None => rig = Some(cameras),
                Some(first) if model.triangulates() => {
                    if first.max_difference(&cameras).is_none_or(|d| d > RIG_TOLERANCE) {
                        let reason = format!(
                            "its cameras differ from the split's first sample's in the rig frame (by more than {RIG_TOLERANCE}): a triangulating network is built on one fixed rig"
                        );
                        return Err(DataError::Sample { key: sample.key().to_string(), reason }.into());
                    }
                }
                Some(_) => {}
            }
            let vertices = points.vertices.iter().map(Vec::len).sum();
            if sum.is_empty() {
                sum = vec![[0.0; 3]; vertices];
            }
            if vertices != sum.len() {
                let reason = format!("{vertices} vertices, the split's first sample {}", sum.len());
                return Err(DataError::Sample { key: sample.key().to_string(), reason }.into());
            }
            for (s, p) in sum.iter_mut().zip(points.vertices.iter().flatten()) {
                (0..3).for_each(|k| s[k] += f64::from(p[k]));
            }
            if let Some(pca) = pca.as_mut().filter(|_| count % PCA_SAMPLE_EVERY == 0) {
                pca.add(points.vertices[1].iter().flatten().copied().collect())?;
            }
            if count % joint_every == 0 && kept.len() < joint_samples.max(1) {
                kept.push(points.vertices);
                kept_joints.push(points.joints);
            }
            count += 1;
        }
        if count == 0 {
            return Err(LabelModelError::Empty);
        }
        let mean_mesh = MeanMesh { vertices: sum.iter().map(|s| s.map(|c| (c / count as f64) as f32)).collect() };
        let hand = |h: usize| kept.iter().zip(&kept_joints).map(|(v, j)| HandLabels { vertices: &v[h], joints: &j[h] }).collect::<Vec<_>>();
        let joints = JointRegressor::fit([&hand(0), &hand(1)])?;
        let pca = pca.map(PcaAccumulator::finish).transpose()?;
        Ok(Self { mean_mesh, joints: Some(joints), pca, rig })
    }
}
