//! The fast inference path gives the training-time forward pass's image, dense and sparse.

mod common;

use experiments::bridge::pruning::prune_field;
use experiments::engine::infer::Engine;
use nerf::field::device;
use nerf::render::renderer::{render_rays, render_rays_with};
use nerf::{FieldConfig, Model, Preset, Rays, Scene};
use prune::MaskSet;

/// The smoke preset with 4x64 fields, lego_100's test split at half size, and the rays of
/// one of its views.
fn setup(view: usize) -> (nerf::NerfConfig, Scene, Rays) {
    let mut cfg = Preset::Smoke.config();
    cfg.field = FieldConfig::sized(4, 64);
    let scene = Scene::load(&common::lego(), "test", 2).unwrap();
    let (o, d) = scene.camera.rays(&scene.poses[view]);
    (cfg, scene, Rays { origins: o, dirs: d })
}

/// A checkpoint of `model` at step 0 (fresh optimizer state), as the benchmark loads one.
fn checkpoint(config: nerf::NerfConfig, model: Model) -> nerf::Checkpoint {
    nerf::Checkpoint {
        config,
        adam: [
            nerf::AdamState::new(&model.coarse.params),
            nerf::AdamState::new(&model.fine.params),
        ],
        model,
        step: 0,
    }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    // An empty or cut-short image is not a match.
    assert_eq!(a.len(), b.len(), "image lengths differ");
    assert!(!a.is_empty(), "empty image");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max)
}

#[test]
fn fast_paths_render_the_training_forward_image() {
    let (cfg, scene, rays) = setup(0);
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
        let diff = max_abs_diff(&got.fine, &want.fine);
        assert!(diff < 1e-4, "max |diff| {diff} at max density {max_density}");
        let diff_c = max_abs_diff(&got.coarse, &want.coarse);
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

/// The engine's block-wise encoding gives exactly what encoding first and evaluating gives,
/// over block edges (700 samples: blocks of 256 and a partial one) and rays of 7 samples.
#[test]
fn engine_encodes_block_by_block_exactly() {
    use nerf::render::renderer::{encode_points, FieldEval};
    let (cfg, _, _) = setup(0);
    let mut model = Model::new(cfg.field, 11).unwrap();
    prune_field(model.field_mut("coarse").unwrap(), 0.9, &mut MaskSet::new()).unwrap();
    let (per_ray, n_rays) = (7, 100);
    let (pts, view) = common::sample_points(per_ray, n_rays);
    for (field, density) in [(&model.coarse, 0.5), (&model.fine, 0.0)] {
        let e = Engine::from_field(field, density);
        let (x, d) = encode_points(&field.config, &pts, &view, per_ray);
        let (s1, c1) = e.eval(x, d);
        let (s2, c2) = e.eval_points(&pts, &view, per_ray);
        assert_eq!(s1.len(), per_ray * n_rays);
        assert!(
            s1.iter().zip(&s2).all(|(a, b)| a.to_bits() == b.to_bits()),
            "sigma differs"
        );
        assert!(
            c1.iter().zip(&c2).all(|(a, b)| a.to_bits() == b.to_bits()),
            "rgb differs"
        );
    }
}

/// A structured-pruned field compacted to smaller dense layers renders the masked field's
/// image, with the multiply-adds the removed neurons no longer cost.
#[test]
fn compacted_structured_field_renders_the_masked_image() {
    let (cfg, scene, rays) = setup(1);
    let mut model = Model::new(cfg.field, 5).unwrap();
    for net in ["coarse", "fine"] {
        experiments::bridge::structured::prune_neurons(model.field_mut(net).unwrap(), 0.5, &mut MaskSet::new())
            .unwrap();
    }
    let want = render_rays(&device(), &model, &cfg.render, &rays, scene.near, scene.far);
    let (c, f) = (
        Engine::compacted(&model.coarse, 0.0),
        Engine::compacted(&model.fine, 0.0),
    );
    let got = render_rays_with(&c, &f, &cfg.render, &rays, scene.near, scene.far);
    let diff = max_abs_diff(&got.fine, &want.fine);
    assert!(diff < 1e-4, "max |diff| {diff}");
    // Half the neurons of 64-wide layers: hidden-to-hidden matrices shrink to a quarter.
    let dense = Engine::from_field(&model.coarse, 0.0).macs_per_sample();
    let small = c.macs_per_sample();
    assert!(small * 3 < dense && small * 5 > dense, "{small} of {dense} MACs");
}

/// The sparse export reads back as the model it was written from, shrinks with sparsity
/// (the dense model-only file does not), and refuses a file of another kind.
#[test]
fn sparse_export_round_trips_and_shrinks_with_sparsity() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Preset::Smoke.config();
    cfg.field = FieldConfig::sized(4, 64);
    let mut sizes = Vec::new();
    for s in [0.0, 0.5, 0.9, 0.95] {
        let mut model = Model::new(cfg.field, 1).unwrap();
        if s > 0.0 {
            for net in ["coarse", "fine"] {
                prune_field(model.field_mut(net).unwrap(), s, &mut MaskSet::new()).unwrap();
            }
        }
        // In a folder that does not exist yet.
        let p = dir.path().join("exports").join(format!("m{s}.safetensors"));
        let sparse = experiments::engine::export::save_sparse(&model, &cfg, &p).unwrap();
        let dense =
            experiments::engine::export::save_dense(&model, &dir.path().join(format!("d{s}.safetensors"))).unwrap();
        let (back_cfg, back) = experiments::engine::export::load_sparse(&p).unwrap();
        assert_eq!((back_cfg, &back), (cfg, &model));
        sizes.push((sparse, dense));
    }
    // Dense weights: the sparse file is no larger than the dense one (plus its config).
    assert!(sizes[0].0 < sizes[0].1 + 2048, "{sizes:?}");
    // The dense file is the same size at every sparsity; the sparse one falls with it:
    // at 90%, CSR with u16 indices is 6 bytes a nonzero + 4 a row against 4 a weight,
    // about 0.1 * 6 / 4 = 15% of the weights' bytes (biases and rows add a little).
    assert!(sizes.iter().all(|s| s.1 == sizes[0].1));
    assert!(sizes.windows(2).all(|w| w[1].0 < w[0].0), "{sizes:?}");
    let ratio90 = sizes[2].0 as f64 / sizes[2].1 as f64;
    assert!(
        ratio90 > 0.12 && ratio90 < 0.25,
        "90% sparse file is {ratio90:.3} of dense"
    );
    // A file without the export's metadata (here the dense model-only file) is refused.
    let e = experiments::engine::export::load_sparse(&dir.path().join("d0.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not an exported model"), "{e}");
}

