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

#[test]
fn checkpoint_round_trips_and_refuses_other_architectures() {
    let cfg = Preset::Smoke.config();
    let train = Scene::load(&lego(), "val", 1).unwrap();
    let mut t = Trainer::new(cfg, &train).unwrap();
    t.train_until(2, &mut NoHook, None, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.safetensors");
    t.checkpoint().save(&p).unwrap();
    assert!(!dir.path().join("a.safetensors.tmp").exists(), "temp file left behind");
    assert_eq!(Checkpoint::load(&p).unwrap(), t.checkpoint());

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
