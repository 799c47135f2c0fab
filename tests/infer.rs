//! The fast inference path gives the training-time forward pass's image, dense and sparse.

mod common;

use experiments::infer::Engine;
use experiments::pruning::prune_field;
use nerf::field::device;
use nerf::renderer::{render_rays, render_rays_with};
use nerf::{FieldConfig, Model, Preset, Rays, Scene};
use prune::MaskSet;

#[test]
fn fast_paths_render_the_training_forward_image() {
    let mut cfg = Preset::Smoke.config();
    cfg.field = FieldConfig::sized(4, 64);
    let scene = Scene::load(&common::lego(), "test", 2).unwrap();
    let (o, d) = scene.camera.rays(&scene.poses[0]);
    let rays = Rays { origins: o, dirs: d };
    let mut model = Model::new(cfg.field, 3).unwrap();
    for (s, net) in [(0.9, "coarse"), (0.5, "fine")] {
        prune_field(model.field_mut(net).unwrap(), s, &mut MaskSet::new()).unwrap();
    }
    let want = render_rays(&device(), &model, &cfg.render, &rays, scene.near, scene.far);
    // All dense, all sparse, and the break-even choice (sparse below 50% density).
    for max_density in [0.0, 1.0, 0.5] {
        let (c, f) = (
            Engine::from_field(&model.coarse, max_density),
            Engine::from_field(&model.fine, max_density),
        );
        let got = render_rays_with(&c, &f, &cfg.render, &rays, scene.near, scene.far);
        let diff = got
            .fine
            .iter()
            .zip(&want.fine)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-4, "max |diff| {diff} at max density {max_density}");
        let diff_c = got
            .coarse
            .iter()
            .zip(&want.coarse)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(diff_c < 1e-4, "coarse max |diff| {diff_c}");
    }
    // At 90% the coarse network's weight matrices are stored sparse, the fine's (50%) too
    // under an all-sparse threshold, and none under the dense one.
    assert_eq!(
        Engine::from_field(&model.coarse, 0.5).sparse_layers().0,
        Engine::from_field(&model.coarse, 0.5).sparse_layers().1
    );
    assert_eq!(Engine::from_field(&model.fine, 0.0).sparse_layers().0, 0);
}
