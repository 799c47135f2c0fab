//! Where each tensor of a field sits in its parameter store, read off the field's layer
//! description and checked to be the chain the fused pass computes.

use crate::field::layers::{Input, Layer};
use crate::field::Field;

/// Where each of a field's tensors sits in its [`crate::ParamStore`] (layout order).
#[derive(Clone, Debug)]
pub(super) struct Slots {
    /// Per trunk layer: weight on its main input (gamma(x) for layer 0, else h), weight on
    /// gamma(x) at the skip layer, bias.
    pub(super) trunk: Vec<(usize, Option<usize>, usize)>,
    pub(super) sigma: (usize, usize),
    pub(super) feature: (usize, usize),
    pub(super) view_h: usize,
    pub(super) view_d: usize,
    pub(super) view_b: usize,
    pub(super) rgb: (usize, usize),
}

impl Slots {
    /// The slots of `field`'s layers ([`crate::FieldLayers`]), checked to be the chain this
    /// pass computes: a trunk whose first layer reads gamma(x) and each later one the layer
    /// before (and gamma(x) at most once more); density and feature on the trunk's last;
    /// view on [feature, gamma(d)]; rgb on view.
    pub(super) fn of(field: &Field) -> Self {
        let at = |name: &str| -> usize {
            field
                .params
                .params
                .iter()
                .position(|p| p.name == name)
                .unwrap_or_else(|| panic!("field has no tensor {name}"))
        };
        let f = field.config.layers();
        let depth = field.config.depth;
        let layer = |name: &str, inputs: &[Input]| -> &Layer {
            let l = &f.layers[f.index(name).unwrap_or_else(|| panic!("field has no layer {name}"))];
            let got: Vec<Input> = l.blocks.iter().map(|b| b.input).collect();
            assert_eq!(got, inputs, "the fused pass computes another {name} layer");
            l
        };
        let trunk = f.layers[..depth]
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let main = if i == 0 { Input::Position } else { Input::Layer(i - 1) };
                assert_eq!(l.blocks[0].input, main, "trunk layer {i} reads another input");
                let x = l.blocks.get(1).map(|b| {
                    assert_eq!(b.input, Input::Position, "trunk layer {i}'s second input");
                    at(&b.weight)
                });
                (at(&l.blocks[0].weight), x, at(&l.bias))
            })
            .collect();
        let trunk_out = Input::Layer(depth - 1);
        let pair = |l: &Layer| (at(&l.blocks[0].weight), at(&l.bias));
        let sigma = layer("sigma", &[trunk_out]);
        let feature = layer("feature", &[trunk_out]);
        let view = layer("view", &[Input::Layer(depth + 1), Input::Direction]);
        let rgb = layer("rgb", &[Input::Layer(depth + 2)]);
        Self {
            trunk,
            sigma: pair(sigma),
            feature: pair(feature),
            view_h: at(&view.blocks[0].weight),
            view_d: at(&view.blocks[1].weight),
            view_b: at(&view.bias),
            rgb: pair(rgb),
        }
    }
}
