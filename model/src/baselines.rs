//! The paper's baselines on the same data path: METRO extended to multi-view, and a
//! parametric model (PCA of training meshes + MLP head).

use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backbone::{ResNet, ResNetDepth};
use crate::decoder::VertexLinear;
use crate::label_models::MeanMesh;
use crate::model::{base_mesh, check_templates, fold_views, TokenTemplate};
use crate::norm::NormKind;
use crate::summary::parameter_count;
use crate::template::{TemplateConfig, TemplateSet};
use crate::transformer::{zeroed, Encoder, EncoderConfig};
use crate::ModelError;

/// How the multi-view feature maps become one global feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GlobalPooling {
    /// The maximum over every cell of every view (the default, and the parametric baseline's).
    Max,
    /// The mean over every cell of every view.
    Avg,
}

/// Global feature `[B, C]` from volumetric features of all views.
///
/// # Shapes
/// `[B·N, C, h, w]` → `[B, C]`
fn global_feature(volumetric: Tensor<4>, views: usize, pooling: GlobalPooling) -> Tensor<2> {
    let [bn, c, h, w] = volumetric.dims();
    let x = volumetric.reshape([bn / views, views, c, h * w]).swap_dims(1, 2).reshape([bn / views, c, views * h * w]);
    match pooling {
        GlobalPooling::Max => x.max_dim(2),
        GlobalPooling::Avg => x.mean_dim(2),
    }
    .reshape([bn / views, c])
}

/// Settings of the multi-view METRO baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetroConfig {
    /// The image backbone (the paper's ResNet-50).
    pub backbone: ResNetDepth,
    /// Only the coarse token template is used (positions of the V' tokens).
    pub template: TemplateConfig,
    /// How the views' feature maps become the global feature given to every token.
    pub pooling: GlobalPooling,
    /// METRO's hand setting (hidden 1024/256/64, 4 heads), widths 2051 → 1026 → 513 → 256 as
    /// the paper's table, then a linear 256 → 3.
    pub encoder: EncoderConfig,
    /// Vertex counts of the FC upsampling of both hands together, before the final 2V;
    /// `None` takes the paper's 1624 and 4023 scaled to the template's size.
    pub upsample_sizes: Option<Vec<usize>>,
}

impl Default for MetroConfig {
    fn default() -> Self {
        Self {
            backbone: ResNetDepth::ResNet50,
            template: TemplateConfig::default(),
            pooling: GlobalPooling::Max,
            encoder: EncoderConfig::with_widths(&[1024, 256, 64], &[4, 4, 4], &[1026, 513, 256], 4),
            upsample_sizes: None,
        }
    }
}

/// METRO extended to multi-view: a pooled global feature concatenated to every template
/// token, the transformer, and FC upsampling along the vertex axis.
#[derive(Module, Debug)]
pub struct Metro {
    pub(crate) backbone: ResNet,
    encoder: Encoder,
    to_xyz: Linear,
    upsample: Vec<VertexLinear>,
    tokens: TokenTemplate,
    base: Tensor<3>,
    #[module(skip)]
    pooling: GlobalPooling,
}

impl Metro {
    /// METRO predicting offsets from `mean`, as the Spectral Graphormer does (its last layer
    /// starts at zero); its upsampling sizes have no template points, so those layers start
    /// random as in METRO.
    pub fn new(config: &MetroConfig, templates: &TemplateSet, mean: &MeanMesh, device: &Device) -> Result<Self, ModelError> {
        check_templates(&config.template, templates)?;
        let tokens = TokenTemplate::new(templates, false, device);
        let total = templates.hands.iter().map(|h| h.vertex_count()).sum::<usize>();
        let sizes = config.upsample_sizes.clone().unwrap_or_else(|| {
            // 804 → 1624 → 4023 → 8046 for the 4023-vertex templates.
            vec![(total as f64 * 1624.0 / 8046.0).round() as usize, total / 2]
        });
        let mut from = tokens.len();
        let mut upsample = Vec::new();
        for &to in sizes.iter().chain(std::iter::once(&total)) {
            upsample.push(VertexLinear::new(from, to, device));
            from = to;
        }
        let channels = config.backbone.out_channels();
        let last = config.encoder.blocks.last().map_or(channels + 3, |b| b.out);
        Ok(Self {
            backbone: ResNet::new(config.backbone, NormKind::Batch, false, device),
            encoder: Encoder::new(&config.encoder, channels + 3, tokens.len(), device)?,
            to_xyz: zeroed(&LinearConfig::new(last, 3).init(device)),
            upsample,
            tokens,
            base: base_mesh(mean, templates, device)?,
            pooling: config.pooling,
        })
    }

