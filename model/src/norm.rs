//! The normalisation after each convolution of the backbone and the fusion: torchvision's
//! BatchNorm, or GroupNorm (Wu & He 2018), which does not depend on the other samples of a
//! batch.

use burn::nn::{BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Which normalisation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormKind {
    /// Batch statistics in training, running statistics in inference (what ImageNet weights
    /// are trained with).
    #[default]
    Batch,
    /// Per-sample statistics over up to 32 groups of channels: training and inference compute
    /// the same thing whatever the batch. From scratch only (no pretrained weights).
    Group,
}

/// Most groups of GroupNorm: the paper's (Wu & He) 32.
const GROUPS: usize = 32;

/// A normalisation layer over `[B, C, H, W]`.
#[derive(Module, Debug)]
pub enum Norm {
    /// [`NormKind::Batch`].
    Batch(BatchNorm),
    /// [`NormKind::Group`].
    Group(GroupNorm),
}

impl Norm {
    /// A layer of `kind` over `channels` channels; GroupNorm takes the largest group count up
    /// to 32 that divides `channels`.
    pub fn new(kind: NormKind, channels: usize, device: &Device) -> Self {
        match kind {
            NormKind::Batch => Norm::Batch(BatchNormConfig::new(channels).init(device)),
            NormKind::Group => {
                let groups = (1..=GROUPS.min(channels)).rev().find(|g| channels % g == 0).unwrap_or(1);
                Norm::Group(GroupNormConfig::new(groups, channels).init(device))
            }
        }
    }

    /// # Shapes
    /// `[B, C, H, W]` → `[B, C, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Norm::Batch(norm) => norm.forward(x),
            Norm::Group(norm) => norm.forward(x),
        }
    }
}