/// The benchmark's interleaved timing: every path renders the same image it would alone, and
/// the dense-path row of a model is the model's own all-dense engine.
#[test]
fn interleaved_paths_time_the_images_they_render() {
    use experiments::engine::timing::{evaluators, time_paths, Path};
    use nerf::render::renderer::FieldEval;
    let (cfg, scene, _) = setup(0);
    let mut model = Model::new(cfg.field, 2).unwrap();
    prune_field(model.field_mut("coarse").unwrap(), 0.9, &mut MaskSet::new()).unwrap();
    let ck = checkpoint(cfg, model);
    let evals: Vec<_> = [Path::Dense, Path::Auto, Path::Dfdx]
        .iter()
        .map(|p| evaluators(*p, &ck, 0.5.into()))
        .collect();
    let pairs: Vec<(&dyn FieldEval, &dyn FieldEval)> = evals.iter().map(|(c, f)| (c.as_ref(), f.as_ref())).collect();
    let timed = time_paths(&pairs, &ck, &scene, 2, true);
    assert_eq!(timed.len(), 3);
    for (t, img) in &timed {
        assert_eq!(img.len(), 3 * scene.pixels());
        // Whatever the machine's speed: every figure measured, and the summary ordered.
        let tt = t.total;
        let all = [tt.min_ms, tt.median_ms, tt.max_ms, t.coarse_ms, t.fine_ms, t.rest_ms];
        assert!(all.iter().all(|v| v.is_finite() && *v >= 0.0), "{t:?}");
        assert!(tt.min_ms <= tt.median_ms && tt.median_ms <= tt.max_ms, "{t:?}");
        assert!(max_abs_diff(img, &timed[2].1) < 1e-4);
    }
    // In one render the networks' spans lie inside the render's own, so their sum cannot
    // exceed it however loaded the machine is (medians of several renders need not add up).
    for (t, _) in time_paths(&pairs, &ck, &scene, 1, false) {
        assert!(t.coarse_ms + t.fine_ms <= t.total.median_ms * (1.0 + 1e-9), "{t:?}");
    }
}

