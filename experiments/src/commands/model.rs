//! `train`, `eval`, `render` and `bench-train`: one function per subcommand.

use std::path::Path;
use std::time::Instant;

use crate::engine::infer::evaluate;
use anyhow::{bail, Context, Result};
use nerf::{save_png, Checkpoint, EvalResult, NerfConfig, NoHook, Scene, Trainer};

/// The products' kernel a config's training runs on here.
fn kernel_of(cfg: &NerfConfig) -> String {
    match cfg.train.engine {
        nerf::TrainEngine::Fused => cfg.train.precision.kernel().name().into(),
        // The dfdx reference's layers run on the CPU's fastest fp32 kernel.
        nerf::TrainEngine::Dfdx => {
            format!("dfdx on {}", nerf::field::reference_layer::reference_kernel().name())
        }
    }
}

/// `train`: trains (or resumes) a dense model into `out`.
pub fn train(data: &Path, cfg: NerfConfig, out: &Path, eval: bool, log_every: usize, progress: bool) -> Result<()> {
    // Installed first: a signal from here on checkpoints the step reached.
    let stop = crate::runtime::stop::Stop::on_signals()?;
    let scene = Scene::load(data, "train", cfg.downscale)?;
    let ck_path = out.join("checkpoint.safetensors");
    let mut trainer = if ck_path.is_file() {
        let ck = Checkpoint::load(&ck_path)?;
        if ck.config != cfg {
            bail!(
                "{} was trained with another config; use another --out or delete it",
                ck_path.display()
            );
        }
        eprintln!("resuming from step {}", ck.step);
        Trainer::resume(ck, &scene)
    } else {
        Trainer::new(cfg, &scene)?
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    nerf::write_atomic(&out.join("config.json"), serde_json::to_string_pretty(&cfg)?.as_bytes())?;
    trainer.log_every = log_every;
    trainer.stop = Some(Box::new(move || stop.requested()));
    let t0 = Instant::now();
    let start = trainer.step;
    trainer.train_until(cfg.train.steps, &mut NoHook, Some(&ck_path), progress)?;
    let secs = t0.elapsed().as_secs_f64();
    let rays = (cfg.train.steps - start) * cfg.train.rays_per_step;
    eprintln!(
        "trained {} steps in {secs:.1} s ({:.0} rays/s)",
        cfg.train.steps - start,
        rays as f64 / secs.max(1e-9)
    );
    // What ran, beside the config (the kernel is chosen at run time, so no config holds it).
    let run = serde_json::json!({
        "engine": cfg.train.engine.name(), "precision": cfg.train.precision.name(),
        "kernel": kernel_of(&cfg),
        "threads": rayon::current_num_threads(), "steps_this_run": cfg.train.steps - start,
        "train_sec_this_run": secs,
    });
    nerf::write_atomic(&out.join("run.json"), serde_json::to_string_pretty(&run)?.as_bytes())?;
    if eval {
        let test = Scene::load(data, "test", cfg.downscale)?;
        let (res, _) = evaluate(&trainer.model, &cfg.render, &test, None, progress);
        println!("{}", serde_json::to_string(&res)?);
    }
    Ok(())
}

/// Loads a checkpoint and a split of the scene it was trained at, and evaluates it.
fn load_and_evaluate(
    checkpoint: &Path,
    data: &Path,
    split: &str,
    progress: bool,
) -> Result<(Scene, EvalResult, Vec<Vec<f32>>)> {
    let ck = Checkpoint::load(checkpoint)?;
    let scene = Scene::load(data, split, ck.config.downscale)?;
    let (res, images) = evaluate(&ck.model, &ck.config.render, &scene, None, progress);
    Ok((scene, res, images))
}

/// `eval`: scores a checkpoint on a split; prints one JSON line.
pub fn eval(checkpoint: &Path, data: &Path, split: &str, progress: bool) -> Result<()> {
    let (_, res, _) = load_and_evaluate(checkpoint, data, split, progress)?;
    println!("{}", serde_json::to_string(&res)?);
    Ok(())
}

/// `render`: writes `out/<split>_<view>.png` for every view, with PSNR in a caption file.
pub fn render(checkpoint: &Path, data: &Path, split: &str, out: &Path, progress: bool) -> Result<()> {
    let (scene, res, images) = load_and_evaluate(checkpoint, data, split, progress)?;
    let (w, h) = (scene.camera.width, scene.camera.height);
    let mut captions = String::new();
    for (m, img) in res.views.iter().zip(&images) {
        let name = format!("{split}_{:03}.png", m.view);
        save_png(&out.join(&name), img, w, h)?;
        captions.push_str(&format!("{name}\tpsnr {:.2}\tssim {:.4}\n", m.psnr, m.ssim));
    }
    nerf::write_atomic(&out.join("captions.tsv"), captions.as_bytes())?;
    println!("{}", serde_json::to_string(&res)?);
    Ok(())
}

/// `bench`: rays per second of the training step at a config.
pub fn bench_train(data: &Path, mut cfg: NerfConfig, steps: usize, block_samples: Option<usize>) -> Result<()> {
    // A timing judges no model: `--steps` scales the schedule, the collapse check with it, and
    // a few dozen steps of a preset are still near white, which is not a failure here.
    cfg.train.collapse_check_step = 0;
    let scene = Scene::load(data, "train", cfg.downscale)?;
    let mut trainer = Trainer::new(cfg, &scene)?;
    if let Some(b) = block_samples {
        anyhow::ensure!(b > 0, "--block-samples must be positive");
        trainer.block_samples = b;
    }
    for _ in 0..3 {
        trainer.step(&mut NoHook)?;
    }
    let mut times = Vec::with_capacity(steps);
    for _ in 0..steps {
        let t = Instant::now();
        trainer.step(&mut NoHook)?;
        times.push(t.elapsed().as_secs_f64());
    }
    // The split comes from steps of their own: reading the clocks must not slow the timed ones.
    trainer.profile = true;
    let mut split = crate::engine::train_cost::TrainSplit::default();
    let profiled = steps.clamp(1, 5);
    for _ in 0..profiled {
        let t = Instant::now();
        trainer.step(&mut NoHook)?;
        let wall = t.elapsed().as_secs_f64();
        split.add(wall, trainer.last_profile.as_ref(), rayon::current_num_threads());
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let med = times[times.len() / 2];
    let rays = cfg.train.rays_per_step as f64;
    let flop = crate::engine::train_cost::train_flop_per_step(&cfg);
    let kernel = kernel_of(&cfg);
    // The machine's product rate at this width on the kernel the step ran (for bf16 without
    // a bf16 kernel, the fp32 kernel that runs on the rounded operands), after the timed steps.
    let rate = crate::engine::train_cost::product_rate(cfg.train.precision.kernel(), cfg.field.width, 1.0);
    let products_share = split.share_of_products();
    let products_gflops = products_share.map(|s| flop / (s * med) / 1e9);
    println!(
        "{}",
        serde_json::json!({
            "field": cfg.field.describe(), "n_coarse": cfg.render.n_coarse, "n_fine": cfg.render.n_fine,
            "rays_per_step": cfg.train.rays_per_step, "median_sec_per_step": med,
            "min_sec_per_step": times[0], "max_sec_per_step": times[times.len() - 1],
            "rays_per_sec": rays / med, "threads": rayon::current_num_threads(),
            "engine": cfg.train.engine.name(), "precision": cfg.train.precision.name(), "kernel": kernel,
            "gflop_per_step": flop / 1e9, "block_samples": trainer.block_samples, "gflops": flop / med / 1e9,
            "split": split.shares(),
            "product_rate_gflops": rate, "products_gflops": products_gflops,
            "share_of_product_rate": products_gflops.map(|g| g / rate),
        })
    );
    Ok(())
}

/// `export`: a checkpoint's model, sparse (or dense), without the optimizer state.
pub fn export(checkpoint: &Path, out: &Path, dense: bool) -> Result<()> {
    let ck = nerf::Checkpoint::load(checkpoint)?;
    let bytes = if dense {
        crate::engine::export::save_dense(&ck.model, out)?
    } else {
        crate::engine::export::save_sparse(&ck.model, &ck.config, out)?
    };
    let c = crate::bridge::pruning::cost(&ck.model, ck.config.render.n_coarse, ck.config.render.n_fine);
    println!(
        "{}",
        serde_json::json!({
            "out": out.display().to_string(), "bytes": bytes,
            "checkpoint_bytes": std::fs::metadata(checkpoint)?.len(),
            "nonzero_params": c.nonzero_params, "removed_frac": c.removed_frac,
        })
    );
    Ok(())
}
