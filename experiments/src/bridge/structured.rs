//! Structured (neuron) pruning of NeRF fields, beyond the paper: the field described as a
//! `prune::Structure`, neurons removed by L2 norm (held at zero by masks while retraining),
//! and the smaller dense field the inference engine runs.

use nerf::field::layers::Input;
use nerf::{field::encoding::encoded_dim, Field, FieldConfig};
use prune::{Block, Layer, MaskSet, NamedTensor, NeuronMask, PruneError, Source, Structure};

use crate::bridge::pruning::{apply_masks, tensors};

/// The field's layers ([`nerf::FieldLayers`]) as `prune` sees them: each block's tensor and
/// what it reads (gamma(x) as input `x`, gamma(d) as `d`, or an earlier layer by name); the
/// heads (sigma and rgb: their neurons leave the network) are never pruned.
pub fn field_structure(cfg: &FieldConfig) -> Structure {
    let f = cfg.layers();
    let (dx, dd) = (encoded_dim(cfg.pos_freqs), encoded_dim(cfg.dir_freqs));
    let layers = f
        .layers
        .iter()
        .map(|l| Layer {
            name: l.name.clone(),
            out: l.out,
            blocks: l
                .blocks
                .iter()
                .map(|b| Block {
                    tensor: b.weight.clone(),
                    source: match b.input {
                        Input::Position => Source::Input {
                            name: "x".into(),
                            width: dx,
                        },
                        Input::Direction => Source::Input {
                            name: "d".into(),
                            width: dd,
                        },
                        Input::Layer(j) => Source::Layer(f.layers[j].name.clone()),
                    },
                })
                .collect(),
            bias: Some(l.bias.clone()),
            prunable: !l.head,
        })
        .collect();
    Structure { layers }
}

/// Removes the `sparsity` fraction of lowest-norm neurons of every prunable layer: zeroes
/// their rows, biases and the columns that read them, and adds the masks that hold them
/// at zero to `masks`.
pub fn prune_neurons(field: &mut Field, sparsity: f64, masks: &mut MaskSet) -> Result<(), PruneError> {
    let st = field_structure(&field.config);
    let views = tensors(field);
    let keep = st.select(&views, sparsity)?;
    let set = st.mask_set(&views, &keep)?;
    for (name, m) in set.iter() {
        masks.insert(name, m.clone());
    }
    apply_masks(field, masks)
}

/// The neurons a field can do without, read from its values: a neuron of a prunable layer
/// whose weights and bias are all zero outputs zero (ReLU or identity), so removing it,
/// with the columns that read it, changes nothing.
pub fn dead_neurons(field: &Field) -> NeuronMask {
    let st = field_structure(&field.config);
    let mut keep = std::collections::BTreeMap::new();
    for l in &st.layers {
        let alive = (0..l.out)
            .map(|i| {
                !l.prunable
                    || l.blocks.iter().any(|b| {
                        let t = field.params.get(&b.tensor).expect("layout tensor");
                        let cols = t.shape[1];
                        t.data[i * cols..(i + 1) * cols].iter().any(|&v| v != 0.0)
                    })
                    || l.bias
                        .as_ref()
                        .is_some_and(|b| field.params.get(b).expect("layout tensor").data[i] != 0.0)
            })
            .collect();
        keep.insert(l.name.clone(), alive);
    }
    NeuronMask { keep }
}

/// The field with its dead neurons removed: smaller dense tensors under the same names.
pub fn compact(field: &Field) -> Result<Vec<NamedTensor>, PruneError> {
    let st = field_structure(&field.config);
    st.compact(&tensors(field), &dead_neurons(field))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structure_matches_the_field_and_pruning_halves_the_neurons() {
        for (depth, width) in [(4, 64), (8, 32), (2, 16)] {
            let cfg = FieldConfig::sized(depth, width);
            let mut field = nerf::Model::new(cfg, 0).unwrap().coarse;
            field_structure(&cfg).validate(&tensors(&field)).unwrap();
            assert_eq!(dead_neurons(&field).removed(), 0);
            let mut masks = MaskSet::new();
            prune_neurons(&mut field, 0.5, &mut masks).unwrap();
            // Half of every trunk layer, of the feature and of the view layer.
            let prunable = depth * width + width + width / 2;
            assert_eq!(dead_neurons(&field).removed(), prunable / 2, "{depth}x{width}");
            let c = compact(&field).unwrap();
            let find = |n: &str| c.iter().find(|t| t.name == n).unwrap().shape.clone();
            assert_eq!(find("pts.0.weight"), vec![width / 2, 63]);
            assert_eq!(find("sigma.weight"), vec![1, width / 2]);
            assert_eq!(find("view.d.weight"), vec![width / 4, 27]);
            assert_eq!(find("rgb.weight"), vec![3, width / 4]);
        }
    }
}
