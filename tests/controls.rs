//! The coarse-network controls where the answer is known: analytic fields whose fine pass
//! depends on the coarse network's guidance (a tiny ball that evenly spaced samples step
//! over), and one where it does not (coarse samples dense enough to find it alone).

use experiments::replay::controls::{controls_with, white_psnr};
use nerf::data::orbit::circle;
use nerf::render::density_ball::DensityBall;
use nerf::{Camera, FieldConfig, RenderConfig, Scene};

/// A ball at the origin seen from the orbit (depth ~4.03 in [2, 6]).
fn ball(radius: f32, sigma: f32, center: [f32; 3]) -> DensityBall {
    DensityBall {
        config: FieldConfig::default(),
        center,
        radius,
        sigma,
        color: [0.9, 0.2, 0.3],
    }
}

/// Two views of `target` through a narrow camera (the ball of radius 0.05 spans ~10 pixels),
/// the images its closed form.
fn scene(target: &DensityBall) -> Scene {
    let camera = Camera {
        width: 24,
        height: 24,
        focal: 800.0,
    };
    let poses = circle(2);
    let images = poses
        .iter()
        .map(|p| {
            let (o, d) = camera.rays(p);
            o.chunks_exact(3)
                .zip(d.chunks_exact(3))
                .flat_map(|(o, d)| target.closed_form([o[0], o[1], o[2]], [d[0], d[1], d[2]], 2.0, 6.0))
                .collect()
        })
        .collect();
    Scene::new(camera, poses, images, 2.0, 6.0).unwrap()
}

#[test]
fn controls_cost_psnr_when_the_fine_pass_needs_the_coarse_guidance() {
    // The fine field: a ball of radius 0.05 (a chord of at most 0.1), nearly opaque. The
    // coarse field: a faint proposal of radius 0.3 around it, as NeRF's coarse network is a
    // blurred one. 8 coarse + 32 fine samples: one coarse sample (depth 4.29) sees the
    // proposal, so guided, the 32 land in the bin [4.0, 4.57] around it (spacing 0.018) and
    // find the ball; evenly spaced, 40 samples over 4 units (spacing ~0.1) step over it.
    let fine = ball(0.05, 40.0, [0.0; 3]);
    let coarse = ball(0.3, 0.1, [0.0; 3]);
    // "Untrained": a proposal in the wrong place, 1.5 units toward the first camera.
    let pose = circle(2)[0];
    let toward = [0, 1, 2].map(|k| 1.5 * pose[k][3] / pose.iter().take(3).map(|r| r[3] * r[3]).sum::<f32>().sqrt());
    let wrong = ball(0.5, 1.0, toward);
    let test = scene(&fine);
    let rc = RenderConfig {
        n_coarse: 8,
        n_fine: 32,
        chunk: 1024,
    };
    let c = controls_with(&coarse, &fine, &wrong, &rc, &test, 2);
    eprintln!("{c:?}");
    assert!(
        c.model_db > c.even_db + 3.0,
        "even samples must lose the tiny ball: {c:?}"
    );
    assert!(
        c.model_db > c.untrained_coarse_db + 3.0,
        "a wrong proposal must lose it: {c:?}"
    );
    assert!(c.cost_db() >= 3.0);
    assert!((c.white_db - white_psnr(&test, 2)).abs() < 1e-12);
}

#[test]
fn controls_cost_nothing_when_the_coarse_samples_find_the_object_alone() {
    // A ball of radius 0.5 (chord up to 1) and 64 coarse samples (spacing 0.06): the even
    // samples alone resolve it, and both images are exact to about 1e-3 (a difference in dB
    // between two such images measures nothing).
    let fine = ball(0.5, 5.0, [0.0; 3]);
    let test = scene(&fine);
    let rc = RenderConfig {
        n_coarse: 64,
        n_fine: 16,
        chunk: 1024,
    };
    let c = controls_with(&fine, &fine, &ball(0.5, 1.0, [1.0, 1.0, 1.0]), &rc, &test, 2);
    eprintln!("{c:?}");
    assert!(c.model_db > 50.0 && c.even_db > 50.0, "{c:?}");
}
