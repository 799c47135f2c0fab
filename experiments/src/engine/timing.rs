//! The render benchmark (`experiments bench`): real milliseconds per image of dense and
//! pruned models through each inference path, beside the speedup their multiply-adds allow
//! (the kernel benchmark is `kernel_bench.rs`).

use std::cell::Cell;
use std::time::{Duration, Instant};

use nerf::kernels::Kernel;
use nerf::render::renderer::{render_rays_with, DfField, FieldEval};
use nerf::{Checkpoint, FieldConfig, Rays, Scene};
use serde::Serialize;

use crate::engine::calibrate::Storage;
use crate::engine::infer::Engine;

/// Median, minimum and maximum of repeated timings, in milliseconds.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Timing {
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
}

impl Timing {
    /// Summarises durations in seconds.
    pub fn of(mut secs: Vec<f64>) -> Self {
        secs.sort_by(|a, b| a.total_cmp(b));
        let ms = |s: f64| s * 1e3;
        Self {
            median_ms: ms(secs[secs.len() / 2]),
            min_ms: ms(secs[0]),
            max_ms: ms(secs[secs.len() - 1]),
        }
    }
}

/// A field evaluator that adds up the time spent in it.
pub struct Timed<'a> {
    pub inner: &'a dyn FieldEval,
    pub spent: Cell<Duration>,
}

impl FieldEval for Timed<'_> {
    fn config(&self) -> &FieldConfig {
        self.inner.config()
    }
    fn eval(&self, x: Vec<f32>, d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
        let t = Instant::now();
        let out = self.inner.eval(x, d);
        self.spent.set(self.spent.get() + t.elapsed());
        out
    }
    /// Forwarded, so that an engine's own block-wise encoding is what gets timed.
    fn eval_points(&self, pts: &[f32], view: &[f32], per_ray: usize) -> (Vec<f32>, Vec<f32>) {
        let t = Instant::now();
        let out = self.inner.eval_points(pts, view, per_ray);
        self.spent.set(self.spent.get() + t.elapsed());
        out
    }
}

/// Milliseconds to render one image, split into the coarse network, the fine network (each
/// with the encoding of its samples) and the rest (rays, sample positions, importance
/// sampling, compositing); medians over `reps` renders.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RenderTiming {
    pub total: Timing,
    pub coarse_ms: f64,
    pub fine_ms: f64,
    pub rest_ms: f64,
}

/// Renders test view 0 of `scene` `reps` times with the given evaluators.
pub fn time_render(
    coarse: &dyn FieldEval,
    fine: &dyn FieldEval,
    ck: &Checkpoint,
    scene: &Scene,
    reps: usize,
) -> (RenderTiming, Vec<f32>) {
    let mut t = time_paths(&[(coarse, fine)], ck, scene, reps, false);
    t.pop().expect("one path")
}

/// Renders test view 0 with each pair of evaluators: one untimed warm-up render each, then
/// `reps` rounds in which every pair renders once, so that slow drifts of the machine fall
/// on all paths alike and their ratios compare renders taken side by side.
pub fn time_paths(
    paths: &[(&dyn FieldEval, &dyn FieldEval)],
    ck: &Checkpoint,
    scene: &Scene,
    reps: usize,
    warm_up: bool,
) -> Vec<(RenderTiming, Vec<f32>)> {
    let (o, d) = scene.camera.rays(&scene.poses[0]);
    let rays = Rays { origins: o, dirs: d };
    let render = |coarse: &dyn FieldEval, fine: &dyn FieldEval| {
        let c = Timed {
            inner: coarse,
            spent: Cell::new(Duration::ZERO),
        };
        let f = Timed {
            inner: fine,
            spent: Cell::new(Duration::ZERO),
        };
        let t = Instant::now();
        let r = render_rays_with(&c, &f, &ck.config.render, &rays, scene.near, scene.far);
        let total = t.elapsed().as_secs_f64();
        (total, c.spent.get().as_secs_f64(), f.spent.get().as_secs_f64(), r.fine)
    };
    if warm_up {
        for (c, f) in paths {
            render(*c, *f);
        }
    }
    let mut times = vec![(Vec::new(), Vec::new(), Vec::new()); paths.len()];
    let mut images = vec![Vec::new(); paths.len()];
    for _ in 0..reps {
        for (i, (c, f)) in paths.iter().enumerate() {
            let (tot, tc, tf, img) = render(*c, *f);
            times[i].0.push(tot);
            times[i].1.push(tc);
            times[i].2.push(tf);
            images[i] = img;
        }
    }
    times
        .into_iter()
        .zip(images)
        .map(|((tot, tc, tf), img)| {
            let total = Timing::of(tot);
            let (cm, fm) = (Timing::of(tc).median_ms, Timing::of(tf).median_ms);
            (
                RenderTiming {
                    total,
                    coarse_ms: cm,
                    fine_ms: fm,
                    rest_ms: (total.median_ms - cm - fm).max(0.0),
                },
                img,
            )
        })
        .collect()
}

