//! SGD with momentum, dampening, Nesterov and L2 weight decay (`torch.optim.SGD`).

use fathom_autograd::Grads;
use fathom_tensor::{Float, Result, Tensor};

use super::{find_state, Optimizer, ParamGroup};
use crate::param::Param;

/// Settings of [`Sgd`] (PyTorch's defaults but for `lr`, which PyTorch requires).
#[derive(Clone, Copy, Debug)]
pub struct SgdConfig {
    /// Learning rate.
    pub lr: f64,
    /// Momentum factor.
    pub momentum: f64,
    /// Dampening of the momentum.
    pub dampening: f64,
    /// L2 penalty added to the gradient.
    pub weight_decay: f64,
    /// Nesterov momentum.
    pub nesterov: bool,
}

impl SgdConfig {
    /// Plain SGD with learning rate `lr`.
    pub fn new(lr: f64) -> Self {
        SgdConfig {
            lr,
            momentum: 0.0,
            dampening: 0.0,
            weight_decay: 0.0,
            nesterov: false,
        }
    }
}

/// Stochastic gradient descent. Per step, as PyTorch: `g += wd·p`; with momentum,
/// `buf = g` on the first step else `buf = μ·buf + (1 − dampening)·g`, and `g = g + μ·buf`
/// (Nesterov) or `g = buf`; then `p -= lr·g`.
pub struct Sgd<T: Float> {
    groups: Vec<ParamGroup<T>>,
    dampening: f64,
    nesterov: bool,
    /// Momentum buffers, per group and parameter (None until the first step).
    bufs: Vec<Vec<Option<Tensor<T>>>>,
}

impl<T: Float> Sgd<T> {
    /// SGD over one group of `params`.
    pub fn new(params: Vec<Param<T>>, c: SgdConfig) -> Self {
        let mut g = ParamGroup::new(params, c.lr);
        g.weight_decay = c.weight_decay;
        g.momentum = c.momentum;
        Self::with_groups(vec![g], c)
    }

    /// SGD over explicit groups (their lr, weight decay and momentum are used as given).
    pub fn with_groups(groups: Vec<ParamGroup<T>>, c: SgdConfig) -> Self {
        let bufs = groups.iter().map(|g| vec![None; g.params.len()]).collect();
        Sgd {
            groups,
            dampening: c.dampening,
            nesterov: c.nesterov,
            bufs,
        }
    }
}

impl<T: Float> Optimizer<T> for Sgd<T> {
    fn step(&mut self, grads: &Grads<T>) -> Result<()> {
        for (gi, group) in self.groups.iter().enumerate() {
            let (lr, wd, mu) = (
                T::from_f64(group.lr),
                T::from_f64(group.weight_decay),
                T::from_f64(group.momentum),
            );
            let damp = T::from_f64(1.0 - self.dampening);
            for (pi, p) in group.params.iter().enumerate() {
                let Some(g) = p.grad(grads) else { continue };
                let w = p.value();
                let mut d: Vec<T> = if group.weight_decay != 0.0 {
                    g.data()
                        .iter()
                        .zip(w.data())
                        .map(|(&g, &w)| g + wd * w)
                        .collect()
                } else {
                    g.to_vec()
                };
                if group.momentum != 0.0 {
                    let buf = match self.bufs[gi][pi].take() {
                        None => d.clone(),
                        Some(b) => b
                            .data()
                            .iter()
                            .zip(&d)
                            .map(|(&b, &g)| mu * b + damp * g)
                            .collect(),
                    };
                    if self.nesterov {
                        d.iter_mut().zip(&buf).for_each(|(g, &b)| *g += mu * b);
                    } else {
                        d.clone_from(&buf);
                    }
                    self.bufs[gi][pi] = Some(Tensor::from_vec(buf, w.shape())?);
                }
                let new: Vec<T> = w.data().iter().zip(&d).map(|(&w, &g)| w - lr * g).collect();
                p.set(Tensor::from_vec(new, w.shape())?)?;
            }
        }
        Ok(())
    }
    fn groups(&self) -> &[ParamGroup<T>] {
        &self.groups
    }
    fn groups_mut(&mut self) -> &mut [ParamGroup<T>] {
        &mut self.groups
    }
    fn state(&self) -> Vec<(String, Tensor<T>)> {
        let mut out = vec![];
        for (gi, bufs) in self.bufs.iter().enumerate() {
            for (pi, b) in bufs.iter().enumerate() {
                if let Some(b) = b {
                    out.push((format!("{gi}.{pi}.momentum_buffer"), b.clone()));
                }
            }
        }
        out
    }
    fn load_state(&mut self, state: &[(String, Tensor<T>)]) -> Result<()> {
        for (gi, group) in self.groups.iter().enumerate() {
            for (pi, p) in group.params.iter().enumerate() {
                let name = format!("{gi}.{pi}.momentum_buffer");
                self.bufs[gi][pi] = if state.iter().any(|(n, _)| *n == name) {
                    Some(find_state(state, &name, &p.shape())?)
                } else {
                    None
                };
            }
        }
        Ok(())
    }
}
