//! AdamW with decoupled weight decay, as `torch.optim.AdamW` (betas 0.9/0.999, eps 1e-8),
//! with two parameter groups (the backbone at a fraction of the learning rate) and a
//! joint gradient-norm clip, its state kept in plain tensors so it goes into the resume
//! checkpoints ([`super::state`]).
use std::collections::HashMap;

use tch::{Kind, Tensor};

/// The optimiser and its state, one entry per trainable variable, sorted by name.
pub(super) struct AdamW {
    pub(super) names: Vec<String>,
    params: Vec<Tensor>,
    pub(super) exp_avg: Vec<Tensor>,
    pub(super) exp_avg_sq: Vec<Tensor>,
    pub(super) steps: Vec<i64>,
    /// Each parameter's learning rate as a multiple of `lr` (its group's ratio).
    lr_scale: Vec<f64>,
    pub(super) lr: f64,
    weight_decay: f64,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl AdamW {
    /// Parameters whose name passes `slow` learn at `lr * slow_ratio` (a second parameter
    /// group, as `torch.optim.AdamW([{...}, {..., "lr": ...}])`).
    pub(super) fn new(vars: &HashMap<String, Tensor>, lr: f64, weight_decay: f64, slow: &dyn Fn(&str) -> bool, slow_ratio: f64) -> Self {
        let mut names: Vec<String> = vars.iter().filter(|(_, t)| t.requires_grad()).map(|(k, _)| k.clone()).collect();
        names.sort();
        let lr_scale = names.iter().map(|n| if slow(n) { slow_ratio } else { 1.0 }).collect();
        let params: Vec<Tensor> = names.iter().map(|n| vars[n].shallow_clone()).collect();
        let exp_avg = params.iter().map(Tensor::zeros_like).collect();
        let exp_avg_sq = params.iter().map(Tensor::zeros_like).collect();
        let steps = vec![0; names.len()];
        Self { names, params, exp_avg, exp_avg_sq, steps, lr_scale, lr, weight_decay }
    }

    pub(super) fn zero_grad(&mut self) {
        for p in &mut self.params {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.detach_().zero_();
            }
        }
    }

    /// The defined gradients of the parameters whose name passes `select`, in name order
    /// (handles sharing the parameters' gradient storage).
    pub(super) fn gradients(&self, select: &dyn Fn(&str) -> bool) -> Vec<Tensor> {
        self.names.iter().zip(&self.params).filter(|(n, _)| select(n)).map(|(_, p)| p.grad()).filter(Tensor::defined).collect()
    }

    /// Global L2 norm of the defined gradients of parameters whose name passes `select`.
    fn grad_norm(&self, select: &dyn Fn(&str) -> bool) -> f64 {
        let mut total = 0.0;
        for (n, p) in self.names.iter().zip(&self.params) {
            let g = p.grad();
            if select(n) && g.defined() {
                total += g.pow_tensor_scalar(2).sum(Kind::Double).double_value(&[]);
            }
        }
        total.sqrt()
    }

    /// One update of the parameters whose name passes `select` and that have a gradient,
    /// after clipping their joint gradient norm to `clip` (0: no clipping).
    pub(super) fn step(&mut self, select: &dyn Fn(&str) -> bool, clip: f64) {
        let norm = self.grad_norm(select);
        let scale = if clip > 0.0 && norm > clip { clip / (norm + 1e-6) } else { 1.0 };
        tch::no_grad(|| {
            for i in 0..self.params.len() {
                if !select(&self.names[i]) {
                    continue;
                }
                let g = self.params[i].grad();
                if !g.defined() {
                    continue;
                }
                let g = if scale != 1.0 { &g * scale } else { g };
                self.steps[i] += 1;
                let t = self.steps[i] as f64;
                let lr = self.lr * self.lr_scale[i];
                let p = &mut self.params[i];
                let _ = p.g_mul_scalar_(1.0 - lr * self.weight_decay);
                let m = &mut self.exp_avg[i];
                let _ = m.g_mul_scalar_(BETA1).g_add_(&(&g * (1.0 - BETA1)));
                let v = &mut self.exp_avg_sq[i];
                let _ = v.g_mul_scalar_(BETA2).g_add_(&(&g * &g * (1.0 - BETA2)));
                let bias1 = 1.0 - BETA1.powf(t);
                let bias2 = 1.0 - BETA2.powf(t);
                let denom = (&*v / bias2).sqrt() + EPS;
                let update = &*m / denom * (lr / bias1);
                let _ = p.g_sub_(&update);
            }
        });
    }
}
