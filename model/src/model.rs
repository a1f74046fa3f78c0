//! The Spectral Graphormer and the configuration that selects it or a baseline.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backbone::{ResNet, ResNetDepth};
use crate::baselines::{Metro, MetroConfig, Parametric, ParametricConfig};
use crate::data::RigCameras;
use crate::decoder::SpectralDecoder;
use crate::fusion::{FusionConfig, SoftAttentionFusion};
use crate::label_models::{LabelModels, MeanMesh};
use crate::loss::RegionAnchors;
use crate::norm::NormKind;
use crate::template::{TemplateConfig, TemplateSet};
use crate::train::Freeze;
use crate::transformer::{Encoder, EncoderConfig};
use crate::triangulation::Triangulation;
use crate::ModelError;

/// Settings of the Spectral Graphormer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraphormerConfig {
    /// The image backbone (the paper's ResNet-50).
    pub backbone: ResNetDepth,
    /// Its last stage dilated instead of strided, so the fusion works on a map twice as fine
    /// (26 × 26 instead of 10 × 10 at 128 px): the disparity between the views, which is
    /// where the depth is, spans about a cell of the coarse map at 40 cm on the default rig.
    /// Off in the paper.
    pub dilate_last_stage: bool,
    /// What the templates are precomputed with (clusters K, subsampling, levels, filter).
    pub template: TemplateConfig,
    /// The soft-attention fusion of the views' feature maps into region features.
    pub fusion: FusionConfig,
    /// The transformer from the V' tokens (region feature and template position) to the
    /// coarse offsets.
    pub encoder: EncoderConfig,
    /// One decoder for both hands instead of one per hand (needs identical hand topologies).
    pub shared_decoder: bool,
    /// K region features for each hand (2K attention masks) instead of K shared by both.
    pub regions_per_hand: bool,
    /// The normalisation of the backbone and the fusion.
    pub norm: NormKind,
}

impl Default for GraphormerConfig {
    fn default() -> Self {
        Self {
            backbone: ResNetDepth::ResNet50,
            dilate_last_stage: false,
            template: TemplateConfig::default(),
            fusion: FusionConfig::default(),
            encoder: EncoderConfig::default(),
            shared_decoder: false,
            regions_per_hand: false,
            norm: NormKind::Batch,
        }
    }
}

impl GraphormerConfig {
    /// A layout that lands on the paper's 58.3M total: one decoder shared by both hands and
    /// transformer hidden widths 384/192/96 with 3 heads. Nothing in the paper confirms it;
    /// it is offered so that the totals can be compared like for like.
    pub fn paper_totals() -> Self {
        Self { encoder: EncoderConfig::with_widths(&[384, 192, 96], &[3, 3, 3], &[130, 65, 3], 4), shared_decoder: true, ..Self::default() }
    }
}

/// Which network, with its settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "architecture", rename_all = "snake_case")]
pub enum ModelConfig {
    /// The paper's network ([`SpectralGraphormer`]).
    SpectralGraphormer(GraphormerConfig),
    /// The multi-view METRO baseline ([`Metro`]).
    Metro(MetroConfig),
    /// The PCA baseline ([`Parametric`]), right hand only.
    Parametric(ParametricConfig),
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig::SpectralGraphormer(GraphormerConfig::default())
    }
}

/// The hands a network predicts, and so the ones its losses and metrics score.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hands {
    /// Both hands, left then right.
    #[default]
    Both,
    /// The right hand alone (the paper's parametric baseline, "trained and tested on right
    /// hand only").
    Right,
}

impl Hands {
    /// Indices of the scored hands (0 left, 1 right).
    pub fn indices(self) -> std::ops::Range<usize> {
        match self {
            Hands::Both => 0..2,
            Hands::Right => 1..2,
        }
    }
}

impl ModelConfig {
    /// The hands this network predicts.
    pub fn hands(&self) -> Hands {
        match self {
            ModelConfig::Parametric(_) => Hands::Right,
            _ => Hands::Both,
        }
    }

