//! Optimizers with PyTorch's (and fastai's) exact update rules, parameter groups with their own
//! learning rates, gradient-norm clipping, and state that checkpoints save and restore.

pub mod adam;
pub mod clip;
pub mod groups;
pub mod lr_find;
pub mod sgd;

use fathom_autograd::Grads;
use fathom_tensor::{Float, Result, Tensor};

pub use adam::{Adam, AdamConfig, AdamFlavor};
pub use clip::clip_grad_norm;
pub use groups::{discriminative_lrs, param_roles, split_decay_groups, ParamGroup, ParamRole};
pub use lr_find::{lr_find, slide, trimmed, LrFindOptions, LrFindResult, SlideOptions};
pub use sgd::{Sgd, SgdConfig};

/// An optimizer: one update of every trainable parameter of its groups from their gradients.
pub trait Optimizer<T: Float> {
    /// Applies one update; parameters without a gradient in `grads` (frozen or unreached) are
    /// left unchanged and their state does not advance.
    fn step(&mut self, grads: &Grads<T>) -> Result<()>;

    /// The parameter groups (learning rates and weight decays are set here by schedules).
    fn groups(&self) -> &[ParamGroup<T>];

    /// Mutable access to the groups.
    fn groups_mut(&mut self) -> &mut [ParamGroup<T>];

    /// Every state tensor under a stable name (`"{group}.{param}.{slot}"`), plus scalar counters
    /// encoded as 1-element tensors, for checkpoints.
    fn state(&self) -> Vec<(String, Tensor<T>)>;

    /// Restores what [`Optimizer::state`] returned; fails naming any missing or mis-shaped entry.
    fn load_state(&mut self, state: &[(String, Tensor<T>)]) -> Result<()>;

    /// Sets every group's learning rate.
    fn set_lr(&mut self, lr: f64) {
        self.groups_mut().iter_mut().for_each(|g| g.lr = lr);
    }

    /// Sets every group's first-moment coefficient (momentum for SGD, β1 for Adam), as fastai's
    /// one-cycle schedule does.
    fn set_momentum(&mut self, m: f64) {
        self.groups_mut().iter_mut().for_each(|g| g.momentum = m);
    }
}

/// A boxed optimizer is one (the trainer picks the update rule from the config at run time).
impl<T: Float, O: Optimizer<T> + ?Sized> Optimizer<T> for Box<O> {
    fn step(&mut self, grads: &Grads<T>) -> Result<()> {
        (**self).step(grads)
    }
    fn groups(&self) -> &[ParamGroup<T>] {
        (**self).groups()
    }
    fn groups_mut(&mut self) -> &mut [ParamGroup<T>] {
        (**self).groups_mut()
    }
    fn state(&self) -> Vec<(String, Tensor<T>)> {
        (**self).state()
    }
    fn load_state(&mut self, state: &[(String, Tensor<T>)]) -> Result<()> {
        (**self).load_state(state)
    }
    fn set_lr(&mut self, lr: f64) {
        (**self).set_lr(lr)
    }
    fn set_momentum(&mut self, m: f64) {
        (**self).set_momentum(m)
    }
}

/// Looks up `name` in a saved state list, checking its shape.
pub(crate) fn find_state<T: Float>(
    state: &[(String, Tensor<T>)],
    name: &str,
    shape: &[usize],
) -> Result<Tensor<T>> {
    let t = state
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, t)| t.clone())
        .ok_or_else(|| {
            fathom_tensor::Error::invalid(
                "load_state",
                format!("optimizer state has no entry {name}"),
            )
        })?;
    t.expect_shape("load_state", name, shape)?;
    Ok(t)
}
