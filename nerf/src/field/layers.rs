//! The field's layers, described once: each layer's name, width, the weight blocks it sums
//! (each with what it reads), its bias and activation, and whether it leaves the network.
//!
//! Everything that walks a field's layers derives its walk from [`FieldLayers::of`]: the
//! tensors and their order ([`crate::FieldConfig::layout`]) and their initialisation, the
//! dfdx forward ([`crate::field::forward`]), the fused training step ([`crate::train::fused_step`]), and
//! in the `experiments` crate the inference engine, the pruning scopes and structured
//! pruning. A change to the architecture is made here.
//!
//! A layer reading a concatenation `[a, b]` (the skip layer's `[h, gamma(x)]`, the view
//! layer's `[feature, gamma(d)]`) has one weight block per part; the block reading an
//! earlier layer comes first.

use crate::field::encoding::encoded_dim;
use crate::field::shape::FieldConfig;

/// What a weight block reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// The encoded sample position gamma(x).
    Position,
    /// The encoded view direction gamma(d).
    Direction,
    /// The output of an earlier layer: its index in [`FieldLayers::layers`].
    Layer(usize),
}

/// A layer's activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Relu,
    Sigmoid,
}

/// One weight block of a layer: `out x in_dim` weights on one input.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Block {
    /// The weight tensor's name, e.g. `pts.2.h.weight`.
    pub weight: String,
    pub input: Input,
    /// The input's width.
    pub in_dim: usize,
}

/// One layer: `act(sum over blocks of input W^T + bias)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layer {
    /// e.g. `pts.2`, `sigma`, `view`.
    pub name: String,
    /// Output width.
    pub out: usize,
    pub blocks: Vec<Block>,
    /// The bias tensor's name.
    pub bias: String,
    pub act: Activation,
    /// Whether the layer's output leaves the network (density, colour): such a layer's
    /// neurons are the field's outputs, never pruned away.
    pub head: bool,
}

/// A field's layers in forward order, and which of them give density and colour.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldLayers {
    pub layers: Vec<Layer>,
    /// Index of the density head (one output, ReLU).
    pub sigma: usize,
    /// Index of the colour head (three outputs, sigmoid).
    pub rgb: usize,
}

impl FieldLayers {
    /// The layers of a field of shape `cfg` (Mildenhall et al. 2020, nerf-pytorch): `depth`
    /// ReLU layers of `width` on gamma(x), the skip layer reading `[h, gamma(x)]`; a density
    /// head and a linear feature layer on the last; a view layer of `width / 2` on
    /// `[feature, gamma(d)]`; a sigmoid colour head.
    pub fn of(cfg: &FieldConfig) -> Self {
        let (w, dx, dd) = (cfg.width, encoded_dim(cfg.pos_freqs), encoded_dim(cfg.dir_freqs));
        let block = |weight: String, input: Input, in_dim: usize| Block { weight, input, in_dim };
        let layer = |name: &str, out: usize, blocks: Vec<Block>, act: Activation, head: bool| Layer {
            name: name.to_string(),
            out,
            blocks,
            bias: format!("{name}.bias"),
            act,
            head,
        };
        let mut layers = Vec::new();
        for i in 0..cfg.depth {
            let name = format!("pts.{i}");
            let blocks = if i == 0 {
                vec![block(format!("{name}.weight"), Input::Position, dx)]
            } else if Some(i) == cfg.skip {
                vec![
                    block(format!("{name}.h.weight"), Input::Layer(i - 1), w),
                    block(format!("{name}.x.weight"), Input::Position, dx),
                ]
            } else {
                vec![block(format!("{name}.weight"), Input::Layer(i - 1), w)]
            };
            layers.push(layer(&name, w, blocks, Activation::Relu, false));
        }
        let trunk = Input::Layer(cfg.depth - 1);
        let sigma = layers.len();
        layers.push(layer(
            "sigma",
            1,
            vec![block("sigma.weight".into(), trunk, w)],
            Activation::Relu,
            true,
        ));
        let feature = layers.len();
        layers.push(layer(
            "feature",
            w,
            vec![block("feature.weight".into(), trunk, w)],
            Activation::Identity,
            false,
        ));
        let view = layers.len();
        layers.push(layer(
            "view",
            w / 2,
            vec![
                block("view.h.weight".into(), Input::Layer(feature), w),
                block("view.d.weight".into(), Input::Direction, dd),
            ],
            Activation::Relu,
            false,
        ));
        let rgb = layers.len();
        layers.push(layer(
            "rgb",
            3,
            vec![block("rgb.weight".into(), Input::Layer(view), w / 2)],
            Activation::Sigmoid,
            true,
        ));
        Self { layers, sigma, rgb }
    }