    /// Whether the network triangulates its regions with the training split's rig.
    pub fn triangulates(&self) -> bool {
        matches!(self, ModelConfig::SpectralGraphormer(c) if c.fusion.triangulate)
    }

    /// The image backbone.
    pub fn backbone(&self) -> ResNetDepth {
        match self {
            ModelConfig::SpectralGraphormer(c) => c.backbone,
            ModelConfig::Metro(c) => c.backbone,
            ModelConfig::Parametric(c) => c.backbone,
        }
    }

    /// The camera count the network is built for (the Spectral Graphormer's per-view image
    /// positions); `None` where any count will do (a max over the views).
    pub fn views(&self) -> Option<usize> {
        match self {
            ModelConfig::SpectralGraphormer(c) if c.fusion.image_position => Some(c.fusion.views),
            _ => None,
        }
    }

    /// The template precomputation this model needs.
    pub fn template(&self) -> &TemplateConfig {
        match self {
            ModelConfig::SpectralGraphormer(c) => &c.template,
            ModelConfig::Metro(c) => &c.template,
            ModelConfig::Parametric(c) => &c.template,
        }
    }
}

/// Region features (and attention masks) of `clusters` clusters: K shared by both hands, or
/// 2K with `per_hand`.
pub(crate) fn region_count(clusters: usize, per_hand: bool) -> usize {
    if per_hand {
        2 * clusters
    } else {
        clusters
    }
}

/// The region feature the tokens of `hand`'s cluster `cluster` draw on: with `per_hand`, the
/// left hand's are 0..K and the right hand's K..2K; otherwise both hands' cluster k is k.
pub(crate) fn region(hand: usize, cluster: usize, clusters: usize, per_hand: bool) -> usize {
    if per_hand {
        hand * clusters + cluster
    } else {
        cluster
    }
}

/// Constants that turn the K region features into V' tokens.
#[derive(Module, Debug)]
pub struct TokenTemplate {
    /// One-hot cluster of every coarse vertex of both hands, `[V', K]`.
    clusters: Tensor<2>,
    /// Coarse template positions of both hands, `[V', 3]`.
    positions: Tensor<2>,
    /// Coarse vertex count of the left hand (where the right hand's tokens start).
    pub split: usize,
}

impl TokenTemplate {
    /// Tokens of both hands' coarse templates; with `per_hand`, the right hand's clusters are
    /// the region features K..2K, the left hand's 0..K.
    pub fn new(templates: &TemplateSet, per_hand: bool, device: &Device) -> Self {
        let k = templates.config.clusters;
        let regions = region_count(k, per_hand);
        let mut onehot = Vec::new();
        let mut positions = Vec::new();
        for (h, hand) in templates.hands.iter().enumerate() {
            for c in hand.coarse_clusters() {
                let own = region(h, c as usize, k, per_hand);
                onehot.extend((0..regions).map(|j| if j == own { 1.0f32 } else { 0.0 }));
            }
            positions.extend(hand.coarse_positions().into_iter().flatten());
        }
        let v = positions.len() / 3;
        Self {
            clusters: Tensor::from_data(TensorData::new(onehot, [v, regions]), device),
            positions: Tensor::from_data(TensorData::new(positions, [v, 3]), device),
            split: templates.hands[0].coarse_indices.len(),
        }
    }

    /// Region features the tokens draw on (K, or 2K with one set per hand).
    pub fn regions(&self) -> usize {
        self.clusters.dims()[1]
    }

    /// Number of tokens V'.
    pub fn len(&self) -> usize {
        self.positions.dims()[0]
    }

