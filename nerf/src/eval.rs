//! Evaluation of a model on a split: PSNR (the mean of per-image PSNRs) and SSIM per view,
//! and the rendered images.

use dfdx::prelude::Cpu;
use serde::Serialize;

use crate::data::scene::Scene;
use crate::metrics::{psnr, ssim};
use crate::model::{Model, RenderConfig};
use crate::render::renderer::{render_rays_with, DfField, FieldEval, Rays};

/// What a scene scores when evaluated.
impl Scene {
    /// Mean PSNR of rendering every view as pure white (the collapsed solution).
    pub fn white_psnr(&self) -> f32 {
        let white: Vec<f32> = vec![1.0; self.pixels() * 3];
        let v: Vec<f32> = self.images.iter().map(|im| psnr(&white, im)).collect();
        v.iter().sum::<f32>() / v.len() as f32
    }
}

/// Metrics of one view (fine network's image; the coarse one's PSNR beside it).
#[derive(Clone, Debug, Serialize)]
pub struct ViewMetrics {
    pub view: usize,
    pub psnr: f32,
    pub ssim: f32,
    pub psnr_coarse: f32,
}

/// Metrics of a split: `mean_psnr` is the mean over views of per-image PSNR.
#[derive(Clone, Debug, Serialize)]
pub struct EvalResult {
    pub mean_psnr: f32,
    pub mean_ssim: f32,
    pub views: Vec<ViewMetrics>,
}

/// Renders one view. Returns the fine image, (H, W, 3).
pub fn render_view(dev: &Cpu, model: &Model, rc: &RenderConfig, scene: &Scene, view: usize) -> (Vec<f32>, Vec<f32>) {
    render_view_with(
        &DfField::new(dev, &model.coarse),
        &DfField::new(dev, &model.fine),
        rc,
        scene,
        view,
    )
}

/// Renders one view with the given evaluators of the coarse and fine fields. Returns the
/// fine image and the coarse one, (H, W, 3) each.
pub fn render_view_with(
    coarse: &dyn FieldEval,
    fine: &dyn FieldEval,
    rc: &RenderConfig,
    scene: &Scene,
    view: usize,
) -> (Vec<f32>, Vec<f32>) {
    let (o, d) = scene.camera.rays(&scene.poses[view]);
    let r = render_rays_with(coarse, fine, rc, &Rays { origins: o, dirs: d }, scene.near, scene.far);
    (r.fine, r.coarse)
}

/// Renders and scores the first `max_views` views (all when `None`), returning the metrics
/// and the fine images.
pub fn evaluate(
    dev: &Cpu,
    model: &Model,
    rc: &RenderConfig,
    scene: &Scene,
    max_views: Option<usize>,
    progress: bool,
) -> (EvalResult, Vec<Vec<f32>>) {
    let (coarse, fine) = (DfField::new(dev, &model.coarse), DfField::new(dev, &model.fine));
    evaluate_with(&coarse, &fine, rc, scene, max_views, progress)
}

/// [`evaluate`] with the given evaluators of the coarse and fine fields (e.g. a faster
/// inference engine than the training-time forward pass).
pub fn evaluate_with(
    coarse: &dyn FieldEval,
    fine: &dyn FieldEval,
    rc: &RenderConfig,
    scene: &Scene,
    max_views: Option<usize>,
    progress: bool,
) -> (EvalResult, Vec<Vec<f32>>) {
    let n = max_views.map_or(scene.len(), |m| m.min(scene.len()));
    let bar = crate::progress::bar(n as u64, progress, "eval");
    let (w, h) = (scene.camera.width, scene.camera.height);
    let mut views = Vec::with_capacity(n);
    let mut images = Vec::with_capacity(n);
    for v in 0..n {
        let (img, img_coarse) = render_view_with(coarse, fine, rc, scene, v);
        let gt = &scene.images[v];
        views.push(ViewMetrics {
            view: v,
            psnr: psnr(&img, gt),
            ssim: ssim(&img, gt, w, h),
            psnr_coarse: psnr(&img_coarse, gt),
        });
        images.push(img);
        bar.inc(1);
        bar.set_message(format!("psnr {:.2}", views.last().map_or(0.0, |m| m.psnr)));
    }
    bar.finish_and_clear();
    let mean = |f: fn(&ViewMetrics) -> f32| views.iter().map(f).sum::<f32>() / views.len().max(1) as f32;
    (
        EvalResult {
            mean_psnr: mean(|m| m.psnr),
            mean_ssim: mean(|m| m.ssim),
            views,
        },
        images,
    )
}
