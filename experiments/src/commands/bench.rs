//! `experiments bench`: runs the kernel and render benchmarks over the replay's models and
//! writes `kernels.csv`, `bench.csv`, their charts and `speed.md`.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nerf::{write_atomic, Checkpoint, Scene};

use crate::engine::kernel_bench::{break_even_density, kernel_row, KernelRow};
use crate::engine::timing::{model_row, ModelRow};
use crate::plots::{self, Chart, Series};
use crate::replay::preset::ReplayConfig;
use crate::replay::runner::{load_cells, Layout};

/// A model to time: (name, table, method, (coarse, fine) targets, checkpoint, test PSNR).
type Entry = (String, String, String, (f64, f64), PathBuf, f64);

/// Samples per kernel call of a preset's benchmark.
fn kernel_samples(cfg: &ReplayConfig) -> usize {
    match cfg.preset {
        nerf::Preset::Smoke => 4096,
        _ => 16384,
    }
}

/// How much a benchmark measures.
#[derive(Clone, Debug)]
pub struct BenchOpts {
    /// Timed repetitions of every kernel and render.
    pub reps: usize,
    /// Time the kernels only (no models needed).
    pub kernels_only: bool,
    /// Only the cells of these tables (e.g. `CFP`, `S`, `A1`; the pretrained model is always
    /// timed); empty: every finished cell.
    pub only: Vec<String>,
}

/// Runs the benchmark. `models`: the replay folder whose pretrained and cell models are
/// timed; `scenes`: (name, folder) pairs rendered at the preset's downscale; `reps` timed
/// repetitions of everything.
/// `bench` from its flags: the models of `results/<preset>` unless `--models` names another
/// replay folder, the outputs beside them unless `--out` is given, each scene named by its
/// folder.
///
/// # Errors
/// As [`bench()`].
pub fn bench_cmd(
    preset: nerf::Preset,
    models: Option<PathBuf>,
    out: Option<PathBuf>,
    scenes: &[PathBuf],
    opts: BenchOpts,
    progress: bool,
) -> Result<()> {
    let cfg = ReplayConfig::for_preset(preset);
    let root = models.unwrap_or_else(|| PathBuf::from("results").join(cfg.preset.name()));
    let out = out.unwrap_or_else(|| root.clone());
    let named: Vec<(String, PathBuf)> = scenes
        .iter()
        .map(|p| {
            let name = p
                .file_name()
                .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
            (name, p.clone())
        })
        .collect();
    bench(&cfg, &Layout { root }, &named, &out, opts, progress)
}

