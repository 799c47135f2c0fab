//! Structured (neuron) pruning: remove whole neurons by L2 norm, so that a pruned network
//! is a smaller dense one. Beyond the paper.
//!
//! A network is described generically as a [`Structure`]: dense layers in topological
//! order, `y_L = act_L(sum_b W_b x_b + bias_L)`, where each column block `W_b` (one
//! tensor, `(out_L, width_b)` row-major) reads either an external input or the output of
//! an earlier layer. One layer may feed several consumers, and one consumer may read
//! several sources, which covers NeRF's coupled neurons: the last trunk layer feeds both
//! the sigma head and the feature layer; the skip layer reads the previous hidden layer
//! and the raw encoded input through two tensors.
//!
//! Neuron `i` of layer `L` is row `i` of every block of `L`, entry `i` of its bias, and
//! the column `i` of every block that reads `L`. Removing it (zeroing all of those, see
//! [`Structure::mask_set`]) makes the network independent of that neuron's activation,
//! whatever the activation is; [`Structure::compact`] then drops those rows and columns
//! and gives the same outputs with smaller dense matrices.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::error::{check_sparsity, PruneError};
use crate::mask::{Mask, MaskSet};
use crate::select::{prune_count, smallest};
use crate::tensor::{NamedTensor, TensorRef};

/// Where a column block's inputs come from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// An external input of `width` values (never pruned), e.g. the encoded position.
    Input {
        /// Input name, for messages.
        name: String,
        /// Number of values.
        width: usize,
    },
    /// The output of an earlier layer, by layer name.
    Layer(String),
}

/// One column block of a layer's weight matrix.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Block {
    /// Name of the tensor holding the block, shape `(out, width of source)`.
    pub tensor: String,
    /// What the block multiplies.
    pub source: Source,
}

/// A dense layer: its blocks, bias, and whether its neurons may be removed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layer {
    /// Layer name, referenced by [`Source::Layer`].
    pub name: String,
    /// Number of neurons (output width).
    pub out: usize,
    /// Column blocks; their widths add up to the layer's input width.
    pub blocks: Vec<Block>,
    /// Name of the bias tensor, shape `(out,)`, if any.
    pub bias: Option<String>,
    /// Whether neurons may be removed: false for layers whose outputs leave the network.
    pub prunable: bool,
}

/// A network as a chain (DAG) of dense layers, in topological order.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Structure {
    /// Layers; a block may only read a layer listed before its own.
    pub layers: Vec<Layer>,
}

/// Which neurons each layer keeps, by layer name (`true` = kept).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NeuronMask {
    /// One keep vector of length `out` per layer.
    pub keep: BTreeMap<String, Vec<bool>>,
}

impl NeuronMask {
    /// Number of neurons removed over all layers.
    pub fn removed(&self) -> usize {
        self.keep.values().flatten().filter(|&&k| !k).count()
    }
}

/// One block's kept rows (its layer's neurons) and columns (its source's neurons).
struct BlockKeep<'a> {
    tensor: &'a str,
    rows: &'a [bool],
    cols: Vec<bool>,
}

fn structure_error(layer: &str, reason: String) -> PruneError {
    PruneError::InvalidStructure {
        layer: layer.to_string(),
        reason,
    }
}

fn lookup<'t, 'a>(tensors: &'t [TensorRef<'a>], name: &str) -> Result<&'t TensorRef<'a>, PruneError> {
    tensors
        .iter()
        .find(|t| t.name() == name)
        .ok_or_else(|| PruneError::UnknownTensor { name: name.to_string() })
}

fn expect_shape(t: &TensorRef<'_>, shape: &[usize]) -> Result<(), PruneError> {
    if t.shape() == shape {
        Ok(())
    } else {
        Err(PruneError::ShapeMismatch {
            name: t.name().to_string(),
            mask: shape.to_vec(),
            tensor: t.shape().to_vec(),
        })
    }
}

impl Structure {
    fn layer(&self, name: &str) -> Option<&Layer> {
        self.layers.iter().find(|l| l.name == name)
    }

    /// The number of values `source` provides.
    fn width(&self, source: &Source) -> usize {
        match source {
            Source::Input { width, .. } => *width,
            Source::Layer(l) => self.layer(l).map_or(0, |l| l.out),
        }
    }