    /// Every tensor in forward order, (name, shape): per layer its weight blocks (`out x
    /// in_dim`) in order, then its bias (`out`).
    pub fn tensors(&self) -> Vec<(String, Vec<usize>)> {
        let mut t = Vec::new();
        for l in &self.layers {
            for b in &l.blocks {
                t.push((b.weight.clone(), vec![l.out, b.in_dim]));
            }
            t.push((l.bias.clone(), vec![l.out]));
        }
        t
    }

    /// How many blocks of later layers read layer `i`'s output.
    pub fn readers(&self, i: usize) -> usize {
        self.layers
            .iter()
            .flat_map(|l| &l.blocks)
            .filter(|b| b.input == Input::Layer(i))
            .count()
    }

    /// The index of the layer named `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.layers.iter().position(|l| l.name == name)
    }
}

/// What a field's shape implies through its layers.
impl FieldConfig {
    /// Weight and bias tensors in forward order: (name, shape), as [`FieldLayers`] has them.
    pub fn layout(&self) -> Vec<(String, Vec<usize>)> {
        FieldLayers::of(self).tensors()
    }

    /// The field's layers ([`FieldLayers::of`]).
    pub fn layers(&self) -> FieldLayers {
        FieldLayers::of(self)
    }

    /// Multiply-adds of one evaluation of the field (dense).
    pub fn macs_per_sample(&self) -> usize {
        self.layout()
            .iter()
            .filter(|(n, _)| n.ends_with("weight"))
            .map(|(_, s)| s.iter().product::<usize>())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every input is an earlier layer of matching width; a block reading a layer comes
    /// first; the heads are where the indices say; every layer but the heads is read.
    #[test]
    fn every_shape_is_a_well_formed_chain() {
        for depth in 1..=9 {
            let skips = std::iter::once(None).chain((1..depth).map(Some));
            for skip in skips {
                let cfg = FieldConfig {
                    depth,
                    width: 32,
                    skip,
                    ..FieldConfig::default()
                };
                let f = FieldLayers::of(&cfg);
                assert_eq!(f.layers.len(), depth + 4);
                for (i, l) in f.layers.iter().enumerate() {
                    for (k, b) in l.blocks.iter().enumerate() {
                        if let Input::Layer(j) = b.input {
                            assert!(j < i, "{} reads a later layer", l.name);
                            assert_eq!(k, 0, "{}: the block on a layer comes first", l.name);
                            assert_eq!(b.in_dim, f.layers[j].out, "{}", b.weight);
                        }
                    }
                    assert_eq!(f.readers(i) == 0, l.head, "{}", l.name);
                }
                assert_eq!((f.layers[f.sigma].out, f.layers[f.rgb].out), (1, 3));
                assert_eq!(f.layers[f.rgb].act, Activation::Sigmoid);
                let split = f.layers.iter().filter(|l| l.blocks.len() == 2).count();
                assert_eq!(split, 1 + usize::from(skip.is_some()), "depth {depth} skip {skip:?}");
                assert_eq!(f.index("view"), Some(depth + 2));
            }
        }
    }
}
