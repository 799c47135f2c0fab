//! One description of the field's layers (`nerf::FieldLayers`), and everything that walks
//! them agreeing on shapes the presets never use: depths 1 to 6, the skip moved or absent.
//! The tensors and their order, the dfdx forward, the fused training step, the inference
//! engine (dense, sparse and compacted) and structured pruning all follow the description.
//! (Checked to fail: with the engine dropping the skip layer's block on gamma(x), the
//! forward-pass test fails on the first shape with a skip, by 0.07.)

mod common;

use experiments::bridge::pruning::prune_field;
use experiments::bridge::structured::{field_structure, prune_neurons};
use experiments::engine::infer::Engine;
use nerf::field::device;
use nerf::render::renderer::{encode_points, train_grads, DfField, FieldEval};
use nerf::train::fused_step::{train_grads_fused, FusedOptions};
use nerf::{FieldConfig, FieldLayers, Model, Preset, RenderConfig, Scene, Trainer};
use prune::MaskSet;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn shapes() -> Vec<FieldConfig> {
    let shape = |depth, skip| FieldConfig {
        depth,
        width: 16,
        skip,
        ..FieldConfig::default()
    };
    vec![
        shape(1, None),
        shape(3, None),
        shape(3, Some(1)),
        shape(5, Some(4)),
        shape(6, Some(2)),
    ]
}

fn render() -> RenderConfig {
    RenderConfig {
        n_coarse: 8,
        n_fine: 8,
        chunk: 4096,
    }
}

/// A model of `field` whose density starts alive (so gradients reach every layer).
fn model(field: FieldConfig, seed: u64) -> Model {
    let mut m = Model::new(field, seed).unwrap();
    for f in [&mut m.coarse, &mut m.fine] {
        f.params.get_mut("sigma.bias").unwrap().data.fill(0.1);
    }
    m
}

#[test]
fn tensors_init_and_structure_follow_the_description() {
    for cfg in shapes() {
        let layers = FieldLayers::of(&cfg);
        let m = Model::new(cfg, 1).unwrap();
        let names: Vec<String> = m.coarse.params.params.iter().map(|p| p.name.clone()).collect();
        let want: Vec<String> = layers.tensors().into_iter().map(|t| t.0).collect();
        assert_eq!(names, want, "{cfg:?}");
        assert_eq!(cfg.layout(), layers.tensors());
        // Structured pruning sees every layer, the heads unprunable, reading what it reads.
        let st = field_structure(&cfg);
        assert_eq!(st.layers.len(), layers.layers.len());
        for (s, l) in st.layers.iter().zip(&layers.layers) {
            assert_eq!((s.name.as_str(), s.out, s.prunable), (l.name.as_str(), l.out, !l.head));
            let tensors: Vec<&str> = s.blocks.iter().map(|b| b.tensor.as_str()).collect();
            let want: Vec<&str> = l.blocks.iter().map(|b| b.weight.as_str()).collect();
            assert_eq!(tensors, want);
        }
        // Magnitude pruning treats each split layer as one matrix: at 50% every group of
        // blocks loses half its weights together, not each block half of its own.
        let mut f = m.coarse.clone();
        prune_field(&mut f, 0.5, &mut MaskSet::new()).unwrap();
        for l in &layers.layers {
            let (zeros, total) = l.blocks.iter().fold((0, 0), |(z, t), b| {
                let w = &f.params.get(&b.weight).unwrap().data;
                (z + w.iter().filter(|v| **v == 0.0).count(), t + w.len())
            });
            assert_eq!(zeros, total / 2, "{} of {cfg:?}", l.name);
        }
    }
}

/// The largest difference between two fields' outputs (density and colour) at the same
/// samples, relative to the reference's size.
fn field_diff(got: &dyn FieldEval, want: &dyn FieldEval) -> f32 {
    let (per_ray, n_rays) = (9, 60);
    let (pts, view) = common::sample_points(per_ray, n_rays);
    let (x, d) = encode_points(want.config(), &pts, &view, per_ray);
    let (s1, c1) = got.eval(x.clone(), d.clone());
    let (s2, c2) = want.eval(x, d);
    assert!(s2.iter().any(|v| *v > 0.0), "the reference's density is dead");
    let diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() / (1.0 + y.abs()))
            .fold(0.0f32, f32::max)
    };
    diff(&s1, &s2).max(diff(&c1, &c2))
}

