//! Soft-attention fusion of multi-view volumetric features into K region features.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::interpolate::{Interpolate2d, Interpolate2dConfig, InterpolateMode};
use burn::nn::Relu;
use burn::prelude::*;
use burn::tensor::activation::softmax;
use serde::{Deserialize, Serialize};

use crate::norm::{Norm, NormKind};

/// Settings of the fusion block.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    /// C, the channel width of f' (and of the region features).
    pub channels: usize,
    /// Separate upsampling branches for f' and for the mask, as the paper's table lists layers
    /// 2–9 twice "performed in parallel" (literal reading, default); `false` computes the mask
    /// from f' itself and halves the block's parameters.
    pub separate_mask_branch: bool,
    /// Appends each region's attention-weighted image position in every view (u, v in
    /// [−1, 1], view after view) to its feature, `C + 2N` channels in all. Mᵀ f' alone is a
    /// weighted average over the image, blind to where the mask lies, and where a hand lies
    /// in the views is most of where it is relative to the headset: its depth is in the
    /// disparity between views, which a max over the views (as for the features) would lose.
    pub image_position: bool,
    /// N, the rig's camera count the image positions are laid out for; a dataset with
    /// another count is refused ([`crate::run::check_dataset_views`]).
    pub views: usize,
    /// Appends each region's point triangulated from its mask centres with the training
    /// split's rig ([`crate::triangulation`]), 3 more channels; needs `image_position`.
    /// Off in the paper.
    pub triangulate: bool,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self { channels: 256, separate_mask_branch: true, image_position: true, views: 2, triangulate: false }
    }
}

impl FusionConfig {
    /// Channels of each region feature.
    pub fn region_channels(&self) -> usize {
        self.channels + if self.image_position { 2 * self.views } else { 0 } + if self.triangulate { 3 } else { 0 }
    }
}

/// Bilinear ×2 upsampling (burn's `Linear` mode on a 2D input), 3×3 convolution (no padding, as the table's 14 → 12 says), batch
/// norm, ReLU.
#[derive(Module, Debug)]
pub struct UpBlock {
    up: Interpolate2d,
    conv: Conv2d,
    bn: Norm,
    relu: Relu,
}

impl UpBlock {
    fn new(cin: usize, cout: usize, norm: NormKind, device: &Device) -> Self {
        Self {
            up: Interpolate2dConfig::new().with_scale_factor(Some([2.0, 2.0])).with_mode(InterpolateMode::Linear).with_align_corners(false).init(),
            conv: Conv2dConfig::new([cin, cout], [3, 3]).init(device),
            bn: Norm::new(norm, cout, device),
            relu: Relu::new(),
        }
    }

    /// # Shapes
    /// `[B, C_in, H, W]` → `[B, C_out, 2H − 2, 2W − 2]`
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.relu.forward(self.bn.forward(self.conv.forward(self.up.forward(x))))
    }
}

/// Two up-blocks in sequence.
#[derive(Module, Debug)]
pub struct Branch {
    first: UpBlock,
    second: UpBlock,
}

impl Branch {
    fn new(cin: usize, c: usize, norm: NormKind, device: &Device) -> Self {
        Self { first: UpBlock::new(cin, c, norm, device), second: UpBlock::new(c, c, norm, device) }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.second.forward(self.first.forward(x))
    }
}

/// f' from two up-blocks, a mask M from K 1×1 filters and a spatial softmax, f'' = Mᵀ f' per
/// view, a max over the views, and (with the image position) each view's mask centre.
#[derive(Module, Debug)]
pub struct SoftAttentionFusion {
    features: Branch,
    mask_branch: Option<Branch>,
    mask: Conv2d,
    image_position: bool,
}

impl SoftAttentionFusion {
    /// The block over backbone feature maps of `in_channels` channels, with `clusters`
    /// attention masks (the region count: K, or 2K with regions per hand) and a `norm` layer
    /// after each up-block's convolution.
    pub fn new(config: &FusionConfig, in_channels: usize, clusters: usize, norm: NormKind, device: &Device) -> Self {
        let c = config.channels;
        Self {
            features: Branch::new(in_channels, c, norm, device),
            mask_branch: config.separate_mask_branch.then(|| Branch::new(in_channels, c, norm, device)),
            mask: Conv2dConfig::new([c, clusters], [1, 1]).init(device),
            image_position: config.image_position,
        }
    }