    /// Whether there are no tokens.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Each coarse vertex gets the feature of its cluster, concatenated with its position.
    ///
    /// # Shapes
    /// `[B, K, C]` → `[B, V', C + 3]`
    pub fn tokens(&self, regions: Tensor<3>) -> Tensor<3> {
        let b = regions.dims()[0];
        let per_vertex = self.clusters.clone().unsqueeze_dim::<3>(0).repeat_dim(0, b).matmul(regions);
        let pos = self.positions.clone().unsqueeze_dim::<3>(0).repeat_dim(0, b);
        Tensor::cat(vec![per_vertex, pos], 2)
    }

    /// Positions of all coarse vertices repeated over the batch, `[B, V', 3]`.
    pub fn positions(&self, batch: usize) -> Tensor<3> {
        self.positions.clone().unsqueeze_dim::<3>(0).repeat_dim(0, batch)
    }
}

/// Views of a batch folded into the batch axis for the shared backbone.
///
/// # Shapes
/// `[B, N, 3, H, W]` → `[B·N, 3, H, W]`
pub(crate) fn fold_views(images: Tensor<5>) -> Tensor<4> {
    let [b, n, c, h, w] = images.dims();
    images.reshape([b * n, c, h, w])
}

/// The mesh a network's output is an offset from, `[1, V_left + V_right, 3]`: the training
/// split's mean mesh. With the last layer starting at zero, an untrained network predicts it
/// exactly (the trivial baseline) and training only has to learn each frame's deviation.
pub(crate) fn base_mesh(mean: &MeanMesh, templates: &TemplateSet, device: &Device) -> Result<Tensor<3>, ModelError> {
    let expected: usize = templates.hands.iter().map(|h| h.vertex_count()).sum();
    if mean.vertices.len() != expected {
        return Err(ModelError::MeanMesh { len: mean.vertices.len(), expected });
    }
    Ok(Tensor::from_data(TensorData::new(mean.flat(), [1, expected, 3]), device))
}

/// The Spectral Graphormer.
#[derive(Module, Debug)]
pub struct SpectralGraphormer {
    /// The ResNet trunk, shared by the views.
    pub backbone: ResNet,
    /// The views' feature maps → region features and their attention masks.
    pub fusion: SoftAttentionFusion,
    /// The tokens → coarse offsets `[B, V', 3]`, its last block starting at zero.
    pub encoder: Encoder,
    /// One per hand, or a single shared one.
    pub decoders: Vec<SpectralDecoder>,
    /// Each region's rig-frame point from its mask centres, where the fusion triangulates.
    pub triangulation: Option<Triangulation>,
    tokens: TokenTemplate,
    base: Tensor<3>,
}

impl SpectralGraphormer {
    /// The network on `templates`, predicting offsets from `mean`, triangulating (where its
    /// fusion does) with `rig`. The encoder's last block starts at zero and the decoder as
    /// interpolation along the template hierarchy.
    pub fn new(
        config: &GraphormerConfig,
        templates: &TemplateSet,
        mean: &MeanMesh,
        rig: Option<&RigCameras>,
        device: &Device,
    ) -> Result<Self, ModelError> {
        check_templates(&config.template, templates)?;
        let tokens = TokenTemplate::new(templates, config.regions_per_hand, device);
        let filter = &config.template.filter;
        let decoders = if config.shared_decoder {
            if templates.hands[0].levels != templates.hands[1].levels
                || templates.hands[0].coarse_indices.len() != templates.hands[1].coarse_indices.len()
                || templates.hands[0].vertex_count() != templates.hands[1].vertex_count()
            {
                return Err(ModelError::SharedDecoder);
            }
            vec![SpectralDecoder::new(&templates.hands[0], filter, 3, device)]
        } else {
            templates.hands.iter().map(|h| SpectralDecoder::new(h, filter, 3, device)).collect()
        };
        let base = base_mesh(mean, templates, device)?;
        let triangulation = match (config.fusion.triangulate, rig) {
            (false, _) => None,
            (true, _) if !config.fusion.image_position => return Err(ModelError::TriangulateWithoutPositions),
            (true, None) => return Err(ModelError::MissingRig),
            (true, Some(rig)) if rig.cameras.len() != config.fusion.views => {
                return Err(ModelError::RigViews { views: config.fusion.views, cameras: rig.cameras.len() })
            }
            (true, Some(rig)) => {
                let reference = RegionAnchors::new(templates, config.regions_per_hand, device).region_points(base.clone());
                Some(Triangulation::new(rig, reference, device))
            }
        };
        Ok(Self {
            backbone: ResNet::new(config.backbone, config.norm, config.dilate_last_stage, device),
            fusion: SoftAttentionFusion::new(&config.fusion, config.backbone.out_channels(), tokens.regions(), config.norm, device),
            encoder: Encoder::new(&config.encoder, config.fusion.region_channels() + 3, tokens.len(), device)?.with_zero_output(),
            decoders,
            triangulation,
            tokens,
            base,
        })
    }

