//! ResNet backbones (18/34 with basic blocks, 50 with bottlenecks), without the global pooling
//! and the classifier: the network needs the volumetric features before pooling.
//!
//! burn has no ResNet of its own; this follows torchvision's layout (v1.5: the stride of a
//! bottleneck sits on its 3×3 convolution) and its parameter names (`conv1`, `bn1`,
//! `layer1.0.conv1`, …, `downsample.conv`/`downsample.bn` for torchvision's `downsample.0/1`),
//! so that a torchvision checkpoint maps onto it key by key.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{PaddingConfig2d, Relu};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::norm::{Norm, NormKind};

/// Which ResNet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ResNetDepth {
    /// Basic blocks [2, 2, 2, 2], 512 output channels.
    ResNet18,
    /// Basic blocks [3, 4, 6, 3], 512 output channels.
    ResNet34,
    /// Bottleneck blocks [3, 4, 6, 3], 2048 output channels (the paper's backbone).
    ResNet50,
}

impl ResNetDepth {
    fn blocks(self) -> [usize; 4] {
        match self {
            ResNetDepth::ResNet18 => [2, 2, 2, 2],
            ResNetDepth::ResNet34 | ResNetDepth::ResNet50 => [3, 4, 6, 3],
        }
    }

    fn bottleneck(self) -> bool {
        self == ResNetDepth::ResNet50
    }

    /// Channels of the output feature map (512 for basic blocks, 2048 for bottlenecks).
    pub fn out_channels(self) -> usize {
        if self.bottleneck() {
            2048
        } else {
            512
        }
    }
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, dilation: usize, device: &Device) -> Conv2d {
    let p = dilation * (k / 2);
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_dilation([dilation, dilation])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(false)
        .init(device)
}

/// The 1×1 strided projection of a block's shortcut.
#[derive(Module, Debug)]
pub struct Downsample {
    conv: Conv2d,
    bn: Norm,
}

/// A residual block: basic (two 3×3) or bottleneck (1×1, 3×3, 1×1 with expansion 4).
#[derive(Module, Debug)]
pub struct Block {
    conv1: Conv2d,
    bn1: Norm,
    conv2: Conv2d,
    bn2: Norm,
    conv3: Option<Conv2d>,
    bn3: Option<Norm>,
    downsample: Option<Downsample>,
    relu: Relu,
}

impl Block {
    /// `dilation` spaces the taps of the block's 3×3 convolutions (1: ordinary).
    fn new(cin: usize, width: usize, stride: usize, dilation: usize, bottleneck: bool, norm: NormKind, device: &Device) -> Self {
        let cout = if bottleneck { width * 4 } else { width };
        let downsample = (stride != 1 || cin != cout).then(|| Downsample {
            conv: Conv2dConfig::new([cin, cout], [1, 1]).with_stride([stride, stride]).with_bias(false).init(device),
            bn: Norm::new(norm, cout, device),
        });
        let (conv1, conv2, conv3) = if bottleneck {
            (conv(cin, width, 1, 1, 1, device), conv(width, width, 3, stride, dilation, device), Some(conv(width, cout, 1, 1, 1, device)))
        } else {
            (conv(cin, width, 3, stride, dilation, device), conv(width, width, 3, 1, dilation, device), None)
        };
        Self {
            conv1,
            bn1: Norm::new(norm, width, device),
            conv2,
            bn2: Norm::new(norm, width, device),
            bn3: conv3.as_ref().map(|_| Norm::new(norm, cout, device)),
            conv3,
            downsample,
            relu: Relu::new(),
        }
    }

    /// # Shapes
    /// `[B, C_in, H, W]` → `[B, C_out, H / stride, W / stride]`
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let shortcut = match &self.downsample {
            Some(d) => d.bn.forward(d.conv.forward(x.clone())),
            None => x.clone(),
        };
        let mut y = self.relu.forward(self.bn1.forward(self.conv1.forward(x)));
        y = self.bn2.forward(self.conv2.forward(y));
        if let (Some(c3), Some(b3)) = (&self.conv3, &self.bn3) {
            y = b3.forward(c3.forward(self.relu.forward(y)));
        }
        self.relu.forward(y + shortcut)
    }
}

