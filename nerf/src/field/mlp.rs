//! The NeRF field: an MLP from encoded (position, direction) to (rgb, sigma), run by dfdx.
//!
//! Architecture (Mildenhall et al. 2020, nerf-pytorch): `depth` ReLU layers of `width` on
//! gamma(x) (63 inputs), with gamma(x) re-injected at layer `skip` (the peer's convention:
//! layer index `skip`, 0-based, reads `[gamma(x), h]`); a sigma head (ReLU), a linear feature
//! layer of `width`, a view layer of `width/2` on `[feature, gamma(d)]` (ReLU), and an rgb
//! head (sigmoid).
//!
//! Departure from nerf-pytorch, same function: a layer on a concatenation `[a, b]` is stored
//! as two weight tensors (`<layer>.x.weight` on gamma(x), `<layer>.h.weight` on h) and computed
//! as `a Wa^T + b Wb^T + bias`, which equals `[a, b] W^T + bias` for `W = [Wa | Wb]`.
//! Pruning treats the pair as one matrix (see the `experiments` crate's scopes).
//!
//! Widths are runtime values: the MLP uses dfdx tensors of dynamic shape `(usize, usize)`,
//! so any width and depth build (32, 64, 128, 256 are tested).

use dfdx::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::field::encoding::encoded_dim;
use crate::field::layers::Input;
use crate::field::params::ParamStore;
use crate::field::reference_layer::{dense, Node};
use crate::field::shape::FieldConfig;

/// A 2-D activation or weight tensor of dynamic shape.
pub type Mat<T = NoneTape> = Tensor<(usize, usize), f32, Cpu, T>;
/// A 1-D bias tensor of dynamic shape.
pub type Vector<T = NoneTape> = Tensor<(usize,), f32, Cpu, T>;

/// One field network: its shape and its parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    pub config: FieldConfig,
    pub params: ParamStore,
}

impl Field {
    /// A freshly initialised field (PyTorch's `nn.Linear` default init, seeded).
    pub fn new(config: FieldConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = ParamStore::default();
        // PyTorch's bound 1 / sqrt(fan_in), fan_in a layer's total input width (both parts
        // of a layer on a concatenation), for its weights and its bias, in layout order.
        for l in config.layers().layers {
            let fan_in: usize = l.blocks.iter().map(|b| b.in_dim).sum();
            let bound = 1.0 / (fan_in as f32).sqrt();
            for b in &l.blocks {
                params.push_uniform(b.weight.clone(), vec![l.out, b.in_dim], bound, &mut rng);
            }
            params.push_uniform(l.bias.clone(), vec![l.out], bound, &mut rng);
        }
        Ok(Self { config, params })
    }
}

/// The outputs of a field on a batch of samples.
pub struct FieldOut<T> {
    /// Density after ReLU, (n, 1).
    pub sigma: Node<T>,
    /// Colour after sigmoid, (n, 3).
    pub rgb: Node<T>,
}

/// Parameters as dfdx tensors, in [`FieldConfig::layout`] order (weights 2-D, biases 1-D).
pub enum DfTensor {
    W(Node),
    B(Node<NoneTape, (usize,)>),
}

/// Uploads a field's parameters into dfdx tensors.
pub fn to_tensors(dev: &Cpu, field: &Field) -> Vec<DfTensor> {
    field
        .params
        .params
        .iter()
        .map(|p| match p.shape.len() {
            2 => DfTensor::W(Node::new(dev, p.data.clone(), (p.shape[0], p.shape[1]))),
            _ => DfTensor::B(Node::new(dev, p.data.clone(), (p.shape[0],))),
        })
        .collect()
}

type WeightOrBias<T> = (Option<Node<T>>, Option<Node<T, (usize,)>>);

/// The tensors of [`to_tensors`], traced or not, consumed in order by [`forward`].
pub struct Weights<T> {
    items: std::vec::IntoIter<WeightOrBias<T>>,
}

impl<T: Tape<f32, Cpu>> Weights<T> {
    /// Wraps tensors, giving each a fresh tape of type `T` (an empty leaky tape when `T` is
    /// `OwnedTape`, so gradients reach every parameter).
    pub fn new(tensors: &[DfTensor]) -> Self {
        let items: Vec<_> = tensors
            .iter()
            .map(|t| match t {
                DfTensor::W(w) => (Some(w.retaped::<T>()), None),
                DfTensor::B(b) => (None, Some(b.retaped::<T>())),
            })
            .collect();
        Self {
            items: items.into_iter(),
        }
    }
    fn w(&mut self) -> Node<T> {
        self.items.next().and_then(|p| p.0).expect("layout: weight expected")
    }
    fn b(&mut self) -> Node<T, (usize,)> {
        self.items.next().and_then(|p| p.1).expect("layout: bias expected")
    }
}

/// Runs the field on a batch.
///
/// x: gamma(positions), (n, 63); d: gamma(directions), (n, 27); neither gets a gradient.
/// Tensors are consumed in [`FieldConfig::layout`] order. Each layer is one fused op
/// ([`crate::field::reference_layer::dense`]).
pub fn forward<T: Tape<f32, Cpu>>(cfg: &FieldConfig, mut p: Weights<T>, x: &Node, d: &Node) -> FieldOut<T> {
    let layers = cfg.layers();
    let mut readers: Vec<usize> = (0..layers.layers.len()).map(|i| layers.readers(i)).collect();
    let mut outs: Vec<Option<Node<T>>> = (0..layers.layers.len()).map(|_| None).collect();
    for (i, l) in layers.layers.iter().enumerate() {
        let (mut prev, mut extra) = (None, Vec::new());
        let mut ws = Vec::with_capacity(l.blocks.len());
        for b in &l.blocks {
            ws.push(p.w());
            match b.input {
                Input::Position => extra.push(x),
                Input::Direction => extra.push(d),
                Input::Layer(j) => {
                    // The last reader takes the traced output; earlier ones read it on a
                    // fresh tape (the leaky tape still carries their gradients back).
                    readers[j] -= 1;
                    let out = if readers[j] == 0 {
                        outs[j].take()
                    } else {
                        outs[j].as_ref().map(|o| o.with_empty_tape())
                    };
                    prev = Some(out.expect("layers read only earlier layers"));
                }
            }
        }
        outs[i] = Some(dense(prev, &extra, ws, p.b(), l.act));
    }
    FieldOut {
        sigma: outs[layers.sigma].take().expect("the density head ran"),
        rgb: outs[layers.rgb].take().expect("the colour head ran"),
    }
}

/// Evaluates a field without gradients. x: (n, 63) and d: (n, 27) row-major.
/// Returns (sigma (n), rgb (n, 3)).
pub fn eval(dev: &Cpu, cfg: &FieldConfig, tensors: &[DfTensor], x: Vec<f32>, d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
    let n = x.len() / encoded_dim(cfg.pos_freqs);
    let xt = Node::new(dev, x, (n, encoded_dim(cfg.pos_freqs)));
    let dt = Node::new(dev, d, (n, encoded_dim(cfg.dir_freqs)));
    let out = forward::<NoneTape>(cfg, Weights::new(tensors), &xt, &dt);
    (out.sigma.buf.as_slice().to_vec(), out.rgb.buf.as_slice().to_vec())
}

/// The dfdx CPU device the crate runs on.
///
/// dfdx's allocation cache stays off: with it on, step times alternated between 0.65 and
/// 1.2 s (8x64 field, 1024 rays); the binary instead keeps freed memory in the process
/// (`experiments::alloc`), which gave a steady 0.8 s.
pub fn device() -> Cpu {
    Cpu::default()
}