/// The inference paths of the benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Path {
    /// dfdx's forward, as in training.
    Dfdx,
    /// [`Engine`] with every layer dense.
    Dense,
    /// [`Engine`] on the field with its dead neurons removed, each layer dense or sparse by
    /// the storage the benchmark gives (the bench: measured per layer on this CPU).
    Auto,
    /// [`Engine`] with every layer dense, on the CPU's bf16 kernel (where it has one).
    DenseBf16,
    /// [`Path::Auto`]'s engine on the CPU's bf16 kernel, each layer dense bf16, bf16 pairs on
    /// the bf16 sparse kernel or fp32 CSR, whichever the storage gives (the bench: the fastest
    /// on this CPU): pruning and bf16 together.
    AutoBf16,
}

/// Builds the two evaluators of a path.
pub fn evaluators(path: Path, ck: &Checkpoint, storage: Storage) -> (Box<dyn FieldEval>, Box<dyn FieldEval>) {
    if path == Path::Dfdx {
        let dev = nerf::field::device();
        return (
            Box::new(DfField::new(&dev, &ck.model.coarse)),
            Box::new(DfField::new(&dev, &ck.model.fine)),
        );
    }
    let kernel = match path {
        Path::DenseBf16 | Path::AutoBf16 => bf16_kernel().expect("a bf16 path only where the CPU has a bf16 kernel"),
        _ => Kernel::detect(),
    };
    let engine = |field| match path {
        Path::Dense | Path::DenseBf16 => Engine::from_field_on(field, 0.0, kernel),
        // Dead neurons (structured pruning) removed, then each layer dense or sparse.
        _ => Engine::compacted_on(field, storage, kernel),
    };
    let (coarse, fine) = (engine(&ck.model.coarse), engine(&ck.model.fine));
    (Box::new(coarse), Box::new(fine))
}

/// The kernel of the benchmark's bf16 paths: the one [`Kernel::detect_bf16`] picks, where
/// that is a bf16 kernel (the CPU has one and `CFP_KERNEL` names no fp32 kernel). Elsewhere
/// bf16 would only be rounding before fp32 products (slower than fp32), so it is not timed.
pub fn bf16_kernel() -> Option<Kernel> {
    Some(Kernel::detect_bf16()).filter(|k| k.rounds_to_bf16())
}

/// One row of `bench.csv`: a model rendering test view 0 of a scene.
#[derive(Clone, Debug, Serialize)]
pub struct ModelRow {
    pub model: String,
    pub table: String,
    pub method: String,
    pub target_coarse: f64,
    pub target_fine: f64,
    pub scene: String,
    pub pixels: usize,
    pub params: usize,
    pub nonzero_params: usize,
    pub dense_macs_per_image: u64,
    pub nonzero_macs_per_image: u64,
    /// dense MACs / nonzero MACs: the speedup the counts allow (networks only).
    pub bound_speedup: f64,
    pub sparse_layers: String,
    pub dfdx_ms: f64,
    pub dense_path_ms: f64,
    pub auto_ms: f64,
    pub auto_min_ms: f64,
    pub auto_max_ms: f64,
    pub coarse_ms: f64,
    pub fine_ms: f64,
    pub rest_ms: f64,
    /// This model through the all-dense engine (the dense model's cost: the same shapes) /
    /// through the auto path, their renders interleaved rep by rep.
    pub speedup_vs_dense: f64,
    /// The all-dense engine on the bf16 kernel, ms (NaN where the CPU has none), timed with
    /// the other paths.
    pub dense_bf16_ms: f64,
    /// PSNR of the bf16 path's image against view 0 (NaN where not timed).
    pub psnr_view0_bf16: f64,
    /// The auto path with its dense layers on the bf16 kernel, ms (NaN where not timed).
    pub auto_bf16_ms: f64,
    /// PSNR of that path's image against view 0 (NaN where not timed).
    pub psnr_view0_auto_bf16: f64,
    /// The forms that path's layers took (empty where not timed).
    pub layers_auto_bf16: String,
    /// Test PSNR from the replay (mean over its evaluated views).
    pub psnr_test: f64,
    /// PSNR of the benchmarked image against the scene's view 0.
    pub psnr_view0: f64,
    /// The training checkpoint (weights and Adam moments), bytes on disk.
    pub checkpoint_bytes: u64,
    /// The model alone, dense F32 (zeros cost as much as weights).
    pub dense_bytes: u64,
    /// The model alone, sparse export (`experiments export`), which the timed paths loaded.
    pub sparse_bytes: u64,
}