/// A benchmark row times the bf16 paths (dense, and auto) exactly where the CPU has a bf16
/// kernel, and their images then score near the fp32 one's.
#[test]
fn a_benchmark_row_has_a_bf16_time_where_the_cpu_has_the_kernel() {
    use experiments::engine::timing::{bf16_kernel, model_row};
    let (cfg, scene, _) = setup(0);
    let model = Model::new(cfg.field, 2).unwrap();
    let ck = checkpoint(cfg, model);
    let r = model_row(
        "m",
        "dense",
        "-",
        (0.0, 0.0),
        &ck,
        "lego",
        &scene,
        0.3.into(),
        1,
        0.0,
        false,
    );
    assert!(r.dfdx_ms.is_nan() && r.dense_path_ms > 0.0 && r.auto_ms > 0.0);
    if bf16_kernel().is_some() {
        assert!(r.dense_bf16_ms > 0.0 && r.auto_bf16_ms > 0.0, "{r:?}");
        assert!((r.psnr_view0_bf16 - r.psnr_view0).abs() < 0.1, "{r:?}");
        assert!((r.psnr_view0_auto_bf16 - r.psnr_view0).abs() < 0.1, "{r:?}");
    } else {
        assert!(r.dense_bf16_ms.is_nan() && r.psnr_view0_bf16.is_nan(), "{r:?}");
        assert!(r.auto_bf16_ms.is_nan() && r.psnr_view0_auto_bf16.is_nan(), "{r:?}");
    }
}

/// The engine on every fp32 kernel this CPU has renders the training-time forward pass's
/// image to fp32 rounding.
#[test]
fn the_engine_renders_the_forward_image_on_every_fp32_kernel() {
    use nerf::kernels::Kernel;
    let (cfg, scene, rays) = setup(1);
    let model = Model::new(cfg.field, 5).unwrap();
    let want = render_rays(&device(), &model, &cfg.render, &rays, scene.near, scene.far);
    for kernel in Kernel::available() {
        let (c, f) = (
            Engine::from_field(&model.coarse, 0.0).with_kernel(kernel),
            Engine::from_field(&model.fine, 0.0).with_kernel(kernel),
        );
        let got = render_rays_with(&c, &f, &cfg.render, &rays, scene.near, scene.far);
        let diff = max_abs_diff(&got.fine, &want.fine).max(max_abs_diff(&got.coarse, &want.coarse));
        assert!(diff < 1e-4, "{kernel:?}: max |diff| {diff}");
    }
}

/// On the bf16 kernel (AVX512-BF16, where the CPU has it) the engine's field outputs stay
/// within a few percent of fp32's, and do differ (it rounds its operands).
///
/// Images are not compared: a ray whose samples are all but empty takes the colour of its
/// last sample (whose interval is unbounded) at any density above zero and the background's
/// at zero, so a rounding that moves a density of 3e-5 to 0 flips a pixel (seen on this
/// random field: 0.51 against 1.0). The replay's trained models measure the image in `bench`.
#[test]
fn the_bf16_engine_stays_near_the_fp32_one() {
    use nerf::kernels::Kernel;
    use nerf::render::renderer::FieldEval;
    let Some(&bf16) = Kernel::available_bf16().first() else {
        return;
    };
    let (cfg, _, _) = setup(0);
    let model = Model::new(cfg.field, 5).unwrap();
    let (per_ray, n_rays) = (7, 100);
    let (pts, view) = common::sample_points(per_ray, n_rays);
    for field in [&model.coarse, &model.fine] {
        let (s0, c0) = Engine::from_field(field, 0.0).eval_points(&pts, &view, per_ray);
        let (s1, c1) = Engine::from_field(field, 0.0)
            .with_kernel(bf16)
            .eval_points(&pts, &view, per_ray);
        let scale = s0.iter().fold(0.0f32, |a, b| a.max(b.abs()));
        let (ds, dc) = (max_abs_diff(&s0, &s1), max_abs_diff(&c0, &c1));
        // bf16 keeps 8 significant bits (relative rounding at most 2^-9 per operand); over
        // five products that is about 1% of a density's scale (measured: 1.3%), and through
        // the sigmoid (slope at most 1/4) a few 1e-4 of a colour (measured: 3e-4).
        assert!(ds > 0.0 && ds < 0.05 * scale, "sigma: max |diff| {ds} at scale {scale}");
        assert!(dc > 0.0 && dc < 0.01, "rgb: max |diff| {dc}");
    }
}