    /// The coarse mesh f_c from the transformer (before the decoder), as offsets from the base
    /// mesh's coarse vertices.
    ///
    /// # Shapes
    /// `[B, N, 3, H, W]` → `[B, V', 3]`
    pub fn coarse(&self, images: Tensor<5>) -> Tensor<3> {
        self.stages(images).blocks.pop().expect("the encoder has blocks")
    }

    /// Every stage's output up to the coarse mesh, to find where what tells frames apart is
    /// lost; [`SpectralGraphormer::forward`] computes through it.
    pub fn stages(&self, images: Tensor<5>) -> Stages {
        let views = images.dims()[1];
        let backbone = self.backbone.forward(fold_views(images)); // [B·N, C_backbone, h, w]
        let (regions, masks) = self.fusion.forward(backbone.clone(), views); // [B, K, C]
        let regions = match &self.triangulation {
            Some(triangulation) => {
                // The positions as data: the rays are a fixed geometry, and near-parallel ones
                // would send huge gradients into the masks.
                let [b, r, c] = regions.dims();
                let centres = regions.clone().slice([0..b, 0..r, c - 2 * views..c]).detach();
                Tensor::cat(vec![regions, triangulation.forward(centres)], 2)
            }
            None => regions,
        };
        let blocks = self.encoder.forward_blocks(self.tokens.tokens(regions.clone())); // last [B, V', 3]
        Stages { backbone, regions, masks, blocks }
    }

    /// # Shapes
    /// `images`: `[B, N, 3, H, W]` → vertices of both hands `[B, V_left + V_right, 3]`
    pub fn forward(&self, images: Tensor<5>) -> Tensor<3> {
        self.predict(images).vertices
    }

    /// Both hands' vertices and the attention masks that made them.
    pub fn predict(&self, images: Tensor<5>) -> Prediction {
        let mut stages = self.stages(images);
        let coarse = stages.blocks.pop().expect("the encoder has blocks");
        Prediction { vertices: self.decode(coarse) + self.base.clone(), masks: Some(stages.masks) }
    }

    /// Both decoders on the coarse offsets: `[B, V', 3]` → offsets from the base mesh
    /// `[B, V_left + V_right, 3]`.
    pub fn decode(&self, coarse: Tensor<3>) -> Tensor<3> {
        let [b, v, f] = coarse.dims();
        let split = self.tokens.split;
        let left = coarse.clone().slice([0..b, 0..split, 0..f]);
        let right = coarse.slice([0..b, split..v, 0..f]);
        let decoder = |hand: usize| &self.decoders[hand.min(self.decoders.len() - 1)];
        Tensor::cat(vec![decoder(0).forward(left), decoder(1).forward(right)], 1)
    }
}

/// The intermediate outputs of [`SpectralGraphormer::stages`].
pub struct Stages {
    /// Volumetric features `[B·N, C_backbone, h, w]`.
    pub backbone: Tensor<4>,
    /// Region features `[B, R, C]` (R = K, or 2K with regions per hand; then 2N channels of
    /// the image position in each view and 3 triangulated, where on).
    pub regions: Tensor<3>,
    /// Attention masks `[B, N, R, H', W']`.
    pub masks: Tensor<5>,
    /// Each encoder block's output `[B, V', width]`; the last is the coarse offsets
    /// ([`SpectralGraphormer::decode`] takes them to both hands' meshes).
    pub blocks: Vec<Tensor<3>>,
}

