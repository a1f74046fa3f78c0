//! What a run fits on its training labels before the first step: the mean mesh (the
//! network's starting point, and the trivial predictor every evaluation reports beside the
//! network), the joint regressor behind MPJPE, and the parametric baseline's PCA.

use serde::{Deserialize, Serialize};

use crate::baselines::PcaModel;
use crate::data::{rig_points, DataError, ShardList};
use crate::joints::{HandLabels, JointRegressor};
use crate::model::ModelConfig;
use crate::template::TemplateSet;
use crate::ModelError;

/// Vertices of both hands (left first), rig frame, metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanMesh {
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
    pub mean_mesh: MeanMesh,
    /// `None` only for runs built without labelled joints (tests, benchmarks).
    pub joints: Option<JointRegressor>,
    /// The parametric baseline's shape space; `None` for the other networks.
    pub pca: Option<PcaModel>,
}

/// Why the label models cannot be fitted.
#[derive(Debug, thiserror::Error)]
pub enum LabelModelError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("the training split has no samples")]
    Empty,
}

impl LabelModels {
    /// Streams the rig-frame labels of every sample of `list` once: the mean mesh over all of
    /// them, the joint regressor from the first `joint_samples`, and for the parametric
    /// baseline its PCA from the first quarter.
    pub fn fit(list: &ShardList, model: &ModelConfig, joint_samples: usize) -> Result<Self, LabelModelError> {
        let pca_samples = match model {
            ModelConfig::Parametric(_) => list.samples.div_ceil(4) as usize,
            _ => 0,
        };
        let keep = joint_samples.max(pca_samples).max(1);
        let mut sum: Vec<[f64; 3]> = Vec::new();
        let mut count = 0usize;
        let mut kept: Vec<[Vec<[f32; 3]>; 2]> = Vec::new();
        let mut kept_joints: Vec<[Vec<[f32; 3]>; 2]> = Vec::new();
        for sample in list.samples() {
            let points = rig_points(&sample?)?;
            if sum.is_empty() {
                sum = vec![[0.0; 3]; points.vertices.iter().map(Vec::len).sum()];
            }
            for (s, p) in sum.iter_mut().zip(points.vertices.iter().flatten()) {
                (0..3).for_each(|k| s[k] += f64::from(p[k]));
            }
            count += 1;
            if kept.len() < keep {
                kept.push(points.vertices);
                kept_joints.push(points.joints);
            }
        }
        if count == 0 {
            return Err(LabelModelError::Empty);
        }
        let mean_mesh = MeanMesh { vertices: sum.iter().map(|s| s.map(|c| (c / count as f64) as f32)).collect() };
        let hand = |h: usize| {
            kept.iter().zip(&kept_joints).take(joint_samples.max(1)).map(|(v, j)| HandLabels { vertices: &v[h], joints: &j[h] }).collect::<Vec<_>>()
        };
        let joints = JointRegressor::fit([&hand(0), &hand(1)])?;
        let pca = match model {
            ModelConfig::Parametric(c) => {
                let meshes: Vec<Vec<f32>> = kept.iter().take(pca_samples).map(|v| v.iter().flatten().flatten().copied().collect()).collect();
                Some(PcaModel::fit(&meshes, c.components)?)
            }
            _ => None,
        };
        Ok(Self { mean_mesh, joints: Some(joints), pca })
    }
}