/// The bf16 sparse kernel (CSR of bf16 weight pairs) gives the dense bf16 kernel's values on
/// the same pruned matrix, bit for bit up to the sign of a zero: both sum the same pairs
/// along the inputs in the same order, the dense one adding exact zeros for the pairs the
/// sparse one skips. Odd and even widths, sample counts with tails, sparsities from none to
/// all, with and without accumulation and ReLU. (Checked to fail: with the pairs' order
/// reversed in `CsrPairs::from_csr`, sums differ in their last bits.)
#[test]
fn the_bf16_sparse_kernel_gives_the_dense_bf16_kernels_values() {
    use nerf::kernels::{Epilogue as KernelEpilogue, Kernel};
    let Some(&bf16) = Kernel::available_bf16().first() else {
        return;
    };
    for (rows, cols, n) in [(7, 63, 100), (64, 64, 256), (3, 27, 17), (128, 127, 300), (1, 256, 1)] {
        for sparsity in [0.0, 0.5, 0.9, 0.97, 1.0] {
            let mut w: Vec<f32> = (0..rows * cols)
                .map(|i| ((i * 2654435761usize) % 1000) as f32 / 250.0 - 2.0)
                .collect();
            let k = prune::prune_count(sparsity, w.len()).unwrap();
            for i in prune::smallest(&w, k) {
                w[i] = 0.0;
            }
            let pairs = prune::CsrPairs::from_csr(&prune::Csr::from_dense(rows, cols, &w));
            let x: Vec<f32> = (0..cols * n).map(|i| ((i * 40503) % 977) as f32 / 97.0 - 5.0).collect();
            let bias: Vec<f32> = (0..rows).map(|r| r as f32 / 7.0 - 0.5).collect();
            for (accumulate, relu) in [(false, true), (true, false)] {
                let y0: Vec<f32> = (0..rows * n).map(|i| (i % 9) as f32 - 4.0).collect();
                let (mut dense, mut sparse) = (y0.clone(), y0.clone());
                let epi = KernelEpilogue {
                    accumulate,
                    bias: None,
                    row_bias: Some(&bias),
                    relu,
                };
                bf16.gemm_nn(rows, n, cols, &w, cols, &x, n, &mut dense, n, epi);
                let ep = prune::Epilogue {
                    bias: Some(&bias),
                    relu,
                };
                prune::spmm_pairs_bias_act(&pairs, &x, n, &mut sparse, accumulate, ep);
                for (i, (d, s)) in dense.iter().zip(&sparse).enumerate() {
                    assert!(
                        d.to_bits() == s.to_bits() || (*d == 0.0 && *s == 0.0),
                        "{rows}x{cols} n {n} at {sparsity}: entry {i}: dense {d} sparse {s}"
                    );
                }
            }
        }
    }
}

/// On the bf16 kernel, an engine whose layers are all bf16 pairs (sparse) computes the same
/// field as one whose layers are all dense bf16, to the bit up to zeros' signs, and stores
/// what it was asked to.
#[test]
fn the_bf16_engine_computes_the_same_field_dense_or_in_pairs() {
    use experiments::engine::calibrate::Storage;
    use nerf::kernels::Kernel;
    use nerf::render::renderer::FieldEval;
    let Some(&bf16) = Kernel::available_bf16().first() else {
        return;
    };
    let (cfg, _, _) = setup(0);
    let mut model = Model::new(cfg.field, 4).unwrap();
    prune_field(model.field_mut("coarse").unwrap(), 0.9, &mut MaskSet::new()).unwrap();
    let (per_ray, n_rays) = (9, 61);
    let (pts, view) = common::sample_points(per_ray, n_rays);
    let dense = Engine::from_field_on(&model.coarse, 0.0, bf16);
    let pairs = Engine::from_field_on(&model.coarse, Storage::Below(1.0), bf16);
    assert!(
        dense.forms().ends_with("dense") && !dense.forms().contains('+'),
        "{}",
        dense.forms()
    );
    assert!(
        pairs.forms().ends_with("pairs") && !pairs.forms().contains('+'),
        "{}",
        pairs.forms()
    );
    let (s0, c0) = dense.eval_points(&pts, &view, per_ray);
    let (s1, c1) = pairs.eval_points(&pts, &view, per_ray);
    for (a, b) in s0.iter().chain(&c0).zip(s1.iter().chain(&c1)) {
        assert!(a.to_bits() == b.to_bits() || (*a == 0.0 && *b == 0.0), "{a} vs {b}");
    }
}
