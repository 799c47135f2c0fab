//! Adam (Kingma & Ba 2015) over flat slices, with state that checkpoints and resumes exactly.
//!
//! Hand-written rather than dfdx's `Adam` because dfdx 0.13 cannot serialise its moments,
//! and an exact resume needs them.

use crate::field::params::ParamStore;

/// Adam's hyper-parameters (PyTorch defaults; NeRF uses betas (0.9, 0.999)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// First and second moments for every parameter of a [`ParamStore`], plus the step count.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamState {
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
    pub t: u64,
}

impl AdamState {
    /// Zero moments shaped like `store`.
    pub fn new(store: &ParamStore) -> Self {
        let z: Vec<Vec<f32>> = store.params.iter().map(|p| vec![0.0; p.data.len()]).collect();
        Self {
            m: z.clone(),
            v: z,
            t: 0,
        }
    }
}

/// One Adam step on a tensor. param, grad, m, v: (n).
pub fn adam_step(cfg: &AdamConfig, lr: f32, t: u64, param: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
    let bc1 = 1.0 - cfg.beta1.powi(t as i32);
    let bc2 = 1.0 - cfg.beta2.powi(t as i32);
    let step = lr / bc1;
    let bc2_sqrt = bc2.sqrt();
    for i in 0..param.len() {
        let g = grad[i];
        m[i] = cfg.beta1 * m[i] + (1.0 - cfg.beta1) * g;
        v[i] = cfg.beta2 * v[i] + (1.0 - cfg.beta2) * g * g;
        // PyTorch's form: p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps).
        param[i] -= step * m[i] / (v[i].sqrt() / bc2_sqrt + cfg.eps);
    }
}

/// Applies one Adam step to every tensor of `store`. grads: one (n) slice per tensor, in order.
pub fn adam_update(cfg: &AdamConfig, lr: f32, state: &mut AdamState, store: &mut ParamStore, grads: &[Vec<f32>]) {
    state.t += 1;
    for (i, p) in store.params.iter_mut().enumerate() {
        adam_step(
            cfg,
            lr,
            state.t,
            &mut p.data,
            &grads[i],
            &mut state.m[i],
            &mut state.v[i],
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_times_sign() {
        // After one step m_hat = g and v_hat = g^2, so the update is lr * g/(|g| + eps) ~ lr*sign(g).
        let cfg = AdamConfig::default();
        let (mut p, mut m, mut v) = (vec![1.0, 1.0], vec![0.0; 2], vec![0.0; 2]);
        adam_step(&cfg, 0.1, 1, &mut p, &[3.0, -0.5], &mut m, &mut v);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-6, "{p:?}");
    }

    use crate::field::params::{Param, ParamStore};

    /// Step `t`'s gradient of element i: both signs, magnitudes from 1e-3 to about 8, and a
    /// sign that flips between steps for some elements (so m and v disagree in shape).
    fn grad(t: usize, i: usize) -> f32 {
        let mag = [1e-3, 0.02, 0.5, 1.0, 3.0, 8.0][i % 6];
        let sign = if (t * (i + 1)).is_multiple_of(3) { -1.0 } else { 1.0 };
        sign * mag * (1.0 + 0.1 * t as f32)
    }

    /// PyTorch's Adam in f64, as its docs write it: m_hat = m / (1 - b1^t),
    /// v_hat = v / (1 - b2^t), p -= lr m_hat / (sqrt(v_hat) + eps).
    fn reference(p0: &[f32], lrs: &[f32]) -> Vec<Vec<f64>> {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let mut p: Vec<f64> = p0.iter().map(|&x| x as f64).collect();
        let (mut m, mut v) = (vec![0.0; p.len()], vec![0.0; p.len()]);
        let mut out = Vec::new();
        for (k, &lr) in lrs.iter().enumerate() {
            let t = k + 1;
            for i in 0..p.len() {
                let g = grad(t, i) as f64;
                m[i] = b1 * m[i] + (1.0 - b1) * g;
                v[i] = b2 * v[i] + (1.0 - b2) * g * g;
                let (mh, vh) = (m[i] / (1.0 - b1.powi(t as i32)), v[i] / (1.0 - b2.powi(t as i32)));
                p[i] -= lr as f64 * mh / (vh.sqrt() + eps);
            }
            out.push(p.clone());
        }
        out
    }

    /// Ten steps of `adam_update` (with a decaying learning rate, as training uses) against
    /// dfdx 0.13's Adam and an f64 transcription of PyTorch's formula, after every step.
    /// Over ten steps 1 - 0.9^t goes from 0.1 to 0.65 and 1 - 0.999^t from 0.001 to 0.01,
    /// so a bias correction dropped, taken at the wrong t, or a step count not advanced
    /// moves the parameters by far more than the 2e-6 allowed (checked: with bc1 = 1 the
    /// test fails at step 1, with `state.t` left at 1 or bc2 taken at t - 1 at step 2).
    #[test]
    fn several_steps_match_dfdx_adam_and_the_formula() {
        use dfdx::optim::{Adam, Optimizer};
        use dfdx::prelude::*;
        const N: usize = 12;
        const STEPS: usize = 10;
        let p0: [f32; N] = std::array::from_fn(|i| (i as f32 - 5.5) * 0.3);
        let lrs: Vec<f32> = (0..STEPS).map(|k| 0.05 * 0.8f32.powi(k as i32)).collect();
        let want = reference(&p0, &lrs);

        let mut store = ParamStore {
            params: vec![Param {
                name: "w".into(),
                shape: vec![N],
                data: p0.to_vec(),
            }],
        };
        let mut state = AdamState::new(&store);
        // The project's config (dfdx's prelude brings its own `AdamConfig`).
        let cfg = super::AdamConfig::default();

        let dev = Cpu::default();
        let mut w: Tensor<Rank1<N>, f32, Cpu> = dev.tensor(p0);
        let mut opt = Adam::new(
            &w,
            dfdx::optim::AdamConfig {
                lr: lrs[0] as f64,
                betas: [cfg.beta1 as f64, cfg.beta2 as f64],
                eps: cfg.eps as f64,
                weight_decay: None,
            },
        );
        for (k, &lr) in lrs.iter().enumerate() {
            let t = k + 1;
            let g: [f32; N] = std::array::from_fn(|i| grad(t, i));
            adam_update(&cfg, lr, &mut state, &mut store, &[g.to_vec()]);
            // d/dw sum(w * g) = g: dfdx's Adam sees the same gradient.
            let grads = (w.leaky_trace() * dev.tensor(g)).sum().backward();
            opt.cfg.lr = lr as f64;
            opt.update(&mut w, &grads).unwrap();
            let ours = &store.params[0].data;
            for (i, ((&o, d), r)) in ours.iter().zip(w.as_vec()).zip(&want[k]).enumerate() {
                assert!(
                    (o - d).abs() <= 2e-6 * (1.0 + d.abs()),
                    "step {t} [{i}]: ours {o}, dfdx {d}"
                );
                assert!(
                    ((o as f64) - r).abs() <= 2e-6 * (1.0 + r.abs()),
                    "step {t} [{i}]: ours {o}, formula {r}"
                );
            }
        }
        assert_eq!(state.t, STEPS as u64);
        // The run moved every parameter (no step was lost to a zero update).
        assert!(store.params[0].data.iter().zip(&p0).all(|(a, b)| (a - b).abs() > 1e-3));
    }
}