pub fn bench(
    cfg: &ReplayConfig,
    models: &Layout,
    scenes: &[(String, PathBuf)],
    out: &Path,
    opts: BenchOpts,
    progress: bool,
) -> Result<()> {
    let reps = opts.reps;
    if reps == 0 {
        bail!("--reps must be at least 1");
    }
    let samples = kernel_samples(cfg);
    let width = cfg.nerf.field.width;
    let mut widths = vec![64, 128, 256];
    if !widths.contains(&width) {
        widths.insert(0, width);
    }
    let sparsities = [0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95];
    let bar = nerf::progress::bar((widths.len() * sparsities.len()) as u64, progress, "kernels");
    let mut krows: Vec<KernelRow> = Vec::new();
    for &w in &widths {
        for &s in &sparsities {
            // Kernels take milliseconds: at least 10 reps, so one slow run cannot move the
            // break-even the table reports.
            krows.push(kernel_row(w, s, samples, reps.max(10)));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let own: Vec<KernelRow> = krows.iter().filter(|r| r.width == width).cloned().collect();
    let sparse_below = break_even_density(&own);
    crate::analysis::tables::write_rows(&out.join("kernels.csv"), &krows)?;
    let roof = crate::engine::roofline::Roofline {
        gflops: krows.iter().map(|r| r.dense_gflops).fold(0.0, f64::max),
        gbs: crate::engine::roofline::copy_bandwidth(),
    };
    write_atomic(
        &out.join("roofline.json"),
        serde_json::to_string_pretty(&roof)?.as_bytes(),
    )?;
    if opts.kernels_only {
        let md = speed_md(&krows, &[], sparse_below, width, Some(&roof));
        write_atomic(&out.join("speed.md"), md.as_bytes())?;
        print!("{md}");
        return Ok(());
    }

    // The models: the pretrained dense model (seed 0) and every finished cell of seed 0.
    let dense_ck = models.pretrain_dir(cfg, 0).join("checkpoint.safetensors");
    if !dense_ck.is_file() {
        bail!(
            "no pretrained model at {}: run the replay first (or pass --models)",
            dense_ck.display()
        );
    }
    let mut list: Vec<Entry> = Vec::new();
    let dense_psnr = std::fs::read_to_string(dense_ck.with_file_name("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|v| v["test_mean_psnr"].as_f64())
        .unwrap_or_else(|| {
            // The PSNR is a column of the table, not a timing: say why it is blank.
            eprintln!(
                "warning: no readable test_mean_psnr in {}; the pretrained model's PSNR is left blank",
                dense_ck.with_file_name("summary.json").display()
            );
            f64::NAN
        });
    list.push((
        "pretrained".into(),
        "dense".into(),
        "-".into(),
        (0.0, 0.0),
        dense_ck,
        dense_psnr,
    ));
    let wanted = |table: &str| opts.only.is_empty() || opts.only.iter().any(|t| t == table);
    for c in load_cells(models, cfg)?
        .into_iter()
        .filter(|c| c.spec.seed == 0 && wanted(c.spec.table.name()))
    {
        let p = models.renders(&c.spec.id).join("model.safetensors");
        if p.is_file() {
            let psnr = c.rows.last().map_or(f64::NAN, |r| r.psnr_test);
            list.push((
                c.spec.id.clone(),
                c.spec.table.name().to_string(),
                c.spec.method.name().into(),
                (c.spec.coarse, c.spec.fine),
                p,
                psnr,
            ));
        }
    }
    let loaded: Vec<(String, Scene)> = scenes
        .iter()
        .map(|(n, d)| {
            Ok((
                n.clone(),
                Scene::load(d, "test", cfg.nerf.downscale).with_context(|| format!("scene {}", d.display()))?,
            ))
        })
        .collect::<Result<_>>()?;
    let bar = nerf::progress::bar((list.len() * loaded.len()) as u64, progress, "models");
    let mut mrows: Vec<ModelRow> = Vec::new();
    for (name, table, method, targets, path, psnr) in &list {
        let mut ck = Checkpoint::load(path)?;
        // Bytes on disk, and the model the timed paths use read back from its sparse export.
        let exports = out.join("exports");
        let sparse_path = exports.join(format!("{name}.sparse.safetensors"));
        let sparse_bytes = crate::engine::export::save_sparse(&ck.model, &ck.config, &sparse_path)?;
        let dense_bytes =
            crate::engine::export::save_dense(&ck.model, &exports.join(format!("{name}.dense.safetensors")))?;
        let checkpoint_bytes = std::fs::metadata(path)?.len();
        let (_, model) = crate::engine::export::load_sparse(&sparse_path)?;
        if model != ck.model {
            bail!(
                "{} does not read back as the model it was written from",
                sparse_path.display()
            );
        }
        ck.model = model;
        for (sn, scene) in &loaded {
            // dfdx's forward is timed on the dense model only, for the comparison of paths.
            let with_dfdx = table == "dense";
            mrows.push(model_row(
                name,
                table,
                method,
                *targets,
                &ck,
                sn,
                scene,
                crate::engine::calibrate::Storage::Measured,
                reps,
                *psnr,
                with_dfdx,
            ));
            let r = mrows.last_mut().expect("pushed above");
            (r.checkpoint_bytes, r.dense_bytes, r.sparse_bytes) = (checkpoint_bytes, dense_bytes, sparse_bytes);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    crate::analysis::tables::write_rows(&out.join("bench.csv"), &mrows)?;
    charts(out, &mrows, &loaded[0].0)?;
    let md = speed_md(&krows, &mrows, sparse_below, width, Some(&roof));
    write_atomic(&out.join("speed.md"), md.as_bytes())?;
    print!("{md}");
    Ok(())
}

fn series_of(r: &ModelRow) -> &'static str {
    match r.table.as_str() {
        "dense" => "dense",
        "CFP" => "CFP",
        "A1" | "A2" => "one-shot",
        "S" => "structured",
        _ => "iterative",
    }
}

fn charts(out: &Path, rows: &[ModelRow], scene: &str) -> Result<()> {
    let rows: Vec<&ModelRow> = rows
        .iter()
        .filter(|r| r.scene == scene && r.psnr_test.is_finite())
        .collect();
    let mk = |x: fn(&ModelRow) -> f64, title: &str, xl: &str, log_x: bool| {
        let mut series = Vec::new();
        for name in ["dense", "CFP", "one-shot", "iterative", "structured"] {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| series_of(r) == name)
                .map(|r| (x(r), r.psnr_test))
                .collect();
            if !pts.is_empty() {
                series.push(Series::scatter(name, pts));
            }
        }
        let all: Vec<(f64, f64)> = rows.iter().map(|r| (x(r), r.psnr_test)).collect();
        let marked = plots::pareto_front(&all).into_iter().map(|i| all[i]).collect();
        let mut c = Chart::new(title, xl, "test PSNR (dB)");
        c.series = series;
        c.log_x = log_x;
        c.marked = marked;
        c.marked_name = "Pareto front".into();
        c
    };
    for (name, chart) in [
        (
            "psnr_vs_ms",
            mk(
                |r| r.auto_ms,
                &format!("PSNR against render time ({scene})"),
                "ms per image",
                false,
            ),
        ),
        (
            "psnr_vs_macs",
            mk(
                |r| r.nonzero_macs_per_image as f64,
                &format!("PSNR against nonzero multiply-adds ({scene})"),
                "nonzero MACs per image",
                true,
            ),
        ),
    ] {
        plots::save(&chart, out, name)?;
    }
    Ok(())
}

/// The "what pruning really buys in time" section; with `roof`, each kernel row read
/// against this machine's roofline.
pub fn speed_md(
    k: &[KernelRow],
    m: &[ModelRow],
    sparse_below: f64,
    width: usize,
    roof: Option<&crate::engine::roofline::Roofline>,
) -> String {
    use crate::engine::roofline::Work;
    let mut o = String::from("## What pruning really buys in time\n\n");
    let _ = writeln!(
        o,
        "Measured side by side in one run on this machine; medians of repeated runs.\n"
    );
    if let Some(r) = roof {
        let _ = writeln!(o, "Roofline of this run: the dense kernel's best rate, **{:.1} GFLOP/s**, is the compute roof (our kernel's, on the run's threads, not the chip's datasheet); a copy of {} MiB, **{:.1} GB/s** read and written, the memory roof. *of roof* is the least time the two allow for the row's work (multiply-adds, and the weights and indices it must read at least, once per block of samples: the activations stay in the workers' cache, as in the engine) over the time measured.\n", r.gflops, crate::engine::roofline::COPY_BYTES >> 20, r.gbs);
    }
    let _ = writeln!(o, "### Sparse kernel (CSR) against the dense kernel, one layer\n\n| width | sparsity | dense ms | sparse ms | speedup | bound 1/(1-s) | dense GFLOP/s | sparse GFLOP/s (kept) | dense of roof | sparse of roof | sparse bound by |\n|---|---|---|---|---|---|---|---|---|---|---|");
    for r in k {
        let (d_share, s_share, limit) = roof.map_or((String::new(), String::new(), ""), |roof| {
            let d = Work::dense(r.width, r.width, r.samples, crate::engine::infer::BLOCK);
            let s = Work::sparse(r.width, r.nnz, r.samples, crate::engine::infer::BLOCK);
            (
                format!("{:.0}%", 100.0 * d.bound_s(roof) / (r.dense_ms / 1e3)),
                format!("{:.0}%", 100.0 * s.bound_s(roof) / (r.sparse_ms / 1e3)),
                s.limit(roof),
            )
        });
        let _ = writeln!(
            o,
            "| {} | {:.0}% | {:.3} | {:.3} | {:.2}x | {:.1}x | {:.1} | {:.1} | {d_share} | {s_share} | {limit} |",
            r.width,
            r.sparsity * 100.0,
            r.dense_ms,
            r.sparse_ms,
            r.speedup,
            r.bound,
            r.dense_gflops,
            r.sparse_gflops,
        );
    }
    if k.iter().any(|r| r.sparse_bf16_ms.is_finite()) {
        let _ = writeln!(o, "\n### bf16: the bf16 sparse kernel against the dense bf16 product, one layer\n\nBoth on the CPU's bf16 dot products (`vdpbf16ps`: weights and activations rounded to bf16, fp32 sums), timed in the same interleaved rounds as the fp32 rows. The sparse kernel stores each row's weights in pairs of consecutive inputs (CSR of 1 x 2 blocks, a pair kept where either weight is), so a pair carries *nonzeros per pair* of the kept weights: pruning's bound in bf16 is the dense pairs over the stored pairs.\n\n| width | sparsity | dense bf16 ms | sparse bf16 ms | speedup over dense bf16 | bound (pairs) | nonzeros per pair | over dense fp32 |\n|---|---|---|---|---|---|---|---|");
        for r in k.iter().filter(|r| r.sparse_bf16_ms.is_finite()) {
            let dense_pairs = (r.width * r.width.div_ceil(2)) as f64;
            let _ = writeln!(
                o,
                "| {} | {:.0}% | {:.3} | {:.3} | {:.2}x | {:.1}x | {:.2} | {:.2}x |",
                r.width,
                r.sparsity * 100.0,
                r.dense_bf16_ms,
                r.sparse_bf16_ms,
                r.speedup_bf16,
                dense_pairs / r.pairs.max(1) as f64,
                r.nnz as f64 / r.pairs.max(1) as f64,
                r.speedup_bf16_vs_fp32,
            );
        }
    }
    let _ = writeln!(o, "\nThe auto path stores each layer of a model dense or sparse by timing both on that layer's own shape and nonzeros (one block of samples, the fastest of 7 interleaved timings each). For {width}-wide layers the table above breaks even at density {sparse_below:.2}.\n");
    let _ = writeln!(o, "Each model renders test view 0 through the all-dense engine (the cost of the dense model: the same shapes) and through the auto path (dead neurons removed, layers sparse where that is faster), after one warm-up render each, their timed renders interleaved; *speedup vs dense* is the ratio of the two medians and *of bound* that speedup over the bound its nonzero multiply-adds allow. Coarse and fine times include encoding the samples; *rest* is ray generation, sample positions, importance sampling and compositing.\n");
    let _ = writeln!(o, "### Rendering one test image\n\n| model | scene | PSNR | nonzero MACs | bound | dfdx ms | dense-path ms | auto ms (min-max) | coarse / fine / rest ms | speedup vs dense | of bound | sparse layers |\n|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in m {
        let _ = writeln!(
            o,
            "| {} | {} | {:.2} | {:.2e} | {:.2}x | {:.1} | {:.1} | {:.1} ({:.1}-{:.1}) | {:.1} / {:.1} / {:.1} | {:.2}x | {:.0}% | {} |",
            r.model, r.scene, r.psnr_test, r.nonzero_macs_per_image as f64, r.bound_speedup, r.dfdx_ms, r.dense_path_ms, r.auto_ms, r.auto_min_ms, r.auto_max_ms, r.coarse_ms, r.fine_ms, r.rest_ms, r.speedup_vs_dense, 100.0 * r.speedup_vs_dense / r.bound_speedup, r.sparse_layers
        );
    }
    if m.iter().any(|r| r.dense_bf16_ms.is_finite()) {
        let _ = writeln!(o, "\n### bf16 beside pruning\n\nThe all-dense engine and the auto path again on the CPU's bf16 kernel (weights and activations rounded to bf16 in the products, fp32 sums; the auto path's layers each dense bf16, bf16 pairs on the bf16 sparse kernel or fp32 CSR, whichever was fastest), timed in the same interleaved rounds: what a change of precision buys at render time beside what pruning buys, and both together. Speedups are over the fp32 dense path.\n\n| model | scene | dense-path ms | bf16 ms | bf16 speedup | auto speedup | auto + bf16 speedup | auto + bf16 of bound | PSNR view 0 auto | bf16 | auto + bf16 | auto + bf16 layers |\n|---|---|---|---|---|---|---|---|---|---|---|---|");
        for r in m.iter().filter(|r| r.dense_bf16_ms.is_finite()) {
            let _ = writeln!(
                o,
                "| {} | {} | {:.1} | {:.1} | {:.2}x | {:.2}x | {:.2}x | {:.0}% | {:.3} | {:.3} | {:.3} | {} |",
                r.model,
                r.scene,
                r.dense_path_ms,
                r.dense_bf16_ms,
                r.dense_path_ms / r.dense_bf16_ms,
                r.speedup_vs_dense,
                r.dense_path_ms / r.auto_bf16_ms,
                100.0 * (r.dense_bf16_ms / r.auto_bf16_ms) / r.bound_speedup,
                r.psnr_view0,
                r.psnr_view0_bf16,
                r.psnr_view0_auto_bf16,
                r.layers_auto_bf16
            );
        }
    }
    let _ = writeln!(o, "\n### Bytes on disk\n\nThe training checkpoint holds weights and Adam moments; the dense model alone stores zeros like any weight; the sparse export (`experiments export`) stores each matrix as CSR (u16 indices) where that is smaller. The timed paths above read their model back from the sparse export.\n\n| model | nonzero params | checkpoint bytes | dense model bytes | sparse export bytes | sparse / dense |\n|---|---|---|---|---|---|");
    let mut seen = Vec::new();
    for r in m.iter().filter(|r| {
        let new = !seen.contains(&r.model);
        seen.push(r.model.clone());
        new
    }) {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {:.2} |",
            r.model,
            r.nonzero_params,
            r.checkpoint_bytes,
            r.dense_bytes,
            r.sparse_bytes,
            r.sparse_bytes as f64 / r.dense_bytes as f64
        );
    }
    o
}