/// Benchmarks one model on one scene through the engine's dense and auto paths, through
/// dfdx's forward when `with_dfdx` (NaN otherwise: it only needs measuring once), and through
/// both engine paths on the bf16 kernel where the CPU has one (NaN otherwise), after a
/// warm-up render of each, their timed renders interleaved.
#[allow(clippy::too_many_arguments)]
pub fn model_row(
    name: &str,
    table: &str,
    method: &str,
    targets: (f64, f64),
    ck: &Checkpoint,
    scene_name: &str,
    scene: &Scene,
    storage: Storage,
    reps: usize,
    psnr_test: f64,
    with_dfdx: bool,
) -> ModelRow {
    let rc = ck.config.render;
    let c = crate::bridge::pruning::cost(&ck.model, rc.n_coarse, rc.n_fine);
    let pixels = scene.pixels();
    let mut paths = vec![Path::Dense, Path::Auto];
    if with_dfdx {
        paths.insert(0, Path::Dfdx);
    }
    let with_bf16 = bf16_kernel().is_some();
    if with_bf16 {
        paths.extend([Path::DenseBf16, Path::AutoBf16]);
    }
    let evals: Vec<_> = paths.iter().map(|p| evaluators(*p, ck, storage)).collect();
    let pairs: Vec<(&dyn FieldEval, &dyn FieldEval)> = evals.iter().map(|(c, f)| (c.as_ref(), f.as_ref())).collect();
    let mut timed = time_paths(&pairs, ck, scene, reps, true);
    // (ms, PSNR of view 0) of a bf16 path, NaN where the CPU has no bf16 kernel.
    let mut bf16 = || {
        let t = if with_bf16 { timed.pop() } else { None };
        t.map_or((f64::NAN, f64::NAN), |(t, img)| {
            (t.total.median_ms, nerf::metrics::psnr(&img, &scene.images[0]) as f64)
        })
    };
    let (auto_bf16_ms, psnr_view0_auto_bf16) = bf16();
    let (dense_bf16_ms, psnr_view0_bf16) = bf16();
    let auto = timed.pop();
    let dense_ms = timed.pop().map_or(f64::NAN, |t| t.0.total.median_ms);
    let dfdx_ms = timed.pop().map_or(f64::NAN, |t| t.0.total.median_ms);
    let (t, img) = auto.expect("auto path timed");
    let ms = [dfdx_ms, dense_ms];
    let engine = (
        Engine::compacted(&ck.model.coarse, storage),
        Engine::compacted(&ck.model.fine, storage),
    );
    let (sc, nc) = engine.0.sparse_layers();
    let (sf, nf) = engine.1.sparse_layers();
    let layers_auto_bf16 = bf16_kernel().map_or(String::new(), |k| {
        let e = (
            Engine::compacted_on(&ck.model.coarse, storage, k),
            Engine::compacted_on(&ck.model.fine, storage, k),
        );
        format!("coarse {}, fine {}", e.0.forms(), e.1.forms())
    });
    let params = ck.model.coarse.params.len() + ck.model.fine.params.len();
    ModelRow {
        model: name.into(),
        table: table.into(),
        method: method.into(),
        target_coarse: targets.0,
        target_fine: targets.1,
        scene: scene_name.into(),
        pixels,
        params,
        nonzero_params: c.nonzero_params,
        dense_macs_per_image: c.dense_macs_per_ray * pixels as u64,
        nonzero_macs_per_image: c.nonzero_macs_per_ray * pixels as u64,
        bound_speedup: c.dense_macs_per_ray as f64 / c.nonzero_macs_per_ray.max(1) as f64,
        sparse_layers: format!("coarse {sc}/{nc}, fine {sf}/{nf}"),
        dfdx_ms: ms[0],
        dense_path_ms: ms[1],
        auto_ms: t.total.median_ms,
        auto_min_ms: t.total.min_ms,
        auto_max_ms: t.total.max_ms,
        coarse_ms: t.coarse_ms,
        fine_ms: t.fine_ms,
        rest_ms: t.rest_ms,
        speedup_vs_dense: dense_ms / t.total.median_ms,
        dense_bf16_ms,
        psnr_view0_bf16,
        auto_bf16_ms,
        psnr_view0_auto_bf16,
        layers_auto_bf16,
        psnr_test,
        psnr_view0: nerf::metrics::psnr(&img, &scene.images[0]) as f64,
        checkpoint_bytes: 0,
        dense_bytes: 0,
        sparse_bytes: 0,
    }
}
