//! Holding a mask on a real dfdx 0.13 network under Adam.
//!
//! Adam's moments, accumulated before pruning, keep moving pruned weights even when their
//! gradients are zero, so the mask must be re-applied after every `opt.update`. These
//! tests check both halves: with re-application the pruned weights are exactly zero
//! after many steps; without it (and with masked gradients alone) they move.

use dfdx::optim::{Adam, AdamConfig};
use dfdx::prelude::*;
use prune::{MaskSet, Scope, TensorMut};

type Model = (Linear<8, 16>, ReLU, Linear<16, 4>);
type Net = <Model as BuildOnDevice<Cpu, f32>>::Built;

const PRETRAIN: usize = 20;
const STEPS: usize = 200;
const SPARSITY: f64 = 0.5;

/// How masks are held during the retraining steps.
#[derive(Clone, Copy, PartialEq)]
enum Hold {
    /// Re-apply the mask after every optimizer update.
    ReapplyEveryStep,
    /// Do nothing after pruning.
    Nothing,
    /// Zero the gradients of pruned weights, but do not re-apply the mask.
    MaskGradientsOnly,
}

/// Copies the two weight matrices out, lets `f` see them as named tensors, writes them back.
fn with_weights<R>(model: &mut Net, f: impl FnOnce(&mut [TensorMut<'_>]) -> R) -> R {
    let mut w0 = model.0.weight.as_vec();
    let mut w2 = model.2.weight.as_vec();
    let r = {
        let mut ts = [
            TensorMut::new("0.weight", &[16, 8], &mut w0).unwrap(),
            TensorMut::new("2.weight", &[4, 16], &mut w2).unwrap(),
        ];
        f(&mut ts)
    };
    model.0.weight.copy_from(&w0);
    model.2.weight.copy_from(&w2);
    r
}

fn pruned_values(model: &mut Net, masks: &MaskSet) -> Vec<f32> {
    with_weights(model, |ts| {
        ts.iter()
            .flat_map(|t| {
                let keep = masks.get(t.name()).unwrap().keep().to_vec();
                t.data()
                    .iter()
                    .zip(keep)
                    .filter(|(_, k)| !k)
                    .map(|(&x, _)| x)
                    .collect::<Vec<_>>()
            })
            .collect()
    })
}

/// Pre-trains, prunes to 50% per layer, retrains holding the mask as `hold` says.
/// Returns (pruned weight values after retraining, kept weights changed during retraining).
fn run(hold: Hold) -> (Vec<f32>, bool) {
    let dev = Cpu::seed_from_u64(0);
    let mut model = dev.build_module::<Model, f32>();
    let mut grads = model.alloc_grads();
    let mut opt = Adam::new(
        &model,
        AdamConfig {
            lr: 1e-2,
            ..Default::default()
        },
    );
    let x: Tensor<Rank2<32, 8>, f32, _> = dev.sample_normal();
    let y: Tensor<Rank2<32, 4>, f32, _> = dev.sample_normal();
    let mut masks = MaskSet::new();
    let mut pruned_at = Vec::new();
    for step in 0..PRETRAIN + STEPS {
        if step == PRETRAIN {
            with_weights(&mut model, |ts| Scope::per_layer().prune(ts, SPARSITY, &mut masks)).unwrap();
            pruned_at = [model.0.weight.as_vec(), model.2.weight.as_vec()].concat();
        }
        let out = model.forward_mut(x.trace(grads));
        let loss = mse_loss(out, y.clone());
        grads = loss.backward();
        if step >= PRETRAIN && hold == Hold::MaskGradientsOnly {
            let g0: &mut [f32] = grads.get_or_alloc_mut(&model.0.weight).unwrap();
            let mut g0 = TensorMut::new("0.weight", &[16, 8], g0).unwrap();
            masks.get("0.weight").unwrap().apply(&mut g0).unwrap();
            let g2: &mut [f32] = grads.get_or_alloc_mut(&model.2.weight).unwrap();
            let mut g2 = TensorMut::new("2.weight", &[4, 16], g2).unwrap();
            masks.get("2.weight").unwrap().apply(&mut g2).unwrap();
        }
        opt.update(&mut model, &grads).unwrap();
        model.zero_grads(&mut grads);
        if step >= PRETRAIN && hold == Hold::ReapplyEveryStep {
            with_weights(&mut model, |ts| masks.apply(ts)).unwrap();
        }
    }
    let now = [model.0.weight.as_vec(), model.2.weight.as_vec()].concat();
    let kept_moved = now.iter().zip(&pruned_at).any(|(a, b)| *b != 0.0 && a != b);
    (pruned_values(&mut model, &masks), kept_moved)
}

#[test]
fn reapplied_mask_holds_pruned_weights_at_zero() {
    let (pruned, kept_moved) = run(Hold::ReapplyEveryStep);
    // round(0.5 * 128) + round(0.5 * 64) = 64 + 32 pruned weights.
    assert_eq!(pruned.len(), 96);
    assert!(pruned.iter().all(|&x| x == 0.0), "{pruned:?}");
    assert!(kept_moved, "training must still move the kept weights");
}

#[test]
fn without_reapplication_adam_moves_pruned_weights() {
    let (pruned, _) = run(Hold::Nothing);
    // Adam moves every weight whose moments are nonzero: all 96 with seed 0; most is enough.
    assert!(pruned.iter().filter(|&&x| x != 0.0).count() > 48, "{pruned:?}");
}

#[test]
fn masked_gradients_alone_do_not_hold_the_mask() {
    // Moments from the 20 pre-training steps still push the pruned weights.
    let (pruned, _) = run(Hold::MaskGradientsOnly);
    // As above: all 96 move with seed 0.
    assert!(pruned.iter().filter(|&&x| x != 0.0).count() > 48, "{pruned:?}");
}
