//! Where `nerf` meets `prune`: a field's weights lent to `prune` as named tensors, the
//! scope that treats each of NeRF's split layers as one matrix, and the hook that holds
//! masks at zero through training.

use anyhow::Result;
use nerf::{Field, FieldConfig, Model, StepHook};
use prune::{MaskSet, PruneError, Report, Scope, TensorMut, TensorRef};

/// The field's tensors as `prune` views.
pub fn tensors_mut(field: &mut Field) -> Vec<TensorMut<'_>> {
    field
        .params
        .params
        .iter_mut()
        .map(|p| TensorMut::new(&p.name, &p.shape, &mut p.data).expect("param shapes match their data"))
        .collect()
}

/// Read-only views of the field's tensors.
pub fn tensors(field: &Field) -> Vec<TensorRef<'_>> {
    field
        .params
        .params
        .iter()
        .map(|p| TensorRef::new(&p.name, &p.shape, &p.data).expect("param shapes match their data"))
        .collect()
}

/// Per-layer magnitude pruning of every weight matrix (biases kept), as the paper's
/// "weights pruned (%)". A layer on a concatenation (the skip layer's `pts.<k>.h/x.weight`,
/// the view layer's `view.h/d.weight`) is one matrix in nerf-pytorch, so its blocks are one
/// group, named after the layer ([`nerf::FieldLayers`]).
pub fn field_scope(cfg: &FieldConfig) -> Scope {
    cfg.layers()
        .layers
        .iter()
        .filter(|l| l.blocks.len() > 1)
        .fold(Scope::per_layer(), |scope, l| {
            let names: Vec<&str> = l.blocks.iter().map(|b| b.weight.as_str()).collect();
            scope.with_group(l.name.clone(), &names)
        })
}

/// Grows `masks` so each layer of `field` is pruned to `sparsity`, and zeroes those weights.
pub fn prune_field(field: &mut Field, sparsity: f64, masks: &mut MaskSet) -> Result<(), PruneError> {
    prune_field_by(field, &prune::Magnitude, sparsity, masks)
}

/// [`prune_field`] with the weights ranked by `criterion` (same layers, same counts).
pub fn prune_field_by(
    field: &mut Field,
    criterion: &dyn prune::Criterion,
    sparsity: f64,
    masks: &mut MaskSet,
) -> Result<(), PruneError> {
    let scope = field_scope(&field.config);
    scope.prune_by(criterion, &mut tensors_mut(field), sparsity, masks)
}

/// Grows `masks` so `field`'s weight matrices together are pruned to `sparsity` by one
/// magnitude threshold over all of them (global pruning: each layer loses what falls under
/// it, so layers end at different sparsities), and zeroes those weights.
pub fn prune_field_global(field: &mut Field, sparsity: f64, masks: &mut MaskSet) -> Result<(), PruneError> {
    Scope::global().prune(&mut tensors_mut(field), sparsity, masks)
}

/// Zeroes the pruned weights of `field` again.
pub fn apply_masks(field: &mut Field, masks: &MaskSet) -> Result<(), PruneError> {
    if masks.is_empty() {
        return Ok(());
    }
    let mut views = tensors_mut(field);
    // `MaskSet::apply` wants exactly the masked tensors.
    views.retain(|t| masks.get(t.name()).is_some());
    masks.apply(&mut views)
}

/// The masks of both networks; re-applied after every optimizer step, since Adam's moments
/// move zeroed weights otherwise. For movement pruning, also the scores of the networks it
/// prunes, accumulated from every step's gradients.
#[derive(Clone, Debug, Default)]
pub struct MaskHook {
    pub coarse: MaskSet,
    pub fine: MaskSet,
    /// Movement scores of the coarse and the fine network's weight matrices, where kept.
    pub movement: [Option<prune::Movement>; 2],
    /// The first error met while applying (a mask that no longer fits its tensor).
    pub error: Option<String>,
}

