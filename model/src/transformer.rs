//! METRO-style multi-layer transformer encoder with progressive dimensionality reduction.
//!
//! Each block (as in METRO's `METRO_Encoder`) embeds its input with a linear layer, adds a
//! learned position embedding per token, runs post-LN BERT layers (burn's
//! `TransformerEncoder` with `norm_first = false`, GELU, feed-forward 4 × hidden), and maps to
//! the next width with a linear head plus a linear residual of its input. Every weight starts
//! as METRO's does (its `BertPreTrainedModel.init_weights`): normal with standard deviation
//! 0.02. burn's defaults (a unit-normal position table, Kaiming-uniform linears) start the
//! position embedding of each token some fifty times the size of the image features it is
//! added to.

use burn::module::Param;
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::{Dropout, DropoutConfig, Embedding, EmbeddingConfig, Initializer, Linear, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// One block of the encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockConfig {
    /// Output width of the block (the next block's input).
    pub out: usize,
    /// Hidden width of its attention layers (must be a multiple of `heads`).
    pub hidden: usize,
    /// Attention heads of its layers.
    pub heads: usize,
    /// Post-LN BERT layers in the block.
    pub layers: usize,
}

/// The whole encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderConfig {
    /// The blocks in order; the last one's `out` is the encoder's output width.
    pub blocks: Vec<BlockConfig>,
    /// Dropout of embeddings, attention and feed-forward (BERT's 0.1).
    pub dropout: f64,
}

impl EncoderConfig {
    /// Blocks with hidden widths `hidden` and output widths `outs`, `layers` each.
    pub fn with_widths(hidden: &[usize], heads: &[usize], outs: &[usize], layers: usize) -> Self {
        Self {
            blocks: hidden.iter().zip(heads).zip(outs).map(|((&hidden, &heads), &out)| BlockConfig { out, hidden, heads, layers }).collect(),
            dropout: 0.1,
        }
    }
}

impl Default for EncoderConfig {
    /// The literal reading of the paper's table: 259 → 130 → 65 → 3 with hidden widths equal to
    /// each block's input width and 4 layers per block (the tokens come in 261 wide where the
    /// fusion adds its two image-position channels; the first embedding maps them to 259). The paper's "3 heads" divides none of
    /// 259, 130, 65, so each block takes the smallest head count ≥ 3 that divides its width.
    fn default() -> Self {
        Self::with_widths(&[259, 130, 65], &[7, 5, 5], &[130, 65, 3], 4)
    }
}

/// BERT's `initializer_range`, which METRO keeps.
const BERT_INIT: Initializer = Initializer::Normal { mean: 0.0, std: 0.02 };

/// One METRO block.
#[derive(Module, Debug)]
pub struct EncoderBlock {
    embedding: Linear,
    position: Embedding,
    dropout: Dropout,
    encoder: TransformerEncoder,
    head: Linear,
    residual: Linear,
}

impl EncoderBlock {
    /// # Shapes
    /// `[B, T, in]` → `[B, T, out]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, t, _] = x.dims();
        let pos = self.position.weight.val().slice(0..t).unsqueeze_dim(0);
        let h = self.dropout.forward(self.embedding.forward(x.clone()) + pos);
        let h = self.encoder.forward(TransformerEncoderInput::new(h));
        self.head.forward(h) + self.residual.forward(x)
    }
}

/// Errors in the encoder configuration.
#[derive(Debug, thiserror::Error)]
#[error("encoder block {block}: hidden width {hidden} is not a multiple of its {heads} heads")]
pub struct HeadsError {
    /// Index of the block in [`EncoderConfig::blocks`].
    pub block: usize,
    /// Its hidden width.
    pub hidden: usize,
    /// Its head count (0 is refused too).
    pub heads: usize,
}

/// The stack of blocks.
#[derive(Module, Debug)]
pub struct Encoder {
    blocks: Vec<EncoderBlock>,
}