pub(crate) fn check_templates(expected: &TemplateConfig, templates: &TemplateSet) -> Result<(), ModelError> {
    if &templates.config != expected {
        return Err(ModelError::TemplateMismatch {
            model: serde_json::to_string(expected).unwrap_or_default(),
            templates: serde_json::to_string(&templates.config).unwrap_or_default(),
        });
    }
    Ok(())
}

/// A network's output for the losses.
pub struct Prediction {
    /// `[B, V_left + V_right, 3]`
    pub vertices: Tensor<3>,
    /// The soft-attention masks `[B, N, R, H', W']`, for the networks that have them.
    pub masks: Option<Tensor<5>>,
}

/// Any of the three networks behind one type, for training and evaluation.
#[derive(Module, Debug)]
pub enum HandNet {
    /// The paper's network.
    SpectralGraphormer(SpectralGraphormer),
    /// The multi-view METRO baseline.
    Metro(Metro),
    /// The parametric (PCA) baseline.
    Parametric(Parametric),
}

impl HandNet {
    /// Builds the network `config` names on the run's label models: the mean mesh the
    /// output starts from, and for the parametric baseline its PCA ([`crate::baselines::PcaModel::fit`]).
    pub fn new(config: &ModelConfig, templates: &TemplateSet, labels: &LabelModels, device: &Device) -> Result<Self, ModelError> {
        Ok(match config {
            ModelConfig::SpectralGraphormer(c) => {
                HandNet::SpectralGraphormer(SpectralGraphormer::new(c, templates, &labels.mean_mesh, labels.rig.as_ref(), device)?)
            }
            ModelConfig::Metro(c) => HandNet::Metro(Metro::new(c, templates, &labels.mean_mesh, device)?),
            ModelConfig::Parametric(c) => {
                let pca = labels.pca.as_ref().ok_or(ModelError::MissingPca)?;
                HandNet::Parametric(Parametric::new(c, templates, pca, &labels.mean_mesh, device)?)
            }
        })
    }

    /// The network with the parts `freeze` names frozen (no gradients, batch norm on its
    /// running statistics).
    pub fn frozen(self, freeze: Freeze) -> Self {
        match freeze {
            Freeze::Nothing => self,
            Freeze::Backbone => self.map_backbone(ResNet::freeze),
            Freeze::AllButBackbone => self.freeze().map_backbone(ResNet::unfreeze),
        }
    }

    fn map_backbone(mut self, f: impl FnOnce(ResNet) -> ResNet) -> Self {
        let backbone = self.backbone_mut();
        let taken = std::mem::replace(backbone, backbone.clone());
        *backbone = f(taken);
        self
    }

    /// The image backbone (e.g. to load pretrained weights into).
    pub fn backbone_mut(&mut self) -> &mut ResNet {
        match self {
            HandNet::SpectralGraphormer(m) => &mut m.backbone,
            HandNet::Metro(m) => &mut m.backbone,
            HandNet::Parametric(m) => &mut m.backbone,
        }
    }

    /// # Shapes
    /// `images`: `[B, N, 3, H, W]` → vertices of both hands `[B, V_left + V_right, 3]`
    pub fn forward(&self, images: Tensor<5>) -> Tensor<3> {
        self.predict(images).vertices
    }

    /// The output the losses score.
    pub fn predict(&self, images: Tensor<5>) -> Prediction {
        match self {
            HandNet::SpectralGraphormer(m) => m.predict(images),
            HandNet::Metro(m) => Prediction { vertices: m.forward(images), masks: None },
            HandNet::Parametric(m) => Prediction { vertices: m.forward(images), masks: None },
        }
    }
}
