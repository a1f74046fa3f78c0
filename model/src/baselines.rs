//! The paper's baselines on the same data path: METRO extended to multi-view, and a
//! parametric model (PCA of training meshes + MLP head).

use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;
use faer::Side;
use serde::{Deserialize, Serialize};

use crate::backbone::{ResNet, ResNetDepth};
use crate::decoder::VertexLinear;
use crate::label_models::MeanMesh;
use crate::model::{base_mesh, check_templates, fold_views, TokenTemplate};
use crate::summary::parameter_count;
use crate::template::{TemplateConfig, TemplateSet};
use crate::transformer::{zeroed, Encoder, EncoderConfig};
use crate::ModelError;

/// How the multi-view feature maps become one global feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GlobalPooling {
    Max,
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
    pub backbone: ResNetDepth,
    /// Only the coarse token template is used (positions of the V' tokens).
    pub template: TemplateConfig,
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
        let tokens = TokenTemplate::new(templates, device);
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
            backbone: ResNet::new(config.backbone, device),
            encoder: Encoder::new(&config.encoder, channels + 3, tokens.len(), device)?,
            to_xyz: zeroed(&LinearConfig::new(last, 3).init(device)),
            upsample,
            tokens,
            base: base_mesh(mean, templates, device)?,
            pooling: config.pooling,
        })
    }

    pub fn backbone_params(&self) -> usize {
        parameter_count(&self.backbone)
    }

    pub fn encoder_params(&self) -> usize {
        parameter_count(&self.encoder) + parameter_count(&self.to_xyz)
    }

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

/// A linear shape space of both hands: `mesh = mean + Σ_i c_i · component_i`, with components
/// scaled by their standard deviation so that the coefficients have unit variance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PcaModel {
    /// `[2V·3]`, flattened vertices of both hands.
    pub mean: Vec<f32>,
    /// `[k, 2V·3]`, row-major.
    pub components: Vec<f32>,
    pub count: usize,
}

impl PcaModel {
    /// Fits `count` components to `meshes` (each the flattened `[2V·3]` vertices of both
    /// hands), through the eigen-decomposition of the S × S Gram matrix (S meshes ≪ 2V·3).
    pub fn fit(meshes: &[Vec<f32>], count: usize) -> Result<Self, ModelError> {
        let s = meshes.len();
        if s <= count {
            return Err(ModelError::PcaSamples { samples: s, components: count });
        }
        let d = meshes[0].len();
        if let Some(bad) = meshes.iter().position(|m| m.len() != d) {
            return Err(ModelError::PcaShape { index: bad, len: meshes[bad].len(), expected: d });
        }
        let mut mean = vec![0.0f64; d];
        for m in meshes {
            for (a, &x) in mean.iter_mut().zip(m) {
                *a += x as f64 / s as f64;
            }
        }
        let centred = faer::Mat::<f64>::from_fn(s, d, |i, j| meshes[i][j] as f64 - mean[j]);
        let gram = &centred * centred.transpose();
        let eig = gram
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| ModelError::Pca(format!("{e:?}")))?;
        let (u, lambda) = (eig.U(), eig.S().column_vector());
        let mut components = Vec::with_capacity(count * d);
        for r in 0..count {
            let e = s - 1 - r; // eigenvalues ascend
            let l = lambda[e].max(0.0);
            // Principal direction Xᵀu/√λ, scaled by the standard deviation √(λ/(S−1)).
            let scale = if l > 0.0 { 1.0 / ((s - 1) as f64).sqrt() } else { 0.0 };
            for j in 0..d {
                let dir: f64 = (0..s).map(|i| centred[(i, j)] * u[(i, e)]).sum();
                components.push((dir * scale) as f32);
            }
        }
        Ok(Self { mean: mean.into_iter().map(|x| x as f32).collect(), components, count })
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
    /// `mean`: `[2V·3]`, `components`: `[k, 2V·3]`, `coefficients`: `[B, k]` → `[B, 2V, 3]`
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
    pub backbone: ResNetDepth,
    pub template: TemplateConfig,
    /// Widths of the MLP's hidden layers (the paper's 1024, 512).
    pub hidden: Vec<usize>,
    /// PCA components (the paper's 200).
    pub components: usize,
}

impl Default for ParametricConfig {
    fn default() -> Self {
        Self {
            backbone: ResNetDepth::ResNet50,
            template: TemplateConfig::default(),
            hidden: vec![1024, 512],
            components: 200,
        }
    }
}

/// ResNet, max-pooled global feature, MLP to PCA coefficients, fixed PCA decoder.
#[derive(Module, Debug)]
pub struct Parametric {
    pub(crate) backbone: ResNet,
    mlp: Vec<Linear>,
    relu: Relu,
    mean: Tensor<1>,
    components: Tensor<2>,
}

impl Parametric {
    pub fn new(config: &ParametricConfig, templates: &TemplateSet, pca: &PcaModel, device: &Device) -> Result<Self, ModelError> {
        check_templates(&config.template, templates)?;
        let d = templates.hands.iter().map(|h| h.vertex_count() * 3).sum::<usize>();
        if pca.mean.len() != d || pca.count != config.components {
            return Err(ModelError::PcaShape { index: 0, len: pca.mean.len(), expected: d });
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
            backbone: ResNet::new(config.backbone, device),
            mlp,
            relu: Relu::new(),
            mean: Tensor::from_data(TensorData::new(pca.mean.clone(), [d]), device),
            components: Tensor::from_data(TensorData::new(pca.components.clone(), [pca.count, d]), device),
        })
    }

    pub fn backbone_params(&self) -> usize {
        parameter_count(&self.backbone)
    }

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
        PcaModel::decode(&self.mean, &self.components, x)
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
        let pca = PcaModel::fit(&meshes, 2).unwrap();
        let device = Device::default();
        let mean = Tensor::<1>::from_data(TensorData::new(pca.mean.clone(), [d]), &device);
        let comps = Tensor::<2>::from_data(TensorData::new(pca.components.clone(), [2, d]), &device);
        for m in &meshes {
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
        assert!(PcaModel::fit(&meshes[..2], 2).is_err());
    }
}
