//! Core kernels of the `nerf` crate: compositing and its gradient, the field's gradient
//! through the fused dfdx op, sampling, and metrics on hand-computed values.

use dfdx::prelude::*;
use nerf::field::reference_layer::Node;
use nerf::field::{device, eval, forward, to_tensors, DfTensor, Weights};
use nerf::render::composite::{composite, composite_backward};
use nerf::{Field, FieldConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn ray_case(seed: u64, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sigma: Vec<f32> = (0..2 * n).map(|_| rng.gen_range(0.0..3.0)).collect();
    let rgb: Vec<f32> = (0..2 * n * 3).map(|_| rng.gen_range(0.0..1.0)).collect();
    let mut z: Vec<f32> = Vec::new();
    for _ in 0..2 {
        let mut t = 2.0;
        for _ in 0..n {
            z.push(t);
            t += rng.gen_range(0.05..0.3);
        }
    }
    (sigma, rgb, z, vec![1.0, 1.3])
}

fn loss_of(sigma: &[f32], rgb: &[f32], z: &[f32], norms: &[f32], n: usize, gc: &[f32]) -> f64 {
    let mut col = vec![0.0; 6];
    let mut w = vec![0.0; 2 * n];
    composite(sigma, rgb, z, norms, n, &mut col, &mut w);
    col.iter().zip(gc).map(|(c, g)| (*c as f64) * (*g as f64)).sum()
}

#[test]
fn composite_gradient_matches_finite_differences() {
    let n = 8;
    let (sigma, rgb, z, norms) = ray_case(3, n);
    let gc = [0.3, -0.7, 0.5, 1.1, 0.2, -0.4];
    let (mut gs, mut gr) = (vec![0.0; 2 * n], vec![0.0; 6 * n]);
    composite_backward(&sigma, &rgb, &z, &norms, n, &gc, &mut gs, &mut gr);
    let h = 1e-3f32;
    for i in 0..2 * n {
        // The last sample of each ray has delta = 1e10: its alpha is 1 and flat in sigma.
        let (mut p, mut m) = (sigma.clone(), sigma.clone());
        p[i] += h;
        m[i] -= h;
        let fd = (loss_of(&p, &rgb, &z, &norms, n, &gc) - loss_of(&m, &rgb, &z, &norms, n, &gc)) / (2.0 * h as f64);
        assert!(
            (fd - gs[i] as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
            "dsigma[{i}]: fd {fd} analytic {}",
            gs[i]
        );
    }
    for i in 0..6 * n {
        let (mut p, mut m) = (rgb.clone(), rgb.clone());
        p[i] += h;
        m[i] -= h;
        let fd = (loss_of(&sigma, &p, &z, &norms, n, &gc) - loss_of(&sigma, &m, &z, &norms, n, &gc)) / (2.0 * h as f64);
        assert!(
            (fd - gr[i] as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
            "drgb[{i}]: fd {fd} analytic {}",
            gr[i]
        );
    }
}

#[test]
fn weights_sum_to_at_most_one_and_empty_scene_is_white() {
    let n = 16;
    let (sigma, rgb, z, norms) = ray_case(5, n);
    let (mut col, mut w) = (vec![0.0; 6], vec![0.0; 2 * n]);
    composite(&sigma, &rgb, &z, &norms, n, &mut col, &mut w);
    for r in w.chunks(n) {
        let s: f32 = r.iter().sum();
        assert!(s <= 1.0 + 1e-5 && r.iter().all(|v| *v >= 0.0), "weights sum {s}");
    }
    // Zero density everywhere: no weight, the white background shows.
    let zero = vec![0.0; 2 * n];
    composite(&zero, &rgb, &z, &norms, n, &mut col, &mut w);
    assert!(col.iter().all(|c| (*c - 1.0).abs() < 1e-6), "{col:?}");
    // An opaque first sample shows its own colour.
    let mut wall = vec![0.0; 2 * n];
    wall[0] = 1e4;
    composite(&wall, &rgb, &z, &norms, n, &mut col, &mut w);
    for k in 0..3 {
        assert!((col[k] - rgb[k]).abs() < 1e-4);
    }
}

fn field_loss(field: &Field, x: &[f32], d: &[f32], gs: &[f32], gr: &[f32]) -> f64 {
    let dev = device();
    let (s, c) = eval(&dev, &field.config, &to_tensors(&dev, field), x.to_vec(), d.to_vec());
    s.iter()
        .zip(gs)
        .chain(c.iter().zip(gr))
        .map(|(a, b)| (*a as f64) * (*b as f64))
        .sum()
}

/// The fused dense op's backward through a whole field (skip layer and view branch
/// included) against central finite differences of its forward.
#[test]
fn field_gradient_matches_finite_differences() {
    let cfg = FieldConfig {
        depth: 3,
        width: 8,
        skip: Some(2),
        pos_freqs: 2,
        dir_freqs: 1,
    };
    let mut field = Field::new(cfg, 11).unwrap();
    // Positive biases keep units away from the ReLU kink, where differences are not smooth.
    for p in &mut field.params.params {
        if p.name.ends_with("bias") {
            p.data.iter_mut().for_each(|b| *b = b.abs() + 0.2);
        }
    }
    let n = 5;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x: Vec<f32> = (0..n * 15).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let d: Vec<f32> = (0..n * 9).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let gs: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let gr: Vec<f32> = (0..n * 3).map(|_| rng.gen_range(-1.0..1.0)).collect();

    let dev = device();
    let tensors = to_tensors(&dev, &field);
    let xt = Node::new(&dev, x.clone(), (n, 15));
    let dt = Node::new(&dev, d.clone(), (n, 9));
    let out = forward(&cfg, Weights::<OwnedTape<f32, Cpu>>::new(&tensors), &xt, &dt);
    let gst = dev.tensor_from_vec(gs.clone(), (n, 1));
    let grt = dev.tensor_from_vec(gr.clone(), (n, 3));
    let grads = ((out.sigma.t * gst).sum::<(), _>() + (out.rgb.t * grt).sum::<(), _>()).backward();

    // Central differences at two step sizes; where they disagree a ReLU kink lies within
    // the step and the entry is not differentiable there: skip it, but only rarely.
    let fd_at = |pi: usize, i: usize, h: f32| {
        let mut fp = field.clone();
        fp.params.params[pi].data[i] += h;
        let mut fm = field.clone();
        fm.params.params[pi].data[i] -= h;
        (field_loss(&fp, &x, &d, &gs, &gr) - field_loss(&fm, &x, &d, &gs, &gr)) / (2.0 * h as f64)
    };
    let (mut checked, mut kinks) = (0, 0);
    for (pi, t) in tensors.iter().enumerate() {
        let g = match t {
            DfTensor::W(w) => grads.get(&w.t).as_vec(),
            DfTensor::B(b) => grads.get(&b.t).as_vec(),
        };
        for i in (0..g.len()).step_by(3) {
            let (f1, f2) = (fd_at(pi, i, 2e-3), fd_at(pi, i, 1e-3));
            if (f1 - f2).abs() > 1e-3 + 1e-2 * f1.abs() {
                kinks += 1;
                continue;
            }
            let name = &field.params.params[pi].name;
            assert!(
                (f2 - g[i] as f64).abs() < 3e-3 + 3e-2 * f2.abs(),
                "{name}[{i}]: fd {f2} analytic {}",
                g[i]
            );
            checked += 1;
        }
    }
    assert!(kinks * 10 < checked, "{kinks} kinks among {checked} entries");
    assert!(checked > 100, "checked {checked} entries");
}

#[test]
fn every_supported_width_builds_and_runs() {
    let dev = device();
    for width in [32, 64, 128, 256] {
        let cfg = FieldConfig::sized(8, width);
        let field = Field::new(cfg, 0).unwrap();
        // 8xW with skip at 4: 63W + 6W^2 + (W^2 + 63W) + W + W^2 + (W/2)(W + 27) + 3W/2 weights.
        let w = width;
        assert_eq!(
            cfg.macs_per_sample(),
            63 * w + 6 * w * w + w * w + 63 * w + w + w * w + (w / 2) * (w + 27) + 3 * (w / 2)
        );
        let (s, c) = eval(
            &dev,
            &cfg,
            &to_tensors(&dev, &field),
            vec![0.1; 4 * 63],
            vec![0.2; 4 * 27],
        );
        assert_eq!((s.len(), c.len()), (4, 12));
        assert!(s.iter().all(|v| *v >= 0.0) && c.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}