impl StepHook for MaskHook {
    fn after_backward(&mut self, _step: usize, model: &Model, coarse: &[Vec<f32>], fine: &[Vec<f32>]) {
        for ((scores, field), grads) in self
            .movement
            .iter_mut()
            .zip([&model.coarse, &model.fine])
            .zip([coarse, fine])
        {
            if let Some(s) = scores {
                for (p, g) in field.params.params.iter().zip(grads) {
                    if p.name.ends_with("weight") {
                        s.accumulate(&p.name, &p.data, g);
                    }
                }
            }
        }
    }

    fn after_update(&mut self, _step: usize, model: &mut Model) {
        for (masks, field) in [(&self.coarse, &mut model.coarse), (&self.fine, &mut model.fine)] {
            if let Err(e) = apply_masks(field, masks) {
                self.error.get_or_insert_with(|| e.to_string());
            }
        }
    }
}

/// Sparsity and cost of a model as it stands (counted from the values, not the masks).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cost {
    /// Fraction of zero weights (weight matrices) in each network.
    pub sparsity_coarse: f64,
    pub sparsity_fine: f64,
    /// Nonzero weights and biases of both networks.
    pub nonzero_params: usize,
    /// Fraction of all weights of both networks that are zero.
    pub removed_frac: f64,
    /// Nonzero multiply-adds per ray: coarse at `n_coarse` samples, fine at `n_coarse + n_fine`.
    pub nonzero_macs_per_ray: u64,
    /// The same for the dense model.
    pub dense_macs_per_ray: u64,
}

/// Measures `model`'s cost for the given samples per ray.
pub fn cost(model: &Model, n_coarse: usize, n_fine: usize) -> Cost {
    let weights = |r: &Report| {
        r.tensors
            .iter()
            .filter(|t| t.name.ends_with("weight"))
            .fold((0u64, 0u64), |a, t| (a.0 + t.params, a.1 + t.nonzero))
    };
    let evals = |n: u64| move |name: &str| if name.ends_with("weight") { n } else { 0 };
    let rc = Report::new(&tensors(&model.coarse), evals(n_coarse as u64));
    let rf = Report::new(&tensors(&model.fine), evals((n_coarse + n_fine) as u64));
    let (wc, nc) = weights(&rc);
    let (wf, nf) = weights(&rf);
    Cost {
        sparsity_coarse: 1.0 - nc as f64 / wc as f64,
        sparsity_fine: 1.0 - nf as f64 / wf as f64,
        nonzero_params: (rc.nonzero + rf.nonzero) as usize,
        removed_frac: 1.0 - (nc + nf) as f64 / (wc + wf) as f64,
        nonzero_macs_per_ray: rc.nonzero_macs + rf.nonzero_macs,
        dense_macs_per_ray: rc.dense_macs + rf.dense_macs,
    }
}

