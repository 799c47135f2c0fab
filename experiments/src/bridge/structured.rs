//! Structured (neuron) pruning of NeRF fields, beyond the paper: the field described as a
//! `prune::Structure`, neurons removed by L2 norm (held at zero by masks while retraining),
//! and the smaller dense field the inference engine runs.

use nerf::{encoding::encoded_dim, Field, FieldConfig};
use prune::{Block, Layer, MaskSet, NamedTensor, NeuronMask, PruneError, Source, Structure};

use crate::bridge::pruning::{apply_masks, tensors};

fn layer(name: &str, out: usize, blocks: Vec<(String, Source)>, bias: &str, prunable: bool) -> Layer {
    Layer {
        name: name.into(),
        out,
        blocks: blocks
            .into_iter()
            .map(|(tensor, source)| Block { tensor, source })
            .collect(),
        bias: Some(bias.into()),
        prunable,
    }
}

/// The field's layers and what each reads: the trunk (the skip layer reads the previous
/// layer and the encoded position through two tensors), sigma and rgb (never pruned: they
/// leave the network), the feature layer, and the view layer (feature + encoded direction).
pub fn field_structure(cfg: &FieldConfig) -> Structure {
    let (w, dx, dd) = (cfg.width, encoded_dim(cfg.pos_freqs), encoded_dim(cfg.dir_freqs));
    let x = || Source::Input {
        name: "x".into(),
        width: dx,
    };
    let prev = |i: usize| Source::Layer(format!("pts.{}", i - 1));
    let mut layers = Vec::new();
    for i in 0..cfg.depth {
        let blocks = if i == 0 {
            vec![("pts.0.weight".to_string(), x())]
        } else if Some(i) == cfg.skip {
            vec![
                (format!("pts.{i}.h.weight"), prev(i)),
                (format!("pts.{i}.x.weight"), x()),
            ]
        } else {
            vec![(format!("pts.{i}.weight"), prev(i))]
        };
        layers.push(layer(&format!("pts.{i}"), w, blocks, &format!("pts.{i}.bias"), true));
    }
    let trunk = || Source::Layer(format!("pts.{}", cfg.depth - 1));
    layers.push(layer(
        "sigma",
        1,
        vec![("sigma.weight".into(), trunk())],
        "sigma.bias",
        false,
    ));
    layers.push(layer(
        "feature",
        w,
        vec![("feature.weight".into(), trunk())],
        "feature.bias",
        true,
    ));
    let view = vec![
        ("view.h.weight".into(), Source::Layer("feature".into())),
        (
            "view.d.weight".into(),
            Source::Input {
                name: "d".into(),
                width: dd,
            },
        ),
    ];
    layers.push(layer("view", w / 2, view, "view.bias", true));
    layers.push(layer(
        "rgb",
        3,
        vec![("rgb.weight".into(), Source::Layer("view".into()))],
        "rgb.bias",
        false,
    ));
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
