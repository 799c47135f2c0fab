//! How a cell's table chooses the weights it prunes: the paper's per-layer magnitude (Tables
//! A1-A4, CFP), neurons by norm (S), and the opt-in twins of the magnitude tables (R at
//! random, G under one threshold per network, M by movement). A method beyond these is one
//! arm here, its table in `record.rs` and `study::TWINS`, and its section text in
//! `analysis/criteria.rs`.

use nerf::Field;
use prune::{MaskSet, Movement};

use crate::bridge::pruning::{prune_field, prune_field_by, prune_field_global};
use crate::replay::record::{CellSpec, Network, Table};

/// Grows `masks` so that `net`'s `field` is pruned to `sparsity` the way `spec`'s table
/// prunes, and zeroes what it pruned; `movement` holds that network's movement scores where
/// they are kept (Table M).
///
/// # Errors
/// Table M without scores, or what pruning itself refuses (a sparsity out of range).
pub fn prune_for(
    spec: &CellSpec,
    net: Network,
    field: &mut Field,
    sparsity: f64,
    masks: &mut MaskSet,
    movement: Option<&Movement>,
) -> anyhow::Result<()> {
    let pruned = match spec.table {
        Table::Structured => crate::bridge::structured::prune_neurons(field, sparsity, masks),
        // The two networks' layers share names: each gets its own order.
        Table::Random => {
            let seed = 2 * spec.seed + u64::from(net == Network::Fine);
            prune_field_by(field, &prune::Random { seed }, sparsity, masks)
        }
        Table::Global => prune_field_global(field, sparsity, masks),
        Table::Movement => match movement {
            Some(by) => prune_field_by(field, by, sparsity, masks),
            None => anyhow::bail!("no movement scores for the {} network", net.name()),
        },
        _ => prune_field(field, sparsity, masks),
    };
    Ok(pruned?)
}