    /// Learnable parameters of the backbone (batch-norm running statistics excluded).
    pub fn backbone_params(&self) -> usize {
        parameter_count(&self.backbone)
    }

    /// Learnable parameters of the transformer and its linear head to xyz.
    pub fn encoder_params(&self) -> usize {
        parameter_count(&self.encoder) + parameter_count(&self.to_xyz)
    }

    /// Learnable parameters of the FC upsampling from the V' tokens to both hands' vertices.
    pub fn upsample_params(&self) -> usize {
        parameter_count(&self.upsample)
    }

    /// # Shapes
    /// `[B, N, 3, H, W]` → `[B, V_left + V_right, 3]`
    pub fn forward(&self, images: Tensor<5>) -> Tensor<3> {
        let [b, views, ..] = images.dims();
        let global = global_feature(self.backbone.forward(fold_views(images)), views, self.pooling); // [B, C]
        let c = global.dims()[1];
        let v = self.tokens.len();
        let feats = global.unsqueeze_dim::<3>(1).expand([b, v, c]);
        let tokens = Tensor::cat(vec![feats, self.tokens.positions(b)], 2); // [B, V', C + 3]
        let coarse = self.to_xyz.forward(self.encoder.forward(tokens)); // [B, V', 3]
        self.upsample.iter().fold(coarse, |x, up| up.forward(x)) + self.base.clone()
    }
}

/// A linear shape space of the right hand: `mesh = mean + Σ_i c_i · component_i`, with
/// components scaled by their standard deviation so that the coefficients have unit variance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PcaModel {
    /// `[V·3]`, flattened vertices.
    pub mean: Vec<f32>,
    /// `[k, V·3]`, row-major.
    pub components: Vec<f32>,
    /// k, the number of components (rows of `components`).
    pub count: usize,
}

/// Incremental PCA (Ross et al. 2008, as scikit-learn's `IncrementalPCA`): meshes arrive one
/// by one and every `batch` of them is folded into the current basis by a thin SVD of
/// `[diag(σ)·Vᵀ; batch − batch mean; mean correction]`. Memory is O((k + batch) · D) whatever the
/// number of meshes: neither the meshes nor an S × S Gram matrix (500 GB at 250k samples) are
/// ever held. Exact when the meshes span at most `count` dimensions.
#[derive(Clone, Debug)]
pub struct PcaAccumulator {
    count: usize,
    batch_rows: usize,
    pending: Vec<Vec<f32>>,
    seen: usize,
    mean: Vec<f64>,
    /// `σ_i · v_iᵀ`, `[≤ count, D]`.
    scaled_basis: Option<faer::Mat<f64>>,
}

impl PcaAccumulator {
    /// An accumulator for `count` components.
    pub fn new(count: usize) -> Self {
        Self { count, batch_rows: (2 * count).max(256), pending: Vec::new(), seen: 0, mean: Vec::new(), scaled_basis: None }
    }

    /// Adds one flattened mesh.
    pub fn add(&mut self, mesh: Vec<f32>) -> Result<(), ModelError> {
        let expected = self.pending.first().map(Vec::len).unwrap_or(self.mean.len());
        if expected != 0 && mesh.len() != expected {
            return Err(ModelError::PcaShape { index: self.seen + self.pending.len(), len: mesh.len(), expected });
        }
        self.pending.push(mesh);
        if self.pending.len() == self.batch_rows {
            self.fold()?;
        }
        Ok(())
    }

    fn fold(&mut self) -> Result<(), ModelError> {
        let rows = std::mem::take(&mut self.pending);
        let (n, d) = (rows.len(), rows.first().map_or(0, Vec::len));
        if n == 0 {
            return Ok(());
        }
        let batch_mean: Vec<f64> = (0..d).map(|j| rows.iter().map(|r| f64::from(r[j])).sum::<f64>() / n as f64).collect();
        let previous = self.scaled_basis.take();
        let kept = previous.as_ref().map_or(0, |b| b.nrows());
        let correction = usize::from(self.seen > 0);
        // The shift between the old and the batch mean enters weighted as in Ross et al.
        let weight = (self.seen as f64 * n as f64 / (self.seen + n) as f64).sqrt();
        let stacked = faer::Mat::<f64>::from_fn(kept + n + correction, d, |i, j| {
            if i < kept {
                previous.as_ref().map_or(0.0, |b| b[(i, j)])
            } else if i < kept + n {
                f64::from(rows[i - kept][j]) - batch_mean[j]
            } else {
                weight * (self.mean[j] - batch_mean[j])
            }
        });
        let svd = stacked.thin_svd().map_err(|e| ModelError::Pca(format!("{e:?}")))?;
        let (sigma, v) = (svd.S().column_vector(), svd.V());
        let mut order: Vec<usize> = (0..sigma.nrows()).collect();
        order.sort_by(|&a, &b| sigma[b].total_cmp(&sigma[a]));
        order.truncate(self.count);
        self.scaled_basis = Some(faer::Mat::from_fn(order.len(), d, |r, j| sigma[order[r]] * v[(j, order[r])]));
        let total = self.seen + n;
        self.mean = if self.seen == 0 {
            batch_mean
        } else {
            self.mean.iter().zip(&batch_mean).map(|(m, b)| (m * self.seen as f64 + b * n as f64) / total as f64).collect()
        };
        self.seen = total;
        Ok(())
    }

