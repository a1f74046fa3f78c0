//! The spectral graph decoder: fully connected upsampling along the vertex axis, each step
//! followed by spectral filtering on that level's graph, with F = 3 kept throughout.

use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::template::{interpolation_weights, FilterOperator, HandTemplate, Level, SpectralFilter};

/// Applies an `n × n` operator to every channel of every sample.
///
/// # Shapes
/// `op`: `[n, n]`, `x`: `[B, n, F]` → `[B, n, F]`
fn apply_operator(op: &Tensor<2>, x: Tensor<3>) -> Tensor<3> {
    let [b, n, f] = x.dims();
    // One large matmul instead of B small ones: [n, n] × [n, B·F].
    let flat = x.swap_dims(0, 1).reshape([n, b * f]);
    op.clone().matmul(flat).reshape([n, b, f]).swap_dims(0, 1)
}

/// Chebyshev spectral convolution y = Σ_k T_k(L̃) x W_k + b (Defferrard et al. 2016), computed
/// by the recurrence T_0 x = x, T_1 x = L̃ x, T_k x = 2 L̃ T_{k−1} x − T_{k−2} x.
#[derive(Module, Debug)]
pub struct ChebyshevConv {
    /// `[order, F_in, F_out]`
    pub weight: Param<Tensor<3>>,
    /// `[F_out]`
    pub bias: Param<Tensor<1>>,
    /// The rescaled Laplacian L̃ `[n, n]` (a constant, rebuilt from the templates).
    laplacian: Tensor<2>,
}

impl ChebyshevConv {
    /// Starts as the identity (W_0 = I, other terms 0), so that an untrained decoder equals
    /// plain FC upsampling and training decides how much smoothing helps.
    pub fn new(laplacian: Tensor<2>, order: usize, features: usize) -> Self {
        let device = laplacian.device();
        let eye = Tensor::<2>::eye(features, &device).unsqueeze_dim::<3>(0);
        let weight = if order > 1 { Tensor::cat(vec![eye, Tensor::zeros([order - 1, features, features], &device)], 0) } else { eye };
        Self { weight: Param::from_tensor(weight), bias: Param::from_tensor(Tensor::zeros([features], &device)), laplacian }
    }

    /// # Shapes
    /// `[B, n, F_in]` → `[B, n, F_out]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, n, fin] = x.dims();
        let [order, _, fout] = self.weight.dims();
        let w = self.weight.val();
        let mix = |t: Tensor<3>, k: usize| {
            let wk = w.clone().slice(k..k + 1).reshape([fin, fout]);
            t.reshape([b * n, fin]).matmul(wk).reshape([b, n, fout])
        };
        let mut out = mix(x.clone(), 0);
        let (mut prev, mut cur) = (x.clone(), x);
        for k in 1..order {
            let next = if k == 1 {
                apply_operator(&self.laplacian, cur.clone())
            } else {
                apply_operator(&self.laplacian, cur.clone()).mul_scalar(2.0) - prev
            };
            out = out + mix(next.clone(), k);
            prev = cur;
            cur = next;
        }
        out + self.bias.val().reshape([1, 1, fout])
    }
}

/// The filter after one upsampling step.
#[derive(Module, Debug)]
pub enum LevelFilter {
    /// A learnable Chebyshev polynomial of the level's rescaled Laplacian
    /// ([`SpectralFilter::Chebyshev`]).
    Chebyshev(ChebyshevConv),
    /// Fixed U g(Λ) Uᵀ `[n, n]`.
    Fixed(Tensor<2>),
}

impl LevelFilter {
    /// The filter of `level`; `None` where the level filters nothing.
    fn new(level: &Level, filter: &SpectralFilter, features: usize, device: &Device) -> Option<Self> {
        let n = level.size();
        match (&level.operator, filter) {
            (FilterOperator::Chebyshev { .. }, SpectralFilter::Chebyshev { order }) => {
                let l = level.rescaled_laplacian().expect("Chebyshev level has a Laplacian");
                Some(LevelFilter::Chebyshev(ChebyshevConv::new(Tensor::from_data(TensorData::new(l, [n, n]), device), *order, features)))
            }
            (FilterOperator::Dense { matrix }, _) => Some(LevelFilter::Fixed(Tensor::from_data(TensorData::new(matrix.clone(), [n, n]), device))),
            _ => None,
        }
    }

    /// # Shapes
    /// `[B, n, F]` → `[B, n, F]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        match self {
            LevelFilter::Chebyshev(conv) => conv.forward(x),
            LevelFilter::Fixed(op) => apply_operator(op, x),
        }
    }
}

/// Linear map along the vertex axis.
#[derive(Module, Debug)]
pub struct VertexLinear {
    linear: Linear,
}

impl VertexLinear {
    /// Random weights (burn's default) and zero bias, for vertex sets without template
    /// points.
    pub fn new(from: usize, to: usize, device: &Device) -> Self {
        let mut linear = LinearConfig::new(from, to).init(device);
        linear.bias = Some(Param::from_tensor(Tensor::zeros([to], device)));
        Self { linear }
    }

