//! The [`Module`] trait: a tree of named parameters, buffers and counters whose names follow
//! PyTorch's `state_dict` convention (`layer1.0.conv1.weight`, `bn1.running_mean`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use fathom_autograd::Var;
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::{Float, Result};

use crate::layers::Conv2d;
use crate::param::{Buffer, Counter, Param, RngState};

/// One named entry of a module's state.
pub enum Entry<'a, T: Float> {
    /// A trainable parameter.
    Param(&'a Param<T>),
    /// A tensor buffer.
    Buffer(&'a Buffer<T>),
    /// An integer counter (saved as an int64 scalar).
    Counter(&'a Counter),
    /// A random generator (dropout masks): part of the training state, not of the weights, so a
    /// PyTorch `state_dict` never lists it.
    Rng(&'a RngState),
}

/// A node of a network: it names its state and can be switched between training and evaluation.
///
/// A module says two things about itself — its own entries ([`Module::visit_own`]) and its
/// children ([`Module::children`]) — and everything that walks the tree is derived from them:
/// [`Module::visit`] (the `state_dict`, in PyTorch's order: a module's own entries, then each
/// child's), [`Module::set_training`] (every BatchNorm, Dropout and spectral norm below follows
/// it), [`walk`]. A composite model lists its children once and cannot forget one in evaluation
/// mode.
pub trait Module<T: Float = f32> {
    /// Calls `f(name, entry)` for this module's own parameters, buffers, counters and RNGs, not
    /// its children's, with names prefixed by `prefix`. None by default.
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        let _ = (prefix, f);
    }

    /// Calls `f(name, child)` for each child module in registration order; `name` is the
    /// child's `state_dict` path below this module (`conv1`, `layers.3`, `self_attn.dropout`).
    /// None by default (a leaf).
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        let _ = f;
    }

    /// Switches this module's own mode (BatchNorm statistics, Dropout masks, spectral norm's
    /// power iteration), not its children's. Nothing by default.
    fn set_own_training(&self, training: bool) {
        let _ = training;
    }

    /// This module's own mode, for modules that have one (`Some(true)` in training mode).
    fn training(&self) -> Option<bool> {
        None
    }

    /// Calls `f(name, entry)` for every parameter, buffer, counter and RNG of this module and its
    /// children, names prefixed by `prefix` (empty at the root; a child's are
    /// `"{prefix}{child}."`).
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        self.visit_own(prefix, f);
        self.children(&mut |name, child| child.visit(&format!("{prefix}{name}."), f));
    }

    /// Switches training mode (`true`) or evaluation mode (`false`) for this module and every
    /// module below it (PyTorch's `module.train(mode)`).
    fn set_training(&self, training: bool) {
        self.set_own_training(training);
        self.children(&mut |_, child| child.set_training(training));
    }
}

/// Calls `f(path, module)` for `m` (path `""`) and every module below it, parents before their
/// children; a child's path is `"{parent path}{name}."`, the prefix of its `state_dict` keys.
pub fn walk<T: Float>(m: &dyn Module<T>, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
    fn go<T: Float>(path: &str, m: &dyn Module<T>, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f(path, m);
        m.children(&mut |name, child| go(&format!("{path}{name}."), child, f));
    }
    go("", m, f);
}

/// The mode of every module below `m` that has one ([`Module::training`]), by path: what a test
/// checks after [`Module::set_training`].
pub fn training_modes<T: Float>(m: &dyn Module<T>) -> Vec<(String, bool)> {
    let mut out = vec![];
    walk(m, &mut |path, m| {
        if let Some(on) = m.training() {
            out.push((path.to_string(), on));
        }
    });
    out
}

/// A module that maps one input to one output.
pub trait Forward<T: Float = f32>: Module<T> {
    /// The forward pass.
    fn forward(&self, x: &Var<T>) -> Result<Var<T>>;

    /// The forward pass followed by `act`, fused into one op, for layers that can
    /// (`BatchNorm2d`); `None` (the default) when the layer cannot, and the caller applies the
    /// activation itself. [`Sequential`](crate::layers::Sequential) uses it for each layer that is
    /// followed by a ReLU or ReLU6.
    fn forward_fused(&self, x: &Var<T>, act: Activation) -> Option<Result<Var<T>>> {
        let _ = (x, act);
        None
    }