/// A ResNet trunk (stem and four stages) without pooling and classifier.
#[derive(Module, Debug)]
pub struct ResNet {
    conv1: Conv2d,
    bn1: Norm,
    relu: Relu,
    maxpool: MaxPool2d,
    layer1: Vec<Block>,
    layer2: Vec<Block>,
    layer3: Vec<Block>,
    layer4: Vec<Block>,
}

impl ResNet {
    /// A randomly initialised trunk of `depth` with a `norm` layer after every convolution
    /// (ImageNet weights load with [`crate::pretrained::load_torchvision`]). `dilate_last_stage`
    /// gives the last stage stride 1 and dilation 2 instead of stride 2 (torchvision's
    /// `replace_stride_with_dilation` for that stage, DeepLab's output stride 16): the same
    /// weights, a feature map twice as fine, the last stage four times the work.
    pub fn new(depth: ResNetDepth, norm: NormKind, dilate_last_stage: bool, device: &Device) -> Self {
        let bottleneck = depth.bottleneck();
        let expansion = if bottleneck { 4 } else { 1 };
        let mut cin = 64;
        // As torchvision: a dilated stage's first block keeps the previous dilation (1).
        let mut stage = |width: usize, count: usize, stride: usize, dilation: usize| -> Vec<Block> {
            (0..count)
                .map(|i| {
                    let (stride, dilation) = if i == 0 { (stride, 1) } else { (1, dilation) };
                    let b = Block::new(cin, width, stride, dilation, bottleneck, norm, device);
                    cin = width * expansion;
                    b
                })
                .collect()
        };
        let [n1, n2, n3, n4] = depth.blocks();
        let (layer1, layer2, layer3) = (stage(64, n1, 1, 1), stage(128, n2, 2, 1), stage(256, n3, 2, 1));
        let layer4 = if dilate_last_stage { stage(512, n4, 1, 2) } else { stage(512, n4, 2, 1) };
        Self {
            conv1: conv(3, 64, 7, 2, 1, device),
            bn1: Norm::new(norm, 64, device),
            relu: Relu::new(),
            maxpool: MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init(),
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }

    /// # Shapes
    /// `[B, 3, H, W]` → `[B, C, H / 32, W / 32]` (C = 512 or 2048; `H / 16, W / 16` with the
    /// last stage dilated)
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = self.maxpool.forward(self.relu.forward(self.bn1.forward(self.conv1.forward(images))));
        for block in self.layer1.iter().chain(&self.layer2).chain(&self.layer3).chain(&self.layer4) {
            x = block.forward(x);
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::parameter_count;

    #[test]
    fn resnet50_trunk_has_torchvision_parameter_count() {
        let device = Device::flex();
        // torchvision resnet50 without fc: 25,557,032 − (2048·1000 + 1000).
        assert_eq!(parameter_count(&ResNet::new(ResNetDepth::ResNet50, NormKind::Batch, false, &device)), 23_508_032);
        // torchvision resnet18 without fc: 11,689,512 − 513,000.
        assert_eq!(parameter_count(&ResNet::new(ResNetDepth::ResNet18, NormKind::Batch, false, &device)), 11_176_512);
    }

    #[test]
    fn feature_map_is_a_32nd_of_the_input() {
        let device = Device::flex();
        let net = ResNet::new(ResNetDepth::ResNet18, NormKind::Batch, false, &device);
        let out = net.forward(Tensor::zeros([2, 3, 64, 64], &device));
        assert_eq!(out.dims(), [2, 512, 2, 2]);
    }

    #[test]
    fn a_dilated_last_stage_halves_the_stride_with_the_same_parameters() {
        let device = Device::flex();
        for depth in [ResNetDepth::ResNet18, ResNetDepth::ResNet50] {
            let plain = ResNet::new(depth, NormKind::Batch, false, &device);
            let dilated = ResNet::new(depth, NormKind::Batch, true, &device);
            assert_eq!(parameter_count(&dilated), parameter_count(&plain));
            let out = dilated.forward(Tensor::zeros([1, 3, 128, 96], &device));
            assert_eq!(out.dims(), [1, depth.out_channels(), 8, 6]);
        }
    }
}
