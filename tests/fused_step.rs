//! The fused training step against the dfdx reference: the same loss and gradients for every
//! shape a preset or the capacity sweep trains (depth with and without the skip, both heads,
//! widths 4 to 256), on every kernel this CPU has; bf16 within its stated bound; the same
//! result on every run.

use std::path::{Path, PathBuf};

use nerf::field::device;
use nerf::kernels::Kernel;
use nerf::render::renderer::{train_grads, StepGrads};
use nerf::train::fused_step::{train_grads_fused, FusedOptions, Precision};
use nerf::{FieldConfig, Model, NerfConfig, Preset, RenderConfig, Scene, Trainer};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn lego() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/lego_100")
}

/// A model of `field` whose density starts alive (so every gradient is non-zero).
fn model(field: FieldConfig, seed: u64) -> Model {
    let mut m = Model::new(field, seed).unwrap();
    for f in [&mut m.coarse, &mut m.fine] {
        f.params.get_mut("sigma.bias").unwrap().data.fill(0.1);
    }
    m
}

/// ||a - b|| / ||b|| over one tensor.
fn rel(a: &[f32], b: &[f32]) -> f64 {
    // An empty or short gradient is not a match.
    assert_eq!(a.len(), b.len(), "gradient lengths differ");
    assert!(!b.is_empty(), "empty gradient");
    let num: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (num / den.max(1e-30)).sqrt()
}

/// The worst relative error over both fields' tensors, and the tensor it is on.
fn worst(got: &StepGrads, want: &StepGrads, m: &Model) -> (f64, String) {
    let names = m.coarse.params.params.iter().map(|p| format!("coarse {}", p.name));
    let names = names.chain(m.fine.params.params.iter().map(|p| format!("fine {}", p.name)));
    assert_eq!(
        (got.coarse.len(), got.fine.len()),
        (want.coarse.len(), want.fine.len()),
        "tensor counts differ"
    );
    assert_eq!(
        got.coarse.len() + got.fine.len(),
        names.clone().count(),
        "a tensor per parameter"
    );
    let pairs = got
        .coarse
        .iter()
        .zip(&want.coarse)
        .chain(got.fine.iter().zip(&want.fine));
    pairs
        .zip(names)
        .map(|((g, w), n)| (rel(g, w), n))
        .fold((0.0, String::new()), |a, b| if b.0 > a.0 { b } else { a })
}

struct Case {
    field: FieldConfig,
    render: RenderConfig,
    rays: usize,
}

fn cases() -> Vec<Case> {
    let rc = |nc, nf| RenderConfig {
        n_coarse: nc,
        n_fine: nf,
        chunk: 4096,
    };
    vec![
        // smoke: 2x32, no skip.
        Case {
            field: Preset::Smoke.config().field,
            render: Preset::Smoke.config().render,
            rays: 64,
        },
        // reduced: 4x64, skip at 2.
        Case {
            field: Preset::Reduced.config().field,
            render: Preset::Reduced.config().render,
            rays: 48,
        },
        // The capacity sweep's extremes and the paper's depth: 4x16, 4x128, 8x256 (skip at 4).
        Case {
            field: FieldConfig::sized(4, 16),
            render: rc(16, 32),
            rays: 40,
        },
        Case {
            field: FieldConfig::sized(4, 128),
            render: rc(32, 64),
            rays: 24,
        },
        Case {
            field: FieldConfig::sized(8, 256),
            render: rc(16, 32),
            rays: 12,
        },
        // (Appended, so the cases above keep their seeds.) Sizes the capacity sweep's descent reaches, on the AVX2 kernel's narrow tiles:
        // 4x8 and 2x4.
        Case {
            field: FieldConfig::sized(4, 8),
            render: rc(16, 32),
            rays: 40,
        },
        Case {
            field: FieldConfig::sized(2, 4),
            render: rc(8, 16),
            rays: 40,
        },
    ]
}

fn batch(scene: &Scene, case: &Case, seed: u64) -> (nerf::Rays, Vec<f32>) {
    let mut cfg: NerfConfig = Preset::Reduced.config();
    cfg.field = case.field;
    cfg.render = case.render;
    cfg.train.rays_per_step = case.rays;
    cfg.train.precrop_steps = 0;
    let t = Trainer::new(cfg, scene).unwrap();
    t.batch(1, &mut ChaCha8Rng::seed_from_u64(seed))
}

