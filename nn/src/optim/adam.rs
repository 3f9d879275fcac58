//! Adam, AdamW and fastai's Adam, each with its source's exact arithmetic.

use fathom_autograd::Grads;
use fathom_tensor::{Float, Result, Tensor};
use rayon::prelude::*;

use super::{find_state, Optimizer, ParamGroup};
use crate::param::Param;

/// Which Adam.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdamFlavor {
    /// `torch.optim.Adam`: weight decay is an L2 term added to the gradient.
    Adam,
    /// `torch.optim.AdamW`: decoupled decay `p *= 1 − lr·wd` before the Adam update.
    AdamW,
    /// fastai's `Adam` (decoupled decay; `p -= lr/(1−β1ᵗ) · m / (√(v/(1−β2ᵗ)) + eps)`), used with
    /// β2 = 0.99 and eps = 1e-5 by [`AdamConfig::fastai`].
    Fastai,
}

/// Settings of [`Adam`].
#[derive(Clone, Copy, Debug)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// β1 (the group's `momentum`).
    pub beta1: f64,
    /// β2.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
    /// Weight decay (L2 for Adam, decoupled otherwise).
    pub weight_decay: f64,
    /// Which update rule.
    pub flavor: AdamFlavor,
}

impl AdamConfig {
    /// `torch.optim.Adam(lr)` defaults: β = (0.9, 0.999), eps 1e-8, no decay.
    pub fn adam(lr: f64) -> Self {
        AdamConfig {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            flavor: AdamFlavor::Adam,
        }
    }
    /// `torch.optim.AdamW(lr)` defaults: β = (0.9, 0.999), eps 1e-8, weight decay 0.01.
    pub fn adamw(lr: f64) -> Self {
        AdamConfig {
            weight_decay: 0.01,
            flavor: AdamFlavor::AdamW,
            ..Self::adam(lr)
        }
    }
    /// fastai's `Adam(lr)` defaults: mom 0.9, sqr_mom 0.99, eps 1e-5, wd 0.01 decoupled.
    pub fn fastai(lr: f64) -> Self {
        AdamConfig {
            lr,
            beta1: 0.9,
            beta2: 0.99,
            eps: 1e-5,
            weight_decay: 0.01,
            flavor: AdamFlavor::Fastai,
        }
    }
}

/// Per-parameter moments.
#[derive(Clone)]
struct Moments<T: Float> {
    m: Vec<T>,
    v: Vec<T>,
    step: u64,
}

/// Adam / AdamW / fastai Adam over parameter groups.
pub struct Adam<T: Float> {
    groups: Vec<ParamGroup<T>>,
    c: AdamConfig,
    state: Vec<Vec<Option<Moments<T>>>>,
}

impl<T: Float> Adam<T> {
    /// One group of `params` with the config's lr, β1 and weight decay.
    pub fn new(params: Vec<Param<T>>, c: AdamConfig) -> Self {
        let mut g = ParamGroup::new(params, c.lr);
        g.weight_decay = c.weight_decay;
        g.momentum = c.beta1;
        Self::with_groups(vec![g], c)
    }

    /// Explicit groups; each group's `lr`, `weight_decay` and `momentum` (β1) are used as given.
    pub fn with_groups(groups: Vec<ParamGroup<T>>, c: AdamConfig) -> Self {
        let state = groups.iter().map(|g| vec![None; g.params.len()]).collect();
        Adam { groups, c, state }
    }
}

/// Elements per task of the parameter update.
const UPDATE_CHUNK: usize = 1 << 14;

/// The per-step constants of the update, converted to `T` once.
struct UpdateConstants<T: Float> {
    flavor: AdamFlavor,
    /// Adam's L2 term: `g += wd·w`.
    l2: Option<T>,
    /// AdamW's and fastai's decoupled decay: `w *= 1 − lr·wd`.
    decay: Option<T>,
    b1: T,
    one_m_b1: T,
    b2: T,
    one_m_b2: T,
    sqrt_bc2: T,
    bc2: T,
    eps: T,
    step_size: T,
}

impl<T: Float> UpdateConstants<T> {
    /// Updates the moments `m`, `v` in place and writes the new weights of `w` (gradient `g`)
    /// into `out`, each source's operations in its order.
    fn update(&self, w: &[T], g: &[T], m: &mut [T], v: &mut [T], out: &mut [T]) {
        // The flavour is chosen once per chunk; the loop body is monomorphised for each.
        match self.flavor {
            // PyTorch: m.lerp_(g, 1−β1) = m + (1−β1)(g − m); denom = √v / √bc2 + eps.
            AdamFlavor::Adam | AdamFlavor::AdamW => self.update_with(w, g, m, v, out, |m, g, v| {
                (
                    m + self.one_m_b1 * (g - m),
                    v.sqrt() / self.sqrt_bc2 + self.eps,
                )
            }),
            // fastai: m = m·β1 + (1−β1)·g (dampened average); denom = √(v / bc2) + eps.
            AdamFlavor::Fastai => self.update_with(w, g, m, v, out, |m, g, v| {
                (
                    m * self.b1 + self.one_m_b1 * g,
                    (v / self.bc2).sqrt() + self.eps,
                )
            }),
        }
    }

