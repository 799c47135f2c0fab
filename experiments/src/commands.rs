//! One function per subcommand; `main` only parses and dispatches.

use std::path::Path;
use std::time::Instant;

use crate::cli::ConfigArgs;
use crate::infer::evaluate;
use anyhow::{bail, Context, Result};
use nerf::{save_png, Checkpoint, EvalResult, FieldConfig, NerfConfig, NoHook, Preset, Scene, Trainer};

/// The preset named in `args` with the overrides applied.
///
/// Overriding the step count scales the learning-rate decay (and the precrop and collapse
/// checks) by the same factor, so the schedule keeps its shape.
pub fn config_from(args: &ConfigArgs) -> Result<NerfConfig> {
    let preset: Preset = args.preset.parse()?;
    let mut cfg = preset.config();
    if args.width.is_some() || args.depth.is_some() {
        let f = cfg.field;
        cfg.field = FieldConfig {
            pos_freqs: f.pos_freqs,
            dir_freqs: f.dir_freqs,
            ..FieldConfig::sized(args.depth.unwrap_or(f.depth), args.width.unwrap_or(f.width))
        };
    }
    if let Some(s) = args.steps {
        let t = &mut cfg.train;
        let scale = |v: usize| (v as f64 * s as f64 / t.steps as f64).round() as usize;
        t.lr_decay_steps = scale(t.lr_decay_steps).max(1);
        t.precrop_steps = scale(t.precrop_steps);
        t.collapse_check_step = scale(t.collapse_check_step);
        t.checkpoint_every = scale(t.checkpoint_every);
        t.steps = s;
    }
    cfg.render.n_coarse = args.nc.unwrap_or(cfg.render.n_coarse);
    cfg.render.n_fine = args.nf.unwrap_or(cfg.render.n_fine);
    cfg.train.rays_per_step = args.rays.unwrap_or(cfg.train.rays_per_step);
    cfg.train.seed = args.seed.unwrap_or(cfg.train.seed);
    if let Some(b) = args.sigma_bias_init {
        if !b.is_finite() {
            bail!("--sigma-bias-init must be a finite number, not {b}");
        }
        cfg.train.sigma_bias_init = Some(b);
    }
    if let Some(m) = args.collapse_margin_db {
        if !(m.is_finite() && m >= 0.0) {
            bail!("--collapse-margin-db must be a finite number of dB at least 0, not {m}");
        }
        cfg.train.collapse_margin_db = m;
    }
    cfg.train.engine = args.engine;
    cfg.train.precision = args.precision;
    if cfg.train.engine == nerf::fast::Engine::Dfdx && cfg.train.precision != nerf::fast::Precision::Fp32 {
        bail!("--precision bf16 needs --engine fused (dfdx computes in fp32)");
    }
    cfg.field.validate()?;
    if cfg.render.n_coarse < 3 || cfg.train.rays_per_step == 0 || cfg.train.steps == 0 {
        bail!("need at least 3 coarse samples, 1 ray per step and 1 step");
    }
    Ok(cfg)
}

/// The products' kernel a config's training runs on here.
fn kernel_of(cfg: &NerfConfig) -> &'static str {
    match cfg.train.engine {
        nerf::fast::Engine::Fused => nerf::kernels::Kernel::detect().name(),
        nerf::fast::Engine::Dfdx => "dfdx-matmul",
    }
}

/// `train`: trains (or resumes) a dense model into `out`.
pub fn train(data: &Path, cfg: NerfConfig, out: &Path, eval: bool, log_every: usize, progress: bool) -> Result<()> {
    // Installed first: a signal from here on checkpoints the step reached.
    let stop = crate::stop::Stop::on_signals();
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
pub fn bench_train(data: &Path, cfg: NerfConfig, steps: usize) -> Result<()> {
    let scene = Scene::load(data, "train", cfg.downscale)?;
    let mut trainer = Trainer::new(cfg, &scene)?;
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
    let mut split = crate::train_bench::TrainSplit::default();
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
    let flop = crate::train_bench::train_flop_per_step(&cfg);
    let kernel = kernel_of(&cfg);
    // The machine's product rate at this width, measured after the timed steps (fp32: bf16
    // here only rounds operands, it runs the same fp32 kernel).
    let rate = crate::train_bench::product_rate(nerf::kernels::Kernel::detect(), cfg.field.width, 1.0);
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
            "gflop_per_step": flop / 1e9, "gflops": flop / med / 1e9,
            "split": split.shares(),
            "product_rate_gflops": rate, "products_gflops": products_gflops,
            "share_of_product_rate": products_gflops.map(|g| g / rate),
        })
    );
    Ok(())
}
