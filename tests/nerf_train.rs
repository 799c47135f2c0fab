//! Training end to end at the smoke preset: PSNR rises, a resumed run equals an
//! uninterrupted one, checkpoints round-trip and refuse another architecture.

use std::path::{Path, PathBuf};

use nerf::eval::evaluate;
use nerf::field::device;
use nerf::{Checkpoint, FieldConfig, NerfError, NoHook, Preset, Scene, Trainer};

fn lego() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/lego_100")
}

#[test]
fn smoke_training_raises_psnr() {
    let cfg = Preset::Smoke.config();
    let train = Scene::load(&lego(), "train", cfg.downscale).unwrap();
    let test = Scene::load(&lego(), "test", cfg.downscale).unwrap();
    let mut t = Trainer::new(cfg, &train).unwrap();
    let dev = device();
    let (before, _) = evaluate(&dev, &t.model, &cfg.render, &test, Some(3), false);
    t.train_until(cfg.train.steps, &mut NoHook, None, false).unwrap();
    let (after, _) = evaluate(&dev, &t.model, &cfg.render, &test, Some(3), false);
    // The all-white image scores 9.50 dB; a learning run must clear it by a margin.
    assert!(
        after.mean_psnr > before.mean_psnr + 1.0,
        "{} -> {}",
        before.mean_psnr,
        after.mean_psnr
    );
    assert!(
        after.mean_psnr > test.white_psnr() + 1.0,
        "psnr {} vs white {}",
        after.mean_psnr,
        test.white_psnr()
    );
    assert!(after.mean_ssim > 0.0 && after.mean_ssim <= 1.0);
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    let mut cfg = Preset::Smoke.config();
    cfg.train.steps = 12;
    cfg.train.precrop_steps = 6; // the switch from centre crop to whole images falls in the middle
    let train = Scene::load(&lego(), "train", 1).unwrap();
    let mut whole = Trainer::new(cfg, &train).unwrap();
    whole.train_until(12, &mut NoHook, None, false).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck.safetensors");
    let mut first = Trainer::new(cfg, &train).unwrap();
    first.train_until(5, &mut NoHook, Some(&ck), false).unwrap();
    drop(first);
    let mut second = Trainer::resume(Checkpoint::load(&ck).unwrap(), &train);
    assert_eq!(second.step, 5);
    second.train_until(12, &mut NoHook, None, false).unwrap();
    assert_eq!(second.model, whole.model, "parameters differ after resuming");
    assert_eq!(second.adam, whole.adam, "optimizer state differs after resuming");
}

/// A run asked to stop (as Ctrl-C asks `train`) checkpoints the step it reached and returns
/// `Stopped`; resumed from there it ends exactly where an uninterrupted run ends.
#[test]
fn a_stopped_run_checkpoints_its_step_and_resumes_exactly() {
    let mut cfg = Preset::Smoke.config();
    cfg.train.steps = 10;
    let train = Scene::load(&lego(), "train", 2).unwrap();
    let mut whole = Trainer::new(cfg, &train).unwrap();
    whole.train_until(10, &mut NoHook, None, false).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck.safetensors");
    let mut first = Trainer::new(cfg, &train).unwrap();
    let asked = std::sync::atomic::AtomicUsize::new(0);
    let asked = std::sync::Arc::new(asked);
    let counter = asked.clone();
    // Answers "stop" on its fourth question: after step 4.
    first.stop = Some(Box::new(move || {
        counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst) == 3
    }));
    let e = first.train_until(10, &mut NoHook, Some(&ck), false).unwrap_err();
    assert!(matches!(e, NerfError::Stopped { step: 4 }), "{e}");
    assert_eq!(asked.load(std::sync::atomic::Ordering::SeqCst), 4);
    let mut second = Trainer::resume(Checkpoint::load(&ck).unwrap(), &train);
    assert_eq!(second.step, 4);
    second.train_until(10, &mut NoHook, None, false).unwrap();
    assert_eq!(second.model, whole.model, "parameters differ after a stop");
    assert_eq!(second.adam, whole.adam, "optimizer state differs after a stop");
}