    /// The shape space of every mesh added.
    pub fn finish(mut self) -> Result<PcaModel, ModelError> {
        let samples = self.seen + self.pending.len();
        if samples <= self.count {
            return Err(ModelError::PcaSamples { samples, components: self.count });
        }
        self.fold()?;
        let basis = self.scaled_basis.expect("folded at least one batch");
        // σ_i² / (S − 1) is component i's variance: rows become √variance · v_i.
        let scale = 1.0 / ((samples - 1) as f64).sqrt();
        let d = self.mean.len();
        let mut components = vec![0.0f32; self.count * d];
        for r in 0..basis.nrows() {
            for j in 0..d {
                components[r * d + j] = (basis[(r, j)] * scale) as f32;
            }
        }
        Ok(PcaModel { mean: self.mean.into_iter().map(|x| x as f32).collect(), components, count: self.count })
    }
}

impl PcaModel {
    /// Fits `count` components to `meshes` (each flattened), through [`PcaAccumulator`].
    pub fn fit(meshes: &[Vec<f32>], count: usize) -> Result<Self, ModelError> {
        let mut pca = PcaAccumulator::new(count);
        for mesh in meshes {
            pca.add(mesh.clone())?;
        }
        pca.finish()
    }

    /// A shape space of `count` zero components around `mean`: what a parametric model is
    /// built with before its PCA is fitted, e.g. to count its parameters (the basis is a
    /// constant, not a parameter).
    pub fn zeros(mean: Vec<f32>, count: usize) -> Self {
        let d = mean.len();
        Self { mean, components: vec![0.0; count * d], count }
    }

    /// Meshes from coefficients.
    ///
    /// # Shapes
    /// `mean`: `[V·3]`, `components`: `[k, V·3]`, `coefficients`: `[B, k]` → `[B, V, 3]`
    fn decode(mean: &Tensor<1>, components: &Tensor<2>, coefficients: Tensor<2>) -> Tensor<3> {
        let b = coefficients.dims()[0];
        let d = mean.dims()[0];
        (coefficients.matmul(components.clone()) + mean.clone().unsqueeze_dim(0)).reshape([b, d / 3, 3])
    }
}

/// Settings of the parametric baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParametricConfig {
    /// The image backbone (the paper's ResNet-50).
    pub backbone: ResNetDepth,
    /// The template precomputation the network must be built on (checked); the network uses
    /// only the templates' vertex counts, for the two-hand output layout.
    pub template: TemplateConfig,
    /// Widths of the MLP's hidden layers (the paper's 1024, 512).
    pub hidden: Vec<usize>,
    /// PCA components (the paper's 200).
    pub components: usize,
}

impl Default for ParametricConfig {
    fn default() -> Self {
        Self { backbone: ResNetDepth::ResNet50, template: TemplateConfig::default(), hidden: vec![1024, 512], components: 200 }
    }
}

/// ResNet, max-pooled global feature, MLP to PCA coefficients, fixed PCA decoder of the
/// right hand. Its output keeps the two-hand layout of the other networks: the left hand is
/// the training split's mean left hand, a constant that no loss or metric scores
/// ([`crate::model::Hands::Right`]).
#[derive(Module, Debug)]
pub struct Parametric {
    pub(crate) backbone: ResNet,
    mlp: Vec<Linear>,
    relu: Relu,
    mean: Tensor<1>,
    components: Tensor<2>,
    /// `[1, V_left, 3]`
    left: Tensor<3>,
}