    /// The activation this layer is, when it can be fused into the layer before it (ReLU and
    /// ReLU6 layers say so); `None` by default.
    fn as_fusable_activation(&self) -> Option<Activation> {
        None
    }

    /// This layer as a [`Conv2d`], so that a layer after it can fold itself into it for
    /// inference ([`Forward::forward_folded`]); `None` by default.
    fn as_conv2d(&self) -> Option<&Conv2d<T>> {
        None
    }

    /// `act(self(conv(x)))` computed as one convolution with this layer folded into `conv`'s
    /// weights, when this layer can be and it gives the same values (`BatchNorm2d` in evaluation
    /// mode with no graph recorded: [`conv_bn_act`](crate::layers::conv_bn_act)); `None` (the
    /// default) otherwise, and the caller runs the layers one by one.
    fn forward_folded(
        &self,
        conv: &Conv2d<T>,
        x: &Var<T>,
        act: Activation,
    ) -> Option<Result<Var<T>>> {
        let _ = (conv, x, act);
        None
    }
}

/// A boxed module is the module: `Box<dyn Forward>` (layers chosen at run time) goes wherever a
/// module does, in a `Sequential`, a `Vec` of blocks or a field.
impl<T: Float, M: Module<T> + ?Sized> Module<T> for Box<M> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        (**self).visit_own(prefix, f)
    }
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        (**self).children(f)
    }
    fn set_own_training(&self, training: bool) {
        (**self).set_own_training(training)
    }
    fn training(&self) -> Option<bool> {
        (**self).training()
    }
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        (**self).visit(prefix, f)
    }
    fn set_training(&self, training: bool) {
        (**self).set_training(training)
    }
}

impl<T: Float, M: Forward<T> + ?Sized> Forward<T> for Box<M> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        (**self).forward(x)
    }
    fn forward_fused(&self, x: &Var<T>, act: Activation) -> Option<Result<Var<T>>> {
        (**self).forward_fused(x, act)
    }
    fn as_fusable_activation(&self) -> Option<Activation> {
        (**self).as_fusable_activation()
    }
    fn as_conv2d(&self) -> Option<&Conv2d<T>> {
        (**self).as_conv2d()
    }
    fn forward_folded(
        &self,
        conv: &Conv2d<T>,
        x: &Var<T>,
        act: Activation,
    ) -> Option<Result<Var<T>>> {
        (**self).forward_folded(conv, x, act)
    }
}

/// A shared training flag (PyTorch's `module.training`).
#[derive(Clone)]
pub struct Training(Arc<AtomicBool>);

impl Default for Training {
    fn default() -> Self {
        Training(Arc::new(AtomicBool::new(true)))
    }
}

impl Training {
    /// True in training mode.
    pub fn get(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
    /// Sets the mode.
    pub fn set(&self, on: bool) {
        self.0.store(on, Ordering::Relaxed);
    }
}

/// Every parameter of `m` with its full name, in visiting order.
pub fn named_parameters<T: Float>(m: &dyn Module<T>) -> Vec<(String, Param<T>)> {
    let mut out = vec![];
    m.visit("", &mut |name, e| {
        if let Entry::Param(p) = e {
            out.push((name.to_string(), p.clone()));
        }
    });
    out
}

/// Total number of parameter elements (PyTorch's `sum(p.numel() for p in m.parameters())`).
pub fn parameter_count<T: Float>(m: &dyn Module<T>) -> usize {
    named_parameters(m).iter().map(|(_, p)| p.numel()).sum()
}

/// Freezes or unfreezes every parameter whose name starts with `prefix` ("" = all); returns how
/// many were changed.
pub fn set_trainable<T: Float>(m: &dyn Module<T>, prefix: &str, on: bool) -> usize {
    let ps = named_parameters(m);
    ps.iter()
        .filter(|(n, _)| n.starts_with(prefix))
        .map(|(_, p)| p.set_trainable(on))
        .count()
}