#[test]
fn every_forward_pass_computes_the_same_field_on_every_shape() {
    for cfg in shapes() {
        let mut m = model(cfg, 3);
        prune_field(&mut m.coarse, 0.7, &mut MaskSet::new()).unwrap();
        for max_density in [0.0, 1.0] {
            let want = DfField::new(&device(), &m.coarse);
            let diff = field_diff(&Engine::from_field(&m.coarse, max_density), &want);
            assert!(diff < 1e-5, "{cfg:?} at max density {max_density}: {diff}");
        }
        // Half the neurons removed, the compacted (smaller) engine computes the masked field.
        prune_neurons(&mut m.fine, 0.5, &mut MaskSet::new()).unwrap();
        let small = Engine::compacted(&m.fine, 0.0);
        assert!(small.macs_per_sample() < Engine::from_field(&m.fine, 0.0).macs_per_sample());
        let diff = field_diff(&small, &DfField::new(&device(), &m.fine));
        assert!(diff < 1e-5, "{cfg:?} compacted: {diff}");
    }
}

#[test]
fn the_fused_step_gives_dfdx_gradients_on_every_shape() {
    let scene = Scene::load(&common::lego(), "train", 4).unwrap();
    for cfg in shapes() {
        let m = model(cfg, 5);
        let mut nc = Preset::Smoke.config();
        nc.field = cfg;
        nc.render = render();
        nc.train.rays_per_step = 32;
        nc.train.precrop_steps = 0;
        let (rays, target) = Trainer::new(nc, &scene)
            .unwrap()
            .batch(1, &mut ChaCha8Rng::seed_from_u64(2));
        let (near, far) = (scene.near, scene.far);
        let rng = || ChaCha8Rng::seed_from_u64(7);
        let want = train_grads(&device(), &m, &render(), &rays, &target, near, far, &mut rng());
        let opts = FusedOptions::default();
        let (got, _) = train_grads_fused(&m, &render(), &rays, &target, near, far, &mut rng(), &opts);
        assert!(((got.loss - want.loss) / want.loss).abs() < 1e-5, "{cfg:?}: loss");
        for (g, w) in [(&got.coarse, &want.coarse), (&got.fine, &want.fine)] {
            let (g, w) = (g.concat(), w.concat());
            let num: f64 = g.iter().zip(&w).map(|(a, b)| ((a - b) as f64).powi(2)).sum();
            let den: f64 = w.iter().map(|b| (*b as f64).powi(2)).sum();
            let rel = (num / den).sqrt();
            assert!(den > 0.0 && rel < 3e-5, "{cfg:?}: gradient off by {rel:.2e}");
        }
    }
}

/// `field_scope` ranks a layer stored as several blocks (the skip layer's `h` and `x`, the
/// view layer's `h` and `d`) as the one matrix nerf-pytorch stores: with one block's weights
/// far larger than the others', a sparsity that prunes fewer weights than the small blocks
/// hold prunes only small ones, the count exact over the whole layer. Ranked block by block
/// instead, each block would lose its share, the large one too.
#[test]
fn split_layers_are_pruned_as_one_matrix() {
    for cfg in shapes() {
        let layers = FieldLayers::of(&cfg);
        let mut m = Model::new(cfg, 1).unwrap();
        let split: Vec<_> = layers.layers.iter().filter(|l| l.blocks.len() > 1).collect();
        assert!(!split.is_empty(), "{cfg:?}: the view layer at least is split");
        for l in &split {
            let (big, small) = l.blocks.split_first().unwrap();
            for (k, v) in m
                .coarse
                .params
                .get_mut(&big.weight)
                .unwrap()
                .data
                .iter_mut()
                .enumerate()
            {
                *v = 10.0 + k as f32 * 1e-3;
            }
            for b in small {
                for (k, v) in m.coarse.params.get_mut(&b.weight).unwrap().data.iter_mut().enumerate() {
                    *v = 1e-3 + k as f32 * 1e-6;
                }
            }
        }
        // The sparsity that prunes half of the smallest share of small weights any split layer has.
        let sizes: Vec<(String, usize)> = m
            .coarse
            .params
            .params
            .iter()
            .map(|p| (p.name.clone(), p.data.len()))
            .collect();
        let size = |name: &str| sizes.iter().find(|p| p.0 == name).unwrap().1;
        let share = split
            .iter()
            .map(|l| {
                let all: usize = l.blocks.iter().map(|b| size(&b.weight)).sum();
                (all - size(&l.blocks[0].weight)) as f64 / all as f64
            })
            .fold(f64::INFINITY, f64::min);
        let s = share / 2.0;
        let mut masks = MaskSet::new();
        prune_field(&mut m.coarse, s, &mut masks).unwrap();
        for l in &split {
            let pruned = |name: &str| masks.get(name).map_or(0, |mk| mk.pruned_count());
            let all: usize = l.blocks.iter().map(|b| size(&b.weight)).sum();
            assert_eq!(
                pruned(&l.blocks[0].weight),
                0,
                "{cfg:?} {}: the large block lost weights",
                l.name
            );
            let total: usize = l.blocks.iter().map(|b| pruned(&b.weight)).sum();
            assert_eq!(total, (s * all as f64).round() as usize, "{cfg:?} {}", l.name);
        }
    }
}