impl Parametric {
    /// The network on `templates`, decoding through `pca` (the right hand's shape space) with
    /// the left hand fixed at `mean`'s left hand. Fails unless `pca` has `config.components`
    /// components over the right template's vertices.
    pub fn new(config: &ParametricConfig, templates: &TemplateSet, pca: &PcaModel, mean: &MeanMesh, device: &Device) -> Result<Self, ModelError> {
        check_templates(&config.template, templates)?;
        let d = templates.hands[1].vertex_count() * 3;
        let split = templates.hands[0].vertex_count();
        let left = base_mesh(mean, templates, device)?.slice([0..1, 0..split, 0..3]);
        if pca.mean.len() != d {
            return Err(ModelError::PcaShape { index: 0, len: pca.mean.len(), expected: d });
        }
        if pca.count != config.components {
            return Err(ModelError::PcaComponents { model: config.components, pca: pca.count });
        }
        let mut widths = vec![config.backbone.out_channels()];
        widths.extend(&config.hidden);
        widths.push(config.components);
        let mut mlp: Vec<Linear> = widths.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect();
        // Coefficients start at zero: the untrained model predicts the PCA mean.
        if let Some(last) = mlp.last_mut() {
            *last = zeroed(last);
        }
        Ok(Self {
            backbone: ResNet::new(config.backbone, NormKind::Batch, false, device),
            mlp,
            relu: Relu::new(),
            mean: Tensor::from_data(TensorData::new(pca.mean.clone(), [d]), device),
            components: Tensor::from_data(TensorData::new(pca.components.clone(), [pca.count, d]), device),
            left,
        })
    }

    /// Learnable parameters of the backbone (batch-norm running statistics excluded).
    pub fn backbone_params(&self) -> usize {
        parameter_count(&self.backbone)
    }

    /// Learnable parameters of the MLP to the PCA coefficients (the PCA basis is a constant).
    pub fn head_params(&self) -> usize {
        parameter_count(&self.mlp)
    }

    /// # Shapes
    /// `[B, N, 3, H, W]` → `[B, V_left + V_right, 3]`
    pub fn forward(&self, images: Tensor<5>) -> Tensor<3> {
        let views = images.dims()[1];
        let mut x = global_feature(self.backbone.forward(fold_views(images)), views, GlobalPooling::Max);
        for (i, layer) in self.mlp.iter().enumerate() {
            x = layer.forward(x);
            if i + 1 < self.mlp.len() {
                x = self.relu.forward(x);
            }
        }
        let b = x.dims()[0];
        Tensor::cat(vec![self.left.clone().repeat_dim(0, b), PcaModel::decode(&self.mean, &self.components, x)], 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pca_reconstructs_meshes_in_its_span() {
        // Meshes mean + a·e1 + b·e2 lie in a 2-D affine space: 2 components reconstruct them.
        let d = 12;
        let meshes: Vec<Vec<f32>> = (0..6)
            .map(|i| {
                let (a, b) = (i as f32 * 0.3 - 0.7, ((i * 5) % 3) as f32 - 1.0);
                (0..d).map(|j| 0.1 * j as f32 + a * (j % 2) as f32 + b * (j / 6) as f32).collect()
            })
            .collect();
        // In one batch, and folded in batches of three (the incremental path).
        for batch_rows in [256, 3] {
            let mut accumulator = PcaAccumulator::new(2);
            accumulator.batch_rows = batch_rows;
            meshes.iter().for_each(|m| accumulator.add(m.clone()).unwrap());
            assert_reconstructs(&accumulator.finish().unwrap(), &meshes);
        }
        assert!(PcaModel::fit(&meshes[..2], 2).is_err());
        let mut accumulator = PcaAccumulator::new(2);
        accumulator.add(meshes[0].clone()).unwrap();
        assert!(matches!(accumulator.add(vec![0.0; d + 3]), Err(ModelError::PcaShape { index: 1, len: 15, expected: 12 })));
    }

    fn assert_reconstructs(pca: &PcaModel, meshes: &[Vec<f32>]) {
        let d = pca.mean.len();
        let device = Device::default();
        let mean = Tensor::<1>::from_data(TensorData::new(pca.mean.clone(), [d]), &device);
        let comps = Tensor::<2>::from_data(TensorData::new(pca.components.clone(), [2, d]), &device);
        for m in meshes {
            // Project: coefficients = comps⁺ (m − mean) via least squares on 2 columns.
            let x = Tensor::<2>::from_data(TensorData::new(m.clone(), [1, d]), &device) - mean.clone().unsqueeze_dim(0);
            let gram = comps.clone().matmul(comps.clone().transpose()).into_data().try_into_vec::<f32>().unwrap();
            let rhs = x.matmul(comps.clone().transpose()).into_data().try_into_vec::<f32>().unwrap();
            let det = gram[0] * gram[3] - gram[1] * gram[2];
            let c = [(gram[3] * rhs[0] - gram[1] * rhs[1]) / det, (gram[0] * rhs[1] - gram[2] * rhs[0]) / det];
            let coeff = Tensor::<2>::from_data(TensorData::new(c.to_vec(), [1, 2]), &device);
            let rec = PcaModel::decode(&mean, &comps, coeff).into_data().try_into_vec::<f32>().unwrap();
            for (r, t) in rec.iter().zip(m) {
                assert!((r - t).abs() < 1e-3, "{r} vs {t}");
            }
        }
    }
}