    /// Region features and the attention masks.
    ///
    /// # Shapes
    /// - `volumetric`: `[B·N, C_backbone, h, w]` (views of a sample consecutive)
    /// - returns region features `[B, R, C]` (`C + 2N` with the image position) and masks
    ///   `[B, N, R, H', W']`, R the fusion's region count (K, or 2K with regions per hand)
    pub fn forward(&self, volumetric: Tensor<4>, views: usize) -> (Tensor<3>, Tensor<5>) {
        let f = self.features.forward(volumetric.clone());
        let [bn, _, h, w] = f.dims();
        let m_in = match &self.mask_branch {
            Some(branch) => branch.forward(volumetric),
            None => f.clone(),
        };
        let logits = self.mask.forward(m_in); // [B·N, K, H', W']
        let k = logits.dims()[1];
        let mask = softmax(logits.reshape([bn, k, h * w]), 2); // spatial softmax per region
        let c = f.dims()[1];
        let f = f.reshape([bn, c, h * w]).swap_dims(1, 2); // [B·N, H'W', C]
        let per_view = mask.clone().matmul(f); // Mᵀ f' : [B·N, K, C]
        let b = bn / views;
        let regions = per_view.reshape([b, views, k, c]).max_dim(1).reshape([b, k, c]);
        let regions = if self.image_position {
            let grid = pixel_positions(h, w, &mask.device()).transpose(); // [H'W', 2]
            let centres = mask.clone().reshape([bn * k, h * w]).matmul(grid); // [B·N·K, 2]
            let centres = centres.reshape([b, views, k, 2]).swap_dims(1, 2).reshape([b, k, 2 * views]);
            Tensor::cat(vec![regions, centres], 2)
        } else {
            regions
        };
        (regions, mask.reshape([b, views, k, h, w]))
    }
}

/// The centre of every cell of an `h × w` map, u along the width and v along the height,
/// both in [−1, 1].
///
/// # Shapes
/// returns `[2, h·w]` (row-major cells)
pub(crate) fn pixel_positions(h: usize, w: usize, device: &Device) -> Tensor<2> {
    let centre = |i: usize, n: usize| (2 * i + 1) as f32 / n as f32 - 1.0;
    let u = (0..h).flat_map(|_| (0..w).map(|x| centre(x, w)));
    let v = (0..h).flat_map(|y| (0..w).map(move |_| centre(y, h)));
    let grid: Vec<f32> = u.chain(v).collect();
    Tensor::<2>::from_data(TensorData::new(grid, [2, h * w]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_and_literal_parameter_count() {
        let device = Device::default();
        let fusion = SoftAttentionFusion::new(&FusionConfig::default(), 2048, 7, NormKind::Batch, &device);
        // Two branches of (3×3 2048→256 + BN, 3×3 256→256 + BN) and a 1×1 256→7.
        assert_eq!(crate::summary::parameter_count(&fusion), 10_621_703);
        let small = SoftAttentionFusion::new(
            &FusionConfig { channels: 8, separate_mask_branch: false, image_position: true, views: 2, triangulate: false },
            16,
            3,
            NormKind::Group,
            &device,
        );
        let (regions, mask) = small.forward(Tensor::random([4, 16, 7, 7], burn::tensor::Distribution::Default, &device), 2);
        assert_eq!(regions.dims(), [2, 3, 8 + 2 * 2], "C features and the image position in each view");
        assert_eq!(mask.dims(), [2, 2, 3, 22, 22]);
        let mask = mask.reshape([2, 2, 3, 22 * 22]);
        let sums = mask.clone().sum_dim(3).into_data().try_into_vec::<f32>().unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-4), "spatial softmax sums to one");
        // The position channels are each view's mask centre of mass, view after view: computed
        // here cell by cell from the masks.
        let mask = mask.into_data().try_into_vec::<f32>().unwrap(); // [B, N, K, H'W']
        let centre = |i: usize| (2 * i + 1) as f32 / 22.0 - 1.0;
        let got = regions.slice([0..2, 0..3, 8..12]).into_data().try_into_vec::<f32>().unwrap();
        for (b, view, region) in (0..2).flat_map(|b| (0..2).flat_map(move |n| (0..3).map(move |r| (b, n, r)))) {
            let m = &mask[((b * 2 + view) * 3 + region) * 484..][..484];
            let u: f32 = m.iter().enumerate().map(|(i, p)| p * centre(i % 22)).sum();
            let v: f32 = m.iter().enumerate().map(|(i, p)| p * centre(i / 22)).sum();
            let at = (b * 3 + region) * 4 + 2 * view;
            assert!(
                (got[at] - u).abs() < 1e-5 && (got[at + 1] - v).abs() < 1e-5,
                "sample {b} view {view} region {region}: {:?} vs {u}, {v}",
                &got[at..at + 2]
            );
        }
    }
}