    /// Starts as the interpolation from template points `from` to `to` (its bias, trained,
    /// starts at zero).
    pub fn interpolating(from: &[[f32; 3]], to: &[[f32; 3]], device: &Device) -> Self {
        let (n_in, n_out) = (from.len(), to.len());
        let mut weight = vec![0f32; n_in * n_out];
        for (t, sources) in interpolation_weights(from, to).iter().enumerate() {
            for &(s, w) in sources {
                weight[s as usize * n_out + t] = w;
            }
        }
        let mut linear = LinearConfig::new(n_in, n_out).init(device);
        linear.weight = Param::from_tensor(Tensor::from_data(TensorData::new(weight, [n_in, n_out]), device));
        linear.bias = Some(Param::from_tensor(Tensor::zeros([n_out], device)));
        Self { linear }
    }

    /// # Shapes
    /// `[B, n_in, F]` → `[B, n_out, F]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.linear.forward(x.swap_dims(1, 2)).swap_dims(1, 2)
    }
}

/// The decoder of one hand: V' → level sizes → V.
#[derive(Module, Debug)]
pub struct SpectralDecoder {
    upsample: Vec<VertexLinear>,
    filters: Vec<Option<LevelFilter>>,
    output: VertexLinear,
}

impl SpectralDecoder {
    /// The decoder for `hand`'s template hierarchy with feature width `features` (F = 3).
    /// Each FC layer starts as the interpolation from its level's template points to the
    /// next's and each filter as the identity, so the untrained decoder up-samples its
    /// coarse input smoothly (a coarse displacement field becomes the same field on the full
    /// mesh) and training learns corrections, not the mesh structure itself.
    pub fn new(hand: &HandTemplate, filter: &SpectralFilter, features: usize, device: &Device) -> Self {
        let stages = hand.stage_positions();
        let mut upsample: Vec<VertexLinear> = stages.windows(2).map(|pair| VertexLinear::interpolating(&pair[0], &pair[1], device)).collect();
        let output = upsample.pop().expect("the token template and the full mesh are stages");
        let filters = hand.levels.iter().map(|level| LevelFilter::new(level, filter, features, device)).collect();
        Self { upsample, filters, output }
    }

    /// # Shapes
    /// `[B, V', F]` → `[B, V, F]`
    pub fn forward(&self, coarse: Tensor<3>) -> Tensor<3> {
        let x = self.upsample.iter().zip(&self.filters).fold(coarse, |x, (up, f)| {
            let x = up.forward(x);
            match f {
                Some(f) => f.forward(x),
                None => x,
            }
        });
        self.output.forward(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::template::testmesh::grid;
    use crate::template::Graph;
    use faer::Side;

    /// T_k(x) by the recurrence on scalars.
    fn chebyshev(k: usize, x: f64) -> f64 {
        let (mut a, mut b) = (1.0, x);
        match k {
            0 => 1.0,
            _ => {
                for _ in 1..k {
                    (a, b) = (b, 2.0 * x * b - a);
                }
                b
            }
        }
    }

    #[test]
    fn chebyshev_filter_equals_dense_spectral_reference() {
        let device = Device::default();
        let graph = Graph::from_mesh(&grid(6, 4)).unwrap();
        let n = graph.size;
        let lambda_max = graph.lambda_max().unwrap();
        let level = Level { graph: graph.clone(), assignment: (0..n as u32).collect(), operator: FilterOperator::Chebyshev { lambda_max } };
        let (order, f) = (3, 2);
        let l = level.rescaled_laplacian().unwrap();
        let mut conv = ChebyshevConv::new(Tensor::from_data(TensorData::new(l, [n, n]), &device), order, f);
        let w: Vec<f32> = (0..order * f * f).map(|i| ((i * 7 % 5) as f32 - 2.0) * 0.3).collect();
        conv.weight = Param::from_tensor(Tensor::from_data(TensorData::new(w.clone(), [order, f, f]), &device));
        conv.bias = Param::from_tensor(Tensor::from_data(TensorData::new(vec![0.5f32, -0.25], [f]), &device));
        let x: Vec<f32> = (0..n * f).map(|i| ((i as f32) * 0.37).sin()).collect();
        let y = conv.forward(Tensor::from_data(TensorData::new(x.clone(), [1, n, f]), &device));
        let y = y.into_data().try_into_vec::<f32>().unwrap();

        // Reference: Σ_k U T_k(Λ̃) Uᵀ x W_k + b with Λ̃ = 2Λ/λ_max − 1.
        let eig = graph.laplacian().self_adjoint_eigen(Side::Lower).unwrap();
        let (u, s) = (eig.U(), eig.S().column_vector());
        for i in 0..n {
            for o in 0..f {
                let mut acc = [0.5f64, -0.25][o];
                for k in 0..order {
                    for c in 0..f {
                        // (U g_k(Λ) Uᵀ x)_{i,c}
                        let mut filtered = 0.0;
                        for e in 0..n {
                            let g = chebyshev(k, 2.0 * s[e] / lambda_max - 1.0);
                            let proj: f64 = (0..n).map(|j| u[(j, e)] * x[j * f + c] as f64).sum();
                            filtered += u[(i, e)] * g * proj;
                        }
                        acc += filtered * w[k * f * f + c * f + o] as f64;
                    }
                }
                let got = y[i * f + o] as f64;
                assert!((got - acc).abs() < 1e-4, "vertex {i} channel {o}: {got} vs {acc}");
            }
        }
    }

    #[test]
    fn fixed_filter_applies_its_matrix_per_channel() {
        let device = Device::default();
        let op = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 1.0, 1.0, 0.0], [2, 2]), &device);
        let x = Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], [2, 2, 2]), &device);
        let y = apply_operator(&op, x).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(y, vec![3.0, 4.0, 1.0, 2.0, 7.0, 8.0, 5.0, 6.0]);
    }
}