#[test]
fn checkpoint_round_trips_and_refuses_other_architectures() {
    let cfg = Preset::Smoke.config();
    let train = Scene::load(&lego(), "val", 1).unwrap();
    let mut t = Trainer::new(cfg, &train).unwrap();
    t.train_until(2, &mut NoHook, None, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.safetensors");
    t.checkpoint().save(&p).unwrap();
    assert_eq!(
        names_in(dir.path()),
        vec!["a.safetensors".to_string()],
        "temp file left behind"
    );
    assert_eq!(Checkpoint::load(&p).unwrap(), t.checkpoint());
    // The same checkpoint saved again is the same file, header included (safetensors
    // writes its metadata map in hash order; the header is rewritten sorted).
    let bytes = std::fs::read(&p).unwrap();
    for i in 0..8 {
        let q = dir.path().join(format!("again{i}.safetensors"));
        t.checkpoint().save(&q).unwrap();
        assert_eq!(std::fs::read(&q).unwrap(), bytes, "save {i} differs");
    }

    // A checkpoint whose tensors do not match the architecture its config names.
    let mut other = t.checkpoint();
    other.config.field = FieldConfig::sized(2, 64);
    other.save(&p).unwrap();
    let e = Checkpoint::load(&p).unwrap_err();
    assert!(matches!(e, NerfError::Architecture { .. }), "{e}");
    assert!(e.to_string().contains("pts.0.weight"), "{e}");

    std::fs::write(&p, b"not a checkpoint").unwrap();
    assert!(matches!(
        Checkpoint::load(&p).unwrap_err(),
        NerfError::Checkpoint { .. }
    ));
    assert!(matches!(
        Checkpoint::load(&dir.path().join("missing")).unwrap_err(),
        NerfError::Checkpoint { .. }
    ));
}

#[test]
fn a_training_run_is_deterministic() {
    let mut cfg = Preset::Smoke.config();
    cfg.train.steps = 4;
    let train = Scene::load(&lego(), "val", 1).unwrap();
    let run = || {
        let mut t = Trainer::new(cfg, &train).unwrap();
        t.train_until(4, &mut NoHook, None, false).unwrap();
        t.model
    };
    assert_eq!(run(), run());
}

#[test]
fn paper_preset_is_the_papers_setting_and_starts_and_checkpoints() {
    let cfg = Preset::Paper.config();
    // The paper (Sec. 4.1) and nerf-pytorch: 8x256 with the skip at 4, 64 + 128 samples,
    // 4096 rays, 200k steps, lr 5e-4 decayed 10x over 250k steps, full resolution.
    assert_eq!((cfg.field.depth, cfg.field.width, cfg.field.skip), (8, 256, Some(4)));
    assert_eq!(
        (cfg.render.n_coarse, cfg.render.n_fine, cfg.train.rays_per_step),
        (64, 128, 4096)
    );
    assert_eq!(
        (cfg.train.steps, cfg.train.lr_decay_steps, cfg.downscale),
        (200_000, 250_000, 1)
    );
    assert_eq!(cfg.train.lr, 5e-4);
    // One step of the 8x256 networks (on 32 rays, to stay fast), then a checkpoint round trip.
    let mut small = cfg;
    small.train.rays_per_step = 32;
    let train = Scene::load(&lego(), "val", 1).unwrap();
    let mut t = Trainer::new(small, &train).unwrap();
    let s = t.step(&mut NoHook).unwrap();
    assert!(s.loss.is_finite());
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("paper.safetensors");
    t.checkpoint().save(&p).unwrap();
    let back = Checkpoint::load(&p).unwrap();
    assert_eq!(back.step, 1);
    assert_eq!(back.model, t.model);
}

/// Fraction of samples in a cube where a field's density is positive at initialisation.
fn alive_density(field: &nerf::Field) -> f64 {
    use nerf::render::renderer::{DfField, FieldEval};
    let n = 2048;
    let pts: Vec<f32> = (0..3 * n).map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0) * 1.5).collect();
    let f = DfField::new(&nerf::field::device(), field);
    let (sigma, _) = f.eval_points(&pts, &[0.0, 0.0, 1.0], n);
    sigma.iter().filter(|&&s| s > 0.0).count() as f64 / n as f64
}

/// The mechanism behind the capacity sweep's depth-8 collapses: at depth 8 the density
/// head starts dead on every sample when its random bias is negative (seed 0's fine field,
/// whose seed is 1), so it never gets a gradient; `sigma_bias_init` starts it alive.
#[test]
fn sigma_bias_init_keeps_a_deep_fields_density_alive() {
    let mut cfg = Preset::Reduced.config();
    cfg.field = FieldConfig::sized(8, 64);
    let train = Scene::load(&lego(), "val", 1).unwrap();
    let t = Trainer::new(cfg, &train).unwrap();
    assert!(t.model.fine.params.get("sigma.bias").unwrap().data[0] < 0.0);
    assert_eq!(
        alive_density(&t.model.fine),
        0.0,
        "the default init starts this field dead"
    );
    assert_eq!(alive_density(&t.model.coarse), 1.0, "and its coarse field alive");
    cfg.train.sigma_bias_init = Some(0.1);
    let t = Trainer::new(cfg, &train).unwrap();
    assert_eq!(alive_density(&t.model.fine), 1.0);
    assert_eq!(alive_density(&t.model.coarse), 1.0);
}

