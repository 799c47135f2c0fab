//! Where `nerf` meets `prune`: a field's weights lent to `prune` as named tensors, pruning
//! scopes, the mask-holding training hook, cost counts, and structured (neuron) pruning of
//! fields. The only room that imports both crates' pruning-facing APIs.

pub mod pruning;
pub mod structured;