/// Weights per output row left in each pruned layer of `field` at `sparsity` (the per-layer
/// scope: split layers, the skip layer's and the view layer's, count as one layer): the mean
/// over the layers and the least.
pub fn row_weights(field: &nerf::FieldConfig, sparsity: f64) -> (f64, f64) {
    let mut layers: Vec<(String, usize, usize)> = Vec::new();
    for (name, shape) in field.layout() {
        let Some(stem) = name.strip_suffix(".weight") else {
            continue;
        };
        let layer = stem
            .trim_end_matches(".h")
            .trim_end_matches(".x")
            .trim_end_matches(".d")
            .to_string();
        let (rows, cols) = (shape[0], shape[1]);
        match layers.iter_mut().find(|l| l.0 == layer) {
            Some(l) => l.2 += cols,
            None => layers.push((layer, rows, cols)),
        }
    }
    let per_row: Vec<f64> = layers.iter().map(|l| l.2 as f64 * (1.0 - sparsity)).collect();
    let mean = per_row.iter().sum::<f64>() / per_row.len().max(1) as f64;
    (mean, per_row.iter().copied().fold(f64::INFINITY, f64::min))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A layer stored as several blocks (the skip layer reads the encoding and the hidden
    /// features through two matrices) is pruned as one layer: its threshold is drawn over
    /// every block together, so a block of small weights goes first. Pruned block by block,
    /// each would lose exactly half.
    #[test]
    fn a_split_layer_is_pruned_as_one_layer() {
        let cfg = nerf::FieldConfig::sized(4, 16);
        let split = cfg
            .layers()
            .layers
            .into_iter()
            .find(|l| l.blocks.len() > 1)
            .expect("a split layer");
        let mut field = Field::new(cfg, 0).unwrap();
        let size = |f: &Field, name: &str| f.params.params.iter().find(|p| p.name == name).unwrap().data.len();
        let mut names: Vec<String> = split.blocks.iter().map(|b| b.weight.clone()).collect();
        // The smallest block gets the small weights, the others large; distinct magnitudes.
        names.sort_by_key(|n| size(&field, n));
        for (k, name) in names.iter().enumerate() {
            let p = field.params.params.iter_mut().find(|p| &p.name == name).unwrap();
            let base = if k == 0 { 0.01 } else { 10.0 };
            for (i, w) in p.data.iter_mut().enumerate() {
                *w = base + 1e-6 * i as f32;
            }
        }
        let small = size(&field, &names[0]);
        let total: usize = names.iter().map(|n| size(&field, n)).sum();
        assert!(small < total / 2, "the small block fits in the pruned half");
        prune_field(&mut field, 0.5, &mut MaskSet::new()).unwrap();
        let zeros = |name: &str| {
            let p = field.params.params.iter().find(|p| p.name == name).unwrap();
            p.data.iter().filter(|w| **w == 0.0).count()
        };
        assert_eq!(zeros(&names[0]), small, "{} all pruned", names[0]);
        let rest: usize = names[1..].iter().map(|n| zeros(n)).sum();
        assert_eq!(rest, total / 2 - small, "the rest of the half from the large blocks");
    }

    /// Global pruning cuts the network's weight matrices together to the count the sparsity
    /// asks of all of them, by one threshold: no kept weight is smaller than a pruned one,
    /// anywhere in the network, and so the layers end at different sparsities (per-layer
    /// pruning would leave every one at the target).
    #[test]
    fn global_pruning_draws_one_threshold_over_the_whole_network() {
        let cfg = nerf::FieldConfig::sized(4, 16);
        let mut field = Field::new(cfg, 3).unwrap();
        let before: Vec<(String, Vec<f32>)> = field
            .params
            .params
            .iter()
            .filter(|p| p.name.ends_with("weight"))
            .map(|p| (p.name.clone(), p.data.clone()))
            .collect();
        prune_field_global(&mut field, 0.7, &mut MaskSet::new()).unwrap();
        let (mut kept_min, mut pruned_max, mut total, mut pruned) = (f32::INFINITY, 0.0f32, 0, 0);
        let mut layer_sparsity = Vec::new();
        for (name, w0) in &before {
            let now = &field.params.params.iter().find(|p| &p.name == name).unwrap().data;
            let zeros = now.iter().filter(|w| **w == 0.0).count();
            layer_sparsity.push(zeros as f64 / now.len() as f64);
            for (a, b) in w0.iter().zip(now) {
                if *b == 0.0 {
                    pruned_max = pruned_max.max(a.abs());
                } else {
                    kept_min = kept_min.min(a.abs());
                }
            }
            total += now.len();
            pruned += zeros;
        }
        assert_eq!(pruned, (0.7 * total as f64).round() as usize);
        assert!(pruned_max <= kept_min, "pruned {pruned_max} above kept {kept_min}");
        let (lo, hi) = layer_sparsity
            .iter()
            .fold((1.0f64, 0.0f64), |(lo, hi), s| (lo.min(*s), hi.max(*s)));
        assert!(hi - lo > 0.05, "every layer near 70%: {layer_sparsity:?}");
    }
}