#[test]
fn a_failed_atomic_write_names_the_file_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    // The target is a folder: the final rename fails after the bytes were written.
    let target = dir.path().join("cell.json");
    std::fs::create_dir(&target).unwrap();
    let err = nerf::write_atomic(&target, b"{}").unwrap_err().to_string();
    assert!(err.contains("cell.json"), "{err}");
    assert_eq!(
        names_in(dir.path()),
        vec!["cell.json".to_string()],
        "a partial file was left"
    );
    // The same through prune's writer.
    let err = prune::write_atomic(&target, b"{}").unwrap_err().to_string();
    assert!(err.contains("cell.json"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

/// Written results get the mode a plain `File::create` gives them (the umask's), not the
/// temporary file's private 0600: a result others should read is readable after the rename
/// (checked to fail with tempfile's default).
#[cfg(unix)]
#[test]
fn an_atomic_write_leaves_the_file_with_a_plain_files_mode() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain");
    std::fs::write(&plain, b"x").unwrap();
    let want = std::fs::metadata(&plain).unwrap().permissions().mode() & 0o777;
    for (name, write) in [
        (
            "nerf",
            &(|p: &std::path::Path| nerf::write_atomic(p, b"{}").unwrap()) as &dyn Fn(&std::path::Path),
        ),
        ("prune", &|p: &std::path::Path| prune::write_atomic(p, b"{}").unwrap()),
    ] {
        let p = dir.path().join(name);
        write(&p);
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            want,
            "{name}"
        );
    }
}

/// The names of the entries of `dir`.
fn names_in(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect()
}

/// A step hook sees the gradients Adam applies: at the first step Adam moves each weight by
/// `lr * g / (|g| + eps)` (its moments hold only this gradient), so every weight with a
/// clear gradient moves by about the learning rate against the gradient's sign. Both engines.
#[test]
fn a_step_hook_sees_the_gradients_adam_applies() {
    #[derive(Default)]
    struct Seen {
        before: Vec<Vec<f32>>,
        grads: Vec<Vec<f32>>,
        after: Vec<Vec<f32>>,
    }
    impl nerf::StepHook for Seen {
        fn before_step(&mut self, _: usize, m: &mut nerf::Model) {
            self.before = m.fine.params.params.iter().map(|p| p.data.clone()).collect();
        }
        fn after_backward(&mut self, _: usize, _: &nerf::Model, _coarse: &[Vec<f32>], fine: &[Vec<f32>]) {
            self.grads = fine.to_vec();
        }
        fn after_update(&mut self, _: usize, m: &mut nerf::Model) {
            self.after = m.fine.params.params.iter().map(|p| p.data.clone()).collect();
        }
    }
    for engine in [nerf::TrainEngine::Fused, nerf::TrainEngine::Dfdx] {
        let mut cfg = Preset::Smoke.config();
        cfg.train.engine = engine;
        let train = Scene::load(&lego(), "train", cfg.downscale).unwrap();
        let mut t = Trainer::new(cfg, &train).unwrap();
        let lr = t.lr(0);
        let mut seen = Seen::default();
        t.step(&mut seen).unwrap();
        assert_eq!(
            seen.grads.len(),
            seen.before.len(),
            "{engine:?}: one gradient per parameter"
        );
        let mut checked = 0;
        for ((b, a), g) in seen.before.iter().zip(&seen.after).zip(&seen.grads) {
            assert_eq!((b.len(), a.len()), (g.len(), g.len()), "{engine:?}");
            for ((&b, &a), &g) in b.iter().zip(a).zip(g) {
                if g.abs() > 1e-5 {
                    let moved = b - a;
                    assert!(
                        (moved - lr * g.signum()).abs() < 0.01 * lr,
                        "{engine:?}: gradient {g:e} but the weight moved {moved:e} (lr {lr:e})"
                    );
                    checked += 1;
                }
            }
        }
        assert!(
            checked > 1000,
            "{engine:?}: only {checked} weights with a clear gradient"
        );
    }
}