/// The two paths agree to fp32 rounding: the loss to 1e-5 relative, each field's whole
/// gradient (all its tensors as one vector) to 3e-5 relative, each tensor to 2e-3.
///
/// Why not every tensor to 1e-5: the paths sum in different orders, so a pre-activation
/// within rounding of zero can land on either side of a ReLU, which switches that sample's
/// gradient through that unit on or off; one such switch among a block's ~10^5 unit-samples
/// moves a trunk weight's gradient by ~1e-4 relative. Measured at the reduced shape (4x64,
/// 48 rays): every coarse tensor and the fine heads within 1e-6, the fine trunk 1e-4 to
/// 5e-4, the fine field as a whole 9.6e-6; dfdx on one thread against dfdx on two: 0.
fn assert_agree(got: &StepGrads, want: &StepGrads, m: &Model, what: &str) {
    assert!(
        ((got.loss - want.loss) / want.loss).abs() < 1e-5,
        "{what}: loss {} vs {}",
        got.loss,
        want.loss
    );
    for (field, g, w) in [("coarse", &got.coarse, &want.coarse), ("fine", &got.fine, &want.fine)] {
        let e = rel(&g.concat(), &w.concat());
        assert!(e < 3e-5, "{what}: {field} gradient off by {e:.2e} (relative)");
    }
    let (err, at) = worst(got, want, m);
    assert!(err < 2e-3, "{what}: gradient of {at} off by {err:.2e} (relative)");
}

/// Both paths on one case: (fused, dfdx, model).
fn both(scene: &Scene, case: &Case, seed: u64, opts: &FusedOptions) -> (StepGrads, StepGrads, Model) {
    let m = model(case.field, seed);
    let (rays, target) = batch(scene, case, seed);
    let (near, far) = (scene.near, scene.far);
    let want = train_grads(
        &device(),
        &m,
        &case.render,
        &rays,
        &target,
        near,
        far,
        &mut ChaCha8Rng::seed_from_u64(7),
    );
    let (got, _) = train_grads_fused(
        &m,
        &case.render,
        &rays,
        &target,
        near,
        far,
        &mut ChaCha8Rng::seed_from_u64(7),
        opts,
    );
    (got, want, m)
}

/// Small blocks, so that a worker's range of rays spans several.
fn small_blocks(kernel: Kernel, precision: Precision) -> FusedOptions {
    FusedOptions {
        kernel,
        precision,
        block_samples: 100,
        ..FusedOptions::default()
    }
}

#[test]
fn fused_fp32_gradients_equal_dfdx_on_every_shape_and_kernel() {
    // With no importance samples the fine field runs on the coarse depths, which both paths
    // draw identically: every gradient of both fields must agree to fp32 rounding.
    let scene = Scene::load(&lego(), "train", 1).unwrap();
    for (i, mut case) in cases().into_iter().enumerate() {
        case.render.n_fine = 0;
        for kernel in Kernel::available() {
            let (got, want, m) = both(&scene, &case, i as u64, &small_blocks(kernel, Precision::Fp32));
            let what = format!("{} {}", case.field.describe(), kernel.name());
            assert_agree(&got, &want, &m, &what);
        }
    }
}

#[test]
fn with_importance_sampling_the_coarse_gradients_and_the_loss_still_agree() {
    // The fine depths are drawn from the coarse weights, which the two paths round
    // differently (1e-7): the encoding's top frequency multiplies a depth's change by 2^9,
    // and the density gradient of a sample scales with the gap to the next one, so the fine
    // field's gradient may differ by more than rounding. The coarse field's does not depend
    // on those depths.
    let scene = Scene::load(&lego(), "train", 1).unwrap();
    for (i, case) in cases().into_iter().enumerate() {
        let kernel = Kernel::detect();
        let (got, want, _) = both(&scene, &case, i as u64, &small_blocks(kernel, Precision::Fp32));
        let what = case.field.describe();
        assert!(
            ((got.loss - want.loss) / want.loss).abs() < 1e-5,
            "{what}: loss {} vs {}",
            got.loss,
            want.loss
        );
        let e = rel(&got.coarse.concat(), &want.coarse.concat());
        assert!(e < 3e-5, "{what}: coarse gradient off by {e:.2e}");
        let e = rel(&got.fine.concat(), &want.fine.concat());
        eprintln!("{what}: fine {e:.2e}");
        assert!(e < 1e-3, "{what}: fine gradient off by {e:.2e}");
    }
}

