//! Parameter groups: parameters sharing a learning rate, weight decay and momentum.

use fathom_tensor::Float;

use crate::module::{Entry, Module};
use crate::param::Param;

/// Parameters that share hyper-parameters (PyTorch's `param_groups` entries).
#[derive(Clone)]
pub struct ParamGroup<T: Float> {
    /// The parameters.
    pub params: Vec<Param<T>>,
    /// Learning rate.
    pub lr: f64,
    /// Weight decay (L2 for SGD/Adam, decoupled for AdamW).
    pub weight_decay: f64,
    /// Momentum (SGD) or β1 (Adam).
    pub momentum: f64,
}

impl<T: Float> ParamGroup<T> {
    /// A group with the given learning rate, no weight decay and momentum 0 (optimizers set their
    /// own default momentum when built).
    pub fn new(params: Vec<Param<T>>, lr: f64) -> Self {
        ParamGroup {
            params,
            lr,
            weight_decay: 0.0,
            momentum: 0.0,
        }
    }
}

/// A parameter with its name and the roles fastai's optimizer setup asks about.
#[derive(Clone)]
pub struct ParamRole<T: Float> {
    /// The `state_dict` name.
    pub name: String,
    /// The parameter.
    pub param: Param<T>,
    /// An affine parameter of a norm layer (its module also holds a `running_mean` buffer).
    pub norm: bool,
    /// A bias.
    pub bias: bool,
}

impl<T: Float> ParamRole<T> {
    /// fastai's `wd_bn_bias=False`: biases and norm parameters get no weight decay.
    pub fn decay_exempt(&self) -> bool {
        self.norm || self.bias
    }
}

/// Every parameter of `m`, in `state_dict` order, with its [`ParamRole`].
pub fn param_roles<T: Float>(m: &dyn Module<T>) -> Vec<ParamRole<T>> {
    let mut norm_prefixes = vec![];
    let mut all = vec![];
    m.visit("", &mut |name, e| match e {
        Entry::Buffer(_) if name.ends_with("running_mean") => {
            norm_prefixes.push(name.trim_end_matches("running_mean").to_string())
        }
        Entry::Param(p) => all.push((name.to_string(), p.clone())),
        _ => {}
    });
    all.into_iter()
        .map(|(name, param)| {
            let norm = norm_prefixes.iter().any(|pre| {
                name.strip_prefix(pre.as_str())
                    .is_some_and(|rest| !rest.contains('.'))
            });
            let bias = name.ends_with("bias");
            ParamRole {
                name,
                param,
                norm,
                bias,
            }
        })
        .collect()
}

/// Splits `m`'s parameters into (with decay, without decay) the way fastai does with
/// `wd_bn_bias=False`: biases and batch-norm affine parameters get no weight decay.
pub fn split_decay_groups<T: Float>(m: &dyn Module<T>) -> (Vec<Param<T>>, Vec<Param<T>>) {
    let (mut decay, mut no_decay) = (vec![], vec![]);
    for r in param_roles(m) {
        if r.decay_exempt() {
            no_decay.push(r.param);
        } else {
            decay.push(r.param);
        }
    }
    (decay, no_decay)
}

/// fastai's discriminative learning rates from a slice `(lo, hi)` over `n` groups: geometrically
/// spaced from `lo` to `hi` (fastai `even_mults`); one group gets `hi`.
pub fn discriminative_lrs(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![hi; n];
    }
    let step = (hi / lo).powf(1.0 / (n - 1) as f64);
    (0..n).map(|i| lo * step.powi(i as i32)).collect()
}
