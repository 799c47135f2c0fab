//! The mask hook through the project's own training path (`nerf::Trainer`, its Adam, both
//! engines), not a stand-in network: pruned weights stay exactly zero over retraining while
//! the kept ones go on learning; without the hook Adam's moments move them again.

mod common;

use experiments::bridge::pruning::{prune_field, MaskHook};
use nerf::TrainEngine;
use nerf::{Field, NoHook, Preset, Scene, StepHook, Trainer};
use prune::MaskSet;

const PRETRAIN: usize = 20;
const RETRAIN: usize = 30;
const SPARSITY: f64 = 0.5;

/// The weights `masks` prunes in `field`, and the largest change of a kept weight since `kept0`.
fn split(field: &Field, masks: &MaskSet) -> (Vec<f32>, Vec<f32>) {
    let (mut pruned, mut kept) = (Vec::new(), Vec::new());
    for p in &field.params.params {
        match masks.get(&p.name) {
            Some(m) => {
                for (&v, &k) in p.data.iter().zip(m.keep()) {
                    if k {
                        kept.push(v)
                    } else {
                        pruned.push(v)
                    }
                }
            }
            None => kept.extend(&p.data),
        }
    }
    (pruned, kept)
}

/// Pretrains, prunes both networks by `SPARSITY`, retrains with `hook` (or none): the pruned
/// and kept weights of both networks before and after retraining, and the hook's error.
fn retrain(engine: TrainEngine, hold: bool) -> [(Vec<f32>, Vec<f32>, Vec<f32>); 2] {
    let mut cfg = Preset::Smoke.config();
    cfg.train.engine = engine;
    let scene = Scene::load(&common::lego(), "train", cfg.downscale).unwrap();
    let mut t = Trainer::new(cfg, &scene).unwrap();
    t.train_until(PRETRAIN, &mut NoHook, None, false).unwrap();
    let mut hook = MaskHook::default();
    prune_field(&mut t.model.coarse, SPARSITY, &mut hook.coarse).unwrap();
    prune_field(&mut t.model.fine, SPARSITY, &mut hook.fine).unwrap();
    let before = [split(&t.model.coarse, &hook.coarse), split(&t.model.fine, &hook.fine)];
    let mut none = NoHook;
    let h: &mut dyn StepHook = if hold { &mut hook } else { &mut none };
    t.train_until(PRETRAIN + RETRAIN, h, None, false).unwrap();
    assert_eq!(hook.error, None);
    let after = [split(&t.model.coarse, &hook.coarse), split(&t.model.fine, &hook.fine)];
    let [(_, k0c), (_, k0f)] = before;
    let [(pc, kc), (pf, kf)] = after;
    [(pc, k0c, kc), (pf, k0f, kf)]
}

#[test]
fn the_hook_holds_pruned_weights_at_zero_while_kept_ones_learn() {
    for engine in [TrainEngine::Fused, TrainEngine::Dfdx] {
        for (net, (pruned, kept0, kept)) in ["coarse", "fine"].iter().zip(retrain(engine, true)) {
            assert!(!pruned.is_empty(), "{engine:?} {net}: nothing pruned");
            assert!(
                pruned.iter().all(|&v| v == 0.0),
                "{engine:?} {net}: a pruned weight moved"
            );
            let moved = kept0.iter().zip(&kept).filter(|(a, b)| a != b).count();
            assert!(
                moved * 2 > kept.len(),
                "{engine:?} {net}: only {moved} of {} kept weights moved",
                kept.len()
            );
        }
    }
}

#[test]
fn without_the_hook_retraining_moves_pruned_weights() {
    // The check above could fail: Adam's moments, accumulated before pruning, move zeroed
    // weights on the next updates unless the masks are applied again after each.
    for (net, (pruned, _, _)) in ["coarse", "fine"].iter().zip(retrain(TrainEngine::Fused, false)) {
        let moved = pruned.iter().filter(|&&v| v != 0.0).count();
        assert!(
            moved * 2 > pruned.len(),
            "{net}: only {moved} of {} pruned weights moved",
            pruned.len()
        );
    }
}

/// With movement scores kept for the fine network, the hook adds `-w * g` of every weight
/// matrix at every step: after three steps its scores are what a hook recording the weights
/// and gradients of an identical run sums (and the coarse network, not kept, has none).
#[test]
fn the_hook_accumulates_movement_scores_from_every_step() {
    #[derive(Default)]
    struct Record(std::collections::BTreeMap<String, Vec<f32>>);
    impl StepHook for Record {
        fn after_backward(&mut self, _: usize, m: &nerf::Model, _: &[Vec<f32>], fine: &[Vec<f32>]) {
            for (p, g) in m.fine.params.params.iter().zip(fine) {
                if p.name.ends_with("weight") {
                    let s = self.0.entry(p.name.clone()).or_insert_with(|| vec![0.0; g.len()]);
                    for ((s, w), g) in s.iter_mut().zip(&p.data).zip(g) {
                        *s -= w * g;
                    }
                }
            }
        }
    }
    let cfg = Preset::Smoke.config();
    let train = Scene::load(&common::lego(), "train", cfg.downscale).unwrap();
    let mut hook = MaskHook {
        movement: [None, Some(prune::Movement::new())],
        ..MaskHook::default()
    };
    let mut record = Record::default();
    let (mut a, mut b) = (Trainer::new(cfg, &train).unwrap(), Trainer::new(cfg, &train).unwrap());
    for _ in 0..3 {
        a.step(&mut hook).unwrap();
        b.step(&mut record).unwrap();
    }
    assert!(hook.movement[0].is_none());
    let kept = hook.movement[1].as_ref().unwrap();
    assert!(!record.0.is_empty());
    for (name, want) in &record.0 {
        assert_eq!(kept.get(name), Some(want.as_slice()), "{name}");
        assert!(want.iter().any(|s| *s != 0.0), "{name}: no movement at all");
    }
}