    /// Checks names, order, and every tensor's shape against `tensors`.
    ///
    /// # Errors
    /// [`PruneError::InvalidStructure`] for a repeated layer name or a block reading a
    /// layer not listed before its own; [`PruneError::UnknownTensor`] for a missing
    /// tensor; [`PruneError::ShapeMismatch`] for a block not `(out, width)` or a bias
    /// not `(out,)` (the expected shape is reported as `mask`).
    pub fn validate(&self, tensors: &[TensorRef<'_>]) -> Result<(), PruneError> {
        let mut seen = BTreeSet::new();
        for layer in &self.layers {
            for block in &layer.blocks {
                if let Source::Layer(src) = &block.source {
                    if !seen.contains(src.as_str()) {
                        return Err(structure_error(
                            &layer.name,
                            format!("block `{}` reads `{src}`, not an earlier layer", block.tensor),
                        ));
                    }
                }
                let t = lookup(tensors, &block.tensor)?;
                expect_shape(t, &[layer.out, self.width(&block.source)])?;
            }
            if let Some(bias) = &layer.bias {
                expect_shape(lookup(tensors, bias)?, &[layer.out])?;
            }
            if !seen.insert(layer.name.as_str()) {
                return Err(structure_error(&layer.name, "layer name repeated".to_string()));
            }
        }
        Ok(())
    }

    /// L2 norm of each neuron's incoming weights (its row across all blocks, bias excluded).
    ///
    /// Returns one vector of length `out` per layer, by layer name.
    ///
    /// # Errors
    /// Those of [`Structure::validate`].
    pub fn neuron_norms(&self, tensors: &[TensorRef<'_>]) -> Result<BTreeMap<String, Vec<f32>>, PruneError> {
        self.validate(tensors)?;
        let mut norms = BTreeMap::new();
        for layer in &self.layers {
            let mut sq = vec![0.0f64; layer.out];
            for block in &layer.blocks {
                let t = lookup(tensors, &block.tensor)?;
                let width = self.width(&block.source);
                for (r, acc) in sq.iter_mut().enumerate() {
                    *acc += t.data()[r * width..(r + 1) * width]
                        .iter()
                        .map(|&w| f64::from(w) * f64::from(w))
                        .sum::<f64>();
                }
            }
            norms.insert(layer.name.clone(), sq.into_iter().map(|s| s.sqrt() as f32).collect());
        }
        Ok(norms)
    }

    /// Removes `round(sparsity * out)` lowest-norm neurons of every prunable layer.
    ///
    /// Ties in norm go to the lower neuron index. Non-prunable layers keep every neuron.
    ///
    /// # Errors
    /// [`PruneError::SparsityOutOfRange`]; those of [`Structure::validate`].
    pub fn select(&self, tensors: &[TensorRef<'_>], sparsity: f64) -> Result<NeuronMask, PruneError> {
        check_sparsity(sparsity)?;
        let norms = self.neuron_norms(tensors)?;
        let mut keep = BTreeMap::new();
        for layer in &self.layers {
            let mut k = vec![true; layer.out];
            if layer.prunable {
                let n = &norms[&layer.name];
                for i in smallest(n, prune_count(sparsity, layer.out)?) {
                    k[i] = false;
                }
            }
            keep.insert(layer.name.clone(), k);
        }
        Ok(NeuronMask { keep })
    }

    fn keeps<'m>(&self, mask: &'m NeuronMask) -> Result<Vec<&'m [bool]>, PruneError> {
        self.layers
            .iter()
            .map(|l| match mask.keep.get(&l.name) {
                Some(k) if k.len() == l.out => Ok(k.as_slice()),
                Some(k) => Err(structure_error(
                    &l.name,
                    format!("neuron mask has {} entries, layer has {}", k.len(), l.out),
                )),
                None => Err(structure_error(&l.name, "no neuron mask for this layer".to_string())),
            })
            .collect()
    }

    /// For each block of each layer: its tensor name, kept rows and kept columns.
    fn block_keeps<'s>(&'s self, mask: &'s NeuronMask) -> Result<Vec<BlockKeep<'s>>, PruneError> {
        let keeps = self.keeps(mask)?;
        let by_name: BTreeMap<&str, &[bool]> = self
            .layers
            .iter()
            .map(|l| l.name.as_str())
            .zip(keeps.iter().copied())
            .collect();
        let mut out = Vec::new();
        for (layer, rows) in self.layers.iter().zip(&keeps) {
            for block in &layer.blocks {
                let cols = match &block.source {
                    Source::Input { width, .. } => vec![true; *width],
                    Source::Layer(src) => by_name[src.as_str()].to_vec(),
                };
                out.push(BlockKeep {
                    tensor: block.tensor.as_str(),
                    rows,
                    cols,
                });
            }
        }
        Ok(out)
    }

    /// The masked equivalent of removing neurons: element masks that zero each removed
    /// neuron's rows, bias entry, and the columns that read it.
    ///
    /// # Errors
    /// Those of [`Structure::validate`]; [`PruneError::InvalidStructure`] when `mask`
    /// lacks a layer or has the wrong length for one.
    pub fn mask_set(&self, tensors: &[TensorRef<'_>], mask: &NeuronMask) -> Result<MaskSet, PruneError> {
        self.validate(tensors)?;
        let mut set = MaskSet::new();
        for BlockKeep { tensor, rows, cols } in self.block_keeps(mask)? {
            let keep = rows.iter().flat_map(|&r| cols.iter().map(move |&c| r && c)).collect();
            set.insert(tensor, Mask::from_keep(tensor, vec![rows.len(), cols.len()], keep)?);
        }
        for (layer, rows) in self.layers.iter().zip(self.keeps(mask)?) {
            if let Some(bias) = &layer.bias {
                set.insert(bias.as_str(), Mask::from_keep(bias, vec![layer.out], rows.to_vec())?);
            }
        }
        Ok(set)
    }

    /// The smaller dense network: every block and bias with removed rows and columns dropped.
    ///
    /// Returns the compacted tensors (same names, shapes `(kept out, kept width)` and
    /// `(kept out,)`), blocks then biases in layer order; tensors the structure does not
    /// name are not returned. See [`Structure::compacted`] for the matching structure.
    ///
    /// # Errors
    /// As [`Structure::mask_set`].
    pub fn compact(&self, tensors: &[TensorRef<'_>], mask: &NeuronMask) -> Result<Vec<NamedTensor>, PruneError> {
        self.validate(tensors)?;
        let mut out = Vec::new();
        for BlockKeep { tensor, rows, cols } in self.block_keeps(mask)? {
            let t = lookup(tensors, tensor)?;
            let width = cols.len();
            let mut data = Vec::new();
            for (r, _) in rows.iter().enumerate().filter(|(_, &k)| k) {
                let row = &t.data()[r * width..(r + 1) * width];
                data.extend(row.iter().zip(&cols).filter(|(_, &c)| c).map(|(&w, _)| w));
            }
            let shape = vec![rows.iter().filter(|&&k| k).count(), cols.iter().filter(|&&k| k).count()];
            out.push(NamedTensor::new(tensor, shape, data)?);
        }
        for (layer, rows) in self.layers.iter().zip(self.keeps(mask)?) {
            if let Some(bias) = &layer.bias {
                let t = lookup(tensors, bias)?;
                let data: Vec<f32> = t.data().iter().zip(rows).filter(|(_, &k)| k).map(|(&b, _)| b).collect();
                out.push(NamedTensor::new(bias.as_str(), vec![data.len()], data)?);
            }
        }
        Ok(out)
    }

    /// The structure of the compacted network: each layer's `out` reduced to its kept count.
    ///
    /// # Errors
    /// [`PruneError::InvalidStructure`] when `mask` lacks a layer or has the wrong length.
    pub fn compacted(&self, mask: &NeuronMask) -> Result<Structure, PruneError> {
        let keeps = self.keeps(mask)?;
        let layers = self
            .layers
            .iter()
            .zip(keeps)
            .map(|(l, k)| Layer {
                out: k.iter().filter(|&&k| k).count(),
                ..l.clone()
            })
            .collect();
        Ok(Structure { layers })
    }
}