#[test]
fn bf16_gradients_stay_within_their_bound_of_fp32() {
    let scene = Scene::load(&lego(), "train", 1).unwrap();
    for (i, mut case) in cases().into_iter().enumerate() {
        case.render.n_fine = 0;
        let m = model(case.field, i as u64);
        let (rays, target) = batch(&scene, &case, i as u64);
        let run = |k, p| {
            let o = small_blocks(k, p);
            train_grads_fused(
                &m,
                &case.render,
                &rays,
                &target,
                scene.near,
                scene.far,
                &mut ChaCha8Rng::seed_from_u64(7),
                &o,
            )
            .0
        };
        let f = run(Kernel::detect(), Precision::Fp32);
        // bf16 by rounding passes before an fp32 kernel, and on the CPU's bf16 kernel.
        for kernel in std::iter::once(Kernel::detect()).chain(Kernel::available_bf16()) {
            let b = run(kernel, Precision::Bf16);
            // bf16 keeps 8 significant bits: rounding an operand moves it by at most u = 2^-9
            // relative, so each product of two rounded operands moves by at most 2u (to first
            // order). A gradient passes through the forward chain (depth trunk layers, the
            // feature, view and rgb layers) and back through it: at most 2 (depth + 3) products,
            // so at most 2u * 2 (depth + 3) relative. (Measured: 2e-3 to 2.5e-2, against bounds
            // of 5.5e-2 at depth 4 and 8.6e-2 at depth 8.)
            let u = 2f64.powi(-9);
            let bound = 2.0 * u * 2.0 * (case.field.depth + 3) as f64;
            assert!(
                ((b.loss - f.loss) / f.loss).abs() < 2.0 * u as f32,
                "{}: loss {} vs {}",
                case.field.describe(),
                b.loss,
                f.loss
            );
            for (field, g, w) in [("coarse", &b.coarse, &f.coarse), ("fine", &b.fine, &f.fine)] {
                let e = rel(&g.concat(), &w.concat());
                assert!(
                    e < bound,
                    "{} {field}: bf16 off fp32 by {e:.2e}, bound {bound:.2e}",
                    case.field.describe()
                );
                // And bf16 does round: it is not fp32 under another name.
                assert!(
                    e > 1e-4,
                    "{} {field}: bf16 equals fp32 ({e:.2e})",
                    case.field.describe()
                );
            }
        }
    }
}

#[test]
fn the_bf16_kernel_computes_the_step_of_the_rounding_passes() {
    // Both round every product operand to bf16 and sum in fp32; they differ in the order of
    // the sums (the bf16 kernel adds two products before its lane), so an activation may
    // differ in its last fp32 bit, and where that straddles a bf16 rounding boundary its
    // rounded operand moves by one bf16 step (2^-8 relative). (Measured on an AMD EPYC with
    // AVX512-BF16: whole fields 1e-8 to 9.7e-5, the worst at 4x64's coarse field; single
    // tensors up to 1.7e-4. Bound 1e-3.)
    let scene = Scene::load(&lego(), "train", 1).unwrap();
    for kernel in Kernel::available_bf16() {
        for (i, mut case) in cases().into_iter().enumerate() {
            case.render.n_fine = 0;
            let (got, want, m) = (
                both(&scene, &case, i as u64, &small_blocks(kernel, Precision::Bf16)).0,
                both(
                    &scene,
                    &case,
                    i as u64,
                    &small_blocks(Kernel::detect(), Precision::Bf16),
                )
                .0,
                model(case.field, i as u64),
            );
            let what = format!("{} {}", case.field.describe(), kernel.name());
            let (err, at) = worst(&got, &want, &m);
            let whole = [("coarse", &got.coarse, &want.coarse), ("fine", &got.fine, &want.fine)]
                .map(|(f, g, w)| (f, rel(&g.concat(), &w.concat())));
            eprintln!("{what}: {whole:?}, worst tensor {at} {err:.2e}");
            assert!(
                ((got.loss - want.loss) / want.loss).abs() < 1e-5,
                "{what}: loss {} vs {}",
                got.loss,
                want.loss
            );
            for (field, e) in whole {
                assert!(e < 1e-3, "{what}: {field} gradient off by {e:.2e}");
            }
        }
    }
}

#[test]
fn a_step_is_the_same_on_every_run() {
    let scene = Scene::load(&lego(), "train", 1).unwrap();
    let case = cases().remove(1);
    for p in [Precision::Fp32, Precision::Bf16] {
        let a = both(&scene, &case, 3, &small_blocks(p.kernel(), p)).0;
        let b = both(&scene, &case, 3, &small_blocks(p.kernel(), p)).0;
        assert_eq!(a.loss.to_bits(), b.loss.to_bits());
        assert_eq!(a.coarse, b.coarse);
        assert_eq!(a.fine, b.fine);
    }
}