impl Encoder {
    /// An encoder for `tokens` tokens of width `input`.
    pub fn new(config: &EncoderConfig, input: usize, tokens: usize, device: &Device) -> Result<Self, HeadsError> {
        let mut width = input;
        let mut blocks = Vec::new();
        for (i, b) in config.blocks.iter().enumerate() {
            if b.heads == 0 || b.hidden % b.heads != 0 {
                return Err(HeadsError { block: i, hidden: b.hidden, heads: b.heads });
            }
            blocks.push(EncoderBlock {
                embedding: bert_linear(width, b.hidden, device),
                position: EmbeddingConfig::new(tokens, b.hidden).with_initializer(BERT_INIT).init(device),
                dropout: DropoutConfig::new(config.dropout).init(),
                encoder: TransformerEncoderConfig::new(b.hidden, 4 * b.hidden, b.heads, b.layers)
                    .with_dropout(config.dropout)
                    .with_norm_first(false)
                    .with_initializer(BERT_INIT)
                    .init(device),
                head: bert_linear(b.hidden, b.out, device),
                residual: bert_linear(width, b.out, device),
            });
            width = b.out;
        }
        Ok(Self { blocks })
    }

    /// The same encoder with its last block's head and residual set to zero, so that it
    /// starts by outputting zeros (offsets from a base mesh). Their gradients are not zero, so
    /// the first step already moves them and the rest of the network learns through them.
    pub fn with_zero_output(mut self) -> Self {
        if let Some(last) = self.blocks.last_mut() {
            for linear in [&mut last.head, &mut last.residual] {
                *linear = zeroed(linear);
            }
        }
        self
    }

    /// # Shapes
    /// `[B, T, input]` → `[B, T, out of the last block]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.blocks.iter().fold(x, |x, b| b.forward(x))
    }

    /// The output of every block in turn (the last is [`Encoder::forward`]'s), to see what
    /// each passes on.
    pub fn forward_blocks(&self, x: Tensor<3>) -> Vec<Tensor<3>> {
        self.blocks
            .iter()
            .scan(x, |x, b| {
                *x = b.forward(x.clone());
                Some(x.clone())
            })
            .collect()
    }
}

/// A linear layer with BERT's initialisation: normal weights, zero bias. (burn's own layers
/// inside the transformer draw their biases from the same normal, which at 0.02 is as good as
/// zero.)
fn bert_linear(input: usize, output: usize, device: &Device) -> Linear {
    let linear = LinearConfig::new(input, output).with_initializer(BERT_INIT).init(device);
    Linear { bias: linear.bias.as_ref().map(|b| Param::from_tensor(Tensor::zeros(b.dims(), device))), ..linear }
}

/// A linear layer of the same shape with zero weights and bias.
pub(crate) fn zeroed(linear: &Linear) -> Linear {
    let device = linear.weight.device();
    Linear {
        weight: Param::from_tensor(Tensor::zeros(linear.weight.dims(), &device)),
        bias: linear.bias.as_ref().map(|b| Param::from_tensor(Tensor::zeros(b.dims(), &device))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reduces_width_block_by_block() {
        let device = Device::default();
        let cfg = EncoderConfig::with_widths(&[16, 8], &[2, 2], &[6, 3], 1);
        let enc = Encoder::new(&cfg, 10, 5, &device).unwrap();
        let x = Tensor::random([2, 5, 10], burn::tensor::Distribution::Default, &device);
        let y = enc.forward(x.clone());
        assert_eq!(y.dims(), [2, 5, 3]);
        let blocks = enc.forward_blocks(x);
        assert_eq!(blocks.iter().map(|b| b.dims()).collect::<Vec<_>>(), [[2, 5, 6], [2, 5, 3]]);
        assert_eq!(blocks[1].to_data(), y.to_data(), "the last block's output is the encoder's");
        let bad = EncoderConfig::with_widths(&[259], &[3], &[3], 1);
        assert!(Encoder::new(&bad, 10, 5, &device).unwrap_err().to_string().contains("259"));
    }
}
