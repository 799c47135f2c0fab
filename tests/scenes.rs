//! The analytic scenes: the renderer against a closed-form image, and the generated scenes
//! in the Blender layout (loadable, deterministic, of the right size).

mod common;

use nerf::data::orbit::{circle, CAMERA_ANGLE_X, RADIUS};
use nerf::render::density_ball::DensityBall;
use nerf::render::renderer::{render_rays_with, Rays};
use nerf::{Camera, FieldConfig, RenderConfig, Scene};

fn camera(size: usize) -> Camera {
    Camera {
        width: size,
        height: size,
        focal: 0.5 * size as f32 / (0.5 * CAMERA_ANGLE_X).tan(),
    }
}

fn psnr(a: &[f32], b: &[f32]) -> f32 {
    let mse = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>() / a.len() as f32;
    -10.0 * mse.log10()
}

/// The ball seen off-axis by a wide camera, so that the rays through it are ~15% longer
/// than their camera-space depth: (ball, rays).
fn ball_and_rays() -> (DensityBall, Rays) {
    let pose = circle(5)[2];
    let cam = Camera {
        width: 96,
        height: 96,
        focal: 0.35 * 96.0,
    };
    // Two units right of and one above the view axis (the pose's first two columns).
    let center = [0, 1, 2].map(|k| 2.0 * pose[k][0] + 1.0 * pose[k][1]);
    let ball = DensityBall {
        config: FieldConfig::default(),
        center,
        radius: 1.2,
        sigma: 1.0,
        color: [0.9, 0.2, 0.3],
    };
    let (origins, dirs) = cam.rays(&pose);
    (ball, Rays { origins, dirs })
}

fn closed_form(ball: &DensityBall, rays: &Rays) -> Vec<f32> {
    rays.origins
        .chunks_exact(3)
        .zip(rays.dirs.chunks_exact(3))
        .flat_map(|(o, d)| ball.closed_form([o[0], o[1], o[2]], [d[0], d[1], d[2]], 2.0, 6.0))
        .collect()
}

fn render(ball: &DensityBall, rays: &Rays, n_coarse: usize, n_fine: usize) -> Vec<f32> {
    let rc = RenderConfig {
        n_coarse,
        n_fine,
        chunk: 1024,
    };
    render_rays_with(ball, ball, &rc, rays, 2.0, 6.0).fine
}

/// Volume rendering of a constant-density ball (semi-transparent: sigma L up to 2.4) against
/// its closed form, at the paper's 64 + 128 samples and at 8 + 16.
#[test]
fn density_ball_renders_its_closed_form_image() {
    let (ball, rays) = ball_and_rays();
    let exact = closed_form(&ball, &rays);
    // The ball covers part of the image and is not opaque anywhere.
    let covered = exact.chunks_exact(3).filter(|c| c[1] < 0.99).count();
    assert!(covered > 150 && exact.iter().all(|&v| v > 0.2), "covered {covered}");
    let fine = psnr(&render(&ball, &rays, 64, 128), &exact);
    let crude = psnr(&render(&ball, &rays, 8, 16), &exact);
    // A renderer that forgot the ray-direction norm in the deltas renders what the closed
    // form gives a ball of density sigma / |d|.
    let no_norm: Vec<f32> = rays
        .origins
        .chunks_exact(3)
        .zip(rays.dirs.chunks_exact(3))
        .flat_map(|(o, d)| {
            let b = DensityBall {
                sigma: ball.sigma / d.iter().map(|v| v * v).sum::<f32>().sqrt(),
                ..ball.clone()
            };
            b.closed_form([o[0], o[1], o[2]], [d[0], d[1], d[2]], 2.0, 6.0)
        })
        .collect();
    let bug = psnr(&no_norm, &exact);
    eprintln!("ball: {fine:.2} dB at 64+128, {crude:.2} dB at 8+16; without the norm {bug:.2} dB");
    // Measured here: 60.9 dB at 64 + 128, 43.2 dB at 8 + 16, and 42.2 dB for the renderer
    // without the norm (most of the image is exact white background, hence the high PSNRs).
    assert!(fine > 55.0, "64+128 samples: {fine:.1} dB");
    assert!(crude < fine - 5.0, "8+16 samples: {crude:.1} dB against {fine:.1} dB");
    assert!(bug < fine - 5.0, "the norm bug would pass: {bug:.1} dB");
}

#[test]
fn generated_scene_loads_and_its_sphere_has_the_closed_form_silhouette() {
    let dir = tempfile::tempdir().unwrap();
    experiments::commands::scene::generate("sphere", 64, dir.path()).unwrap();
    let train = Scene::load(dir.path(), "train", 1).unwrap();
    let test = Scene::load(dir.path(), "test", 1).unwrap();
    let val = Scene::load(dir.path(), "val", 1).unwrap();
    assert_eq!((train.len(), val.len(), test.len()), (100, 10, 20));
    assert_eq!(train.camera, camera(64));
    // A unit sphere seen from distance R subtends a disc of radius f tan(asin(1 / R)) pixels:
    // the images' alpha (the fraction of each pixel's 4 x 4 rays that hit) sums to its area.
    let r_px = train.camera.focal * (1.0 / RADIUS).asin().tan();
    let expect = std::f32::consts::PI * r_px * r_px;
    for (split, n) in [("test", 20), ("train", 100)] {
        for v in 0..n {
            let png = image::open(dir.path().join(format!("{split}/r_{v}.png")))
                .unwrap()
                .to_rgba8();
            let alpha = png.pixels().map(|p| f32::from(p[3]) / 255.0).sum::<f32>();
            assert!(
                (alpha / expect - 1.0).abs() < 0.01,
                "{split} {v}: area {alpha}, disc {expect:.0}"
            );
            // Anti-aliased: the pixels the edge crosses are partly covered.
            let partial = png.pixels().filter(|p| p[3] > 0 && p[3] < 255).count() as f32;
            let perimeter = 2.0 * std::f32::consts::PI * r_px;
            assert!(partial > 0.8 * perimeter, "{split} {v}: {partial} partial pixels");
        }
    }
    for img in test.images.iter().chain(&train.images) {
        let covered = img.chunks_exact(3).filter(|c| c.iter().any(|&v| v < 0.999)).count() as f32;
        assert!(covered > 0.95 * expect, "{covered} pixels, disc {expect:.0}");
    }
}

#[test]
fn scenes_are_deterministic_and_differ_from_each_other() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    experiments::commands::scene::generate("checker", 32, a.path()).unwrap();
    experiments::commands::scene::generate("checker", 32, b.path()).unwrap();
    experiments::commands::scene::generate("boxes", 32, c.path()).unwrap();
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
    for f in ["transforms_train.json", "train/r_7.png", "test/r_3.png"] {
        assert_eq!(read(a.path(), f), read(b.path(), f), "{f}");
    }
    assert_ne!(read(a.path(), "test/r_3.png"), read(c.path(), "test/r_3.png"));
    let e = experiments::commands::scene::generate("teapot", 32, a.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown scene \"teapot\""), "{e}");
    assert!(experiments::commands::scene::generate("sphere", 4, a.path()).is_err());
}
