//! Parameter counts per part, next to the paper's totals, with why they differ.

use burn::module::{ModuleVisitor, Param};
use burn::prelude::*;
use serde::Serialize;

use crate::model::{HandNet, ModelConfig};

/// Counts parameters as torchvision and the paper do: burn's `num_params` also counts the
/// batch-norm running mean and variance, which are buffers, not parameters.
#[derive(Default)]
struct ParamCounter {
    path: Vec<String>,
    count: usize,
}

impl ModuleVisitor for ParamCounter {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let buffer = self.path.last().is_some_and(|n| n == "running_mean" || n == "running_var");
        if !buffer {
            self.count += param.lazy_shape().num_elements();
        }
    }
}

/// Learnable parameters of a module (batch-norm running statistics excluded).
pub fn parameter_count<M: Module>(module: &M) -> usize {
    let mut counter = ParamCounter::default();
    module.visit(&mut counter);
    counter.count
}

/// Parameters of one part of a network.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Part {
    /// What the part is (`backbone`, `decoder left`, …).
    pub name: String,
    /// Its learnable parameters ([`parameter_count`]).
    pub params: usize,
}

/// Parameter counts of a built network.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The network, as the `architecture` tag of [`ModelConfig`] names it.
    pub architecture: &'static str,
    /// Parameters part by part.
    pub parts: Vec<Part>,
    /// The sum over the parts.
    pub total: usize,
    /// The paper's total (Table "main_syn"), in parameters.
    pub paper_total: usize,
    /// Why the totals differ.
    pub note: &'static str,
}

/// ResNet-50 in the paper: 23.5M (torchvision's trunk without pooling and classifier has
/// 23,508,032).
pub const PAPER_RESNET50: usize = 23_500_000;

impl Summary {
    /// Counts `net`'s parameters part by part.
    pub fn of(net: &HandNet, config: &ModelConfig) -> Self {
        let part = |name: &str, params: usize| Part { name: name.to_string(), params };
        let (architecture, parts, paper_total, note) = match net {
            HandNet::SpectralGraphormer(m) => {
                let mut parts = vec![
                    part("backbone", parameter_count(&m.backbone)),
                    part("soft-attention fusion", parameter_count(&m.fusion)),
                    part("transformer encoder", parameter_count(&m.encoder)),
                ];
                let names: &[&str] = if m.decoders.len() == 1 { &["decoder (shared)"] } else { &["decoder left", "decoder right"] };
                parts.extend(m.decoders.iter().zip(names).map(|(d, n)| part(n, parameter_count(d))));
                let shared = matches!(config, ModelConfig::SpectralGraphormer(c) if c.shared_decoder);
                let note = if shared {
                    "paper-totals layout: one decoder shared by both hands and transformer hidden \
                     384/192/96 with 3 heads lands near 58.3M; nothing in the paper confirms it"
                } else {
                    "literal reading (two fusion branches, one decoder per hand with vertex-axis FC \
                     402→617→1234→2468→4023) already exceeds 58.3M without the transformer: \
                     backbone + fusion + decoders = 62.1M; the paper must share or shrink a part"
                };
                ("spectral_graphormer", parts, 58_300_000, note)
            }
            HandNet::Metro(m) => (
                "metro",
                vec![
                    part("backbone", m.backbone_params()),
                    part("transformer + xyz head", m.encoder_params()),
                    part("FC upsampling", m.upsample_params()),
                ],
                116_100_000,
                "METRO's hand setting (hidden 1024/256/64) with 804 tokens of 2051 and FC \
                 upsampling 804→1624→4023→8046 read literally; the paper's 116.1M implies a \
                 smaller upsampling or encoder that the text does not give",
            ),
            HandNet::Parametric(m) => (
                "parametric",
                vec![part("backbone", m.backbone_params()), part("MLP head", m.head_params())],
                40_900_000,
                "ResNet-50 and FC 2048→1024→512→200 give 26.2M; the paper's 40.9M is \
                 unexplained (the fixed PCA basis is not a parameter)",
            ),
        };
        let total = parts.iter().map(|p| p.params).sum();
        Self { architecture, parts, total, paper_total, note }
    }

    /// Human-readable table.
    pub fn render(&self) -> String {
        let m = |p: usize| format!("{:>8.2}M", p as f64 / 1e6);
        let mut s = format!("{}\n", self.architecture);
        for p in &self.parts {
            s += &format!("  {:<28}{}\n", p.name, m(p.params));
        }
        s += &format!("  {:<28}{}   (paper {})\n", "total", m(self.total), m(self.paper_total).trim());
        s += &format!("  note: {}\n", self.note);
        s
    }
}
