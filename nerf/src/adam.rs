//! Adam (Kingma & Ba 2015) over flat slices, with state that checkpoints and resumes exactly.
//!
//! Hand-written rather than dfdx's `Adam` because dfdx 0.13 cannot serialise its moments,
//! and an exact resume needs them.

use crate::params::ParamStore;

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
}