    /// The update with the flavour's `(m, g, v) → (new m, denominator)`.
    #[inline(always)]
    fn update_with(
        &self,
        w: &[T],
        g: &[T],
        m: &mut [T],
        v: &mut [T],
        out: &mut [T],
        moment: impl Fn(T, T, T) -> (T, T),
    ) {
        for i in 0..out.len() {
            let mut gi = g[i];
            if let Some(wd) = self.l2 {
                gi += wd * w[i];
            }
            let wi = match self.decay {
                Some(f) => w[i] * f,
                None => w[i],
            };
            // v = β2·v + (1−β2)·g·g in both sources (mul_ then addcmul_).
            v[i] = self.b2 * v[i] + self.one_m_b2 * gi * gi;
            let (mi, denom) = moment(m[i], gi, v[i]);
            m[i] = mi;
            // param.addcdiv_(m, denom, value = −lr/bc1)
            out[i] = wi - self.step_size * (mi / denom);
        }
    }
}

impl<T: Float> Optimizer<T> for Adam<T> {
    fn step(&mut self, grads: &Grads<T>) -> Result<()> {
        let (b2, eps) = (T::from_f64(self.c.beta2), T::from_f64(self.c.eps));
        for (gi, group) in self.groups.iter().enumerate() {
            let (lr, wd, b1) = (group.lr, group.weight_decay, group.momentum);
            for (pi, p) in group.params.iter().enumerate() {
                let Some(g) = p.grad(grads) else { continue };
                let w = p.value();
                let st = self.state[gi][pi].get_or_insert_with(|| Moments {
                    m: vec![T::ZERO; w.numel()],
                    v: vec![T::ZERO; w.numel()],
                    step: 0,
                });
                st.step += 1;
                let t = st.step as i32;
                let bc1 = 1.0 - b1.powi(t);
                let bc2 = 1.0 - self.c.beta2.powi(t);
                let k = UpdateConstants {
                    flavor: self.c.flavor,
                    l2: (self.c.flavor == AdamFlavor::Adam && wd != 0.0).then(|| T::from_f64(wd)),
                    decay: (self.c.flavor != AdamFlavor::Adam && wd != 0.0)
                        .then(|| T::from_f64(1.0 - lr * wd)),
                    b1: T::from_f64(b1),
                    one_m_b1: T::from_f64(1.0 - b1),
                    b2,
                    one_m_b2: T::from_f64(1.0 - self.c.beta2),
                    sqrt_bc2: T::from_f64(bc2.sqrt()),
                    bc2: T::from_f64(bc2),
                    eps,
                    step_size: T::from_f64(lr / bc1),
                };
                let (wd_, gd) = (w.data(), g.data());
                let mut wv = vec![T::ZERO; wd_.len()];
                // Elementwise, so any split over threads gives the same bits.
                wv.par_chunks_mut(UPDATE_CHUNK)
                    .zip(st.m.par_chunks_mut(UPDATE_CHUNK))
                    .zip(st.v.par_chunks_mut(UPDATE_CHUNK))
                    .enumerate()
                    .for_each(|(c, ((out, m), v))| {
                        let at = c * UPDATE_CHUNK;
                        let n = out.len();
                        k.update(&wd_[at..at + n], &gd[at..at + n], m, v, out);
                    });
                p.set(Tensor::from_vec(wv, w.shape())?)?;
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
        for (gi, (states, group)) in self.state.iter().zip(&self.groups).enumerate() {
            for (pi, (s, p)) in states.iter().zip(&group.params).enumerate() {
                if let Some(s) = s {
                    let shape = p.shape();
                    out.push((
                        format!("{gi}.{pi}.exp_avg"),
                        Tensor::from_vec(s.m.clone(), &shape)
                            .expect("state has the parameter's shape"),
                    ));
                    out.push((
                        format!("{gi}.{pi}.exp_avg_sq"),
                        Tensor::from_vec(s.v.clone(), &shape)
                            .expect("state has the parameter's shape"),
                    ));
                    out.push((
                        format!("{gi}.{pi}.step"),
                        Tensor::scalar(T::from_f64(s.step as f64)),
                    ));
                }
            }
        }
        out
    }
    fn load_state(&mut self, state: &[(String, Tensor<T>)]) -> Result<()> {
        for (gi, group) in self.groups.iter().enumerate() {
            for (pi, p) in group.params.iter().enumerate() {
                let key = format!("{gi}.{pi}.step");
                self.state[gi][pi] = if state.iter().any(|(n, _)| *n == key) {
                    let shape = p.shape();
                    Some(Moments {
                        m: find_state(state, &format!("{gi}.{pi}.exp_avg"), &shape)?.into_vec(),
                        v: find_state(state, &format!("{gi}.{pi}.exp_avg_sq"), &shape)?.into_vec(),
                        step: find_state(state, &key, &[])?.item()?.to_f64() as u64,
                    })
                } else {
                    None
                };
            }
        }
        Ok(())
    }
}
