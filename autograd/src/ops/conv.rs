//! Convolution and transposed convolution. The backward passes call the tensor core's hand-written
//! input- and weight-gradient kernels (GEMM + col2im, GEMM with per-thread accumulation), not a
//! composition of small ops.

use fathom_tensor::kernels::conv::{self, Conv2dGeometry, ConvTranspose2dGeometry};
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions};
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// The three backward kernels of a convolution-like op, so one [`Op`] serves both kinds.
trait ConvBackward: Send + Sync + 'static {
    /// The op's name: the kind of convolution, so that profiles tell the kernels apart.
    fn name(&self) -> &'static str;
    fn c_out(&self) -> usize;
    fn dx<T: Float>(&self, dy: &[T], w: &[T]) -> Result<Vec<T>>;
    fn dw<T: Float>(&self, x: &[T], dy: &[T]) -> Result<Vec<T>>;
    fn db<T: Float>(&self, dy: &[T]) -> Vec<T>;
}

impl ConvBackward for Conv2dGeometry {
    fn name(&self) -> &'static str {
        if self.is_depthwise() && self.groups > 1 {
            "conv2d(depthwise)"
        } else if (self.kh, self.kw) == (1, 1) {
            "conv2d(1x1)"
        } else {
            "conv2d"
        }
    }
    fn c_out(&self) -> usize {
        self.c_out
    }
    fn dx<T: Float>(&self, dy: &[T], w: &[T]) -> Result<Vec<T>> {
        conv::conv2d_backward_input(self, dy, w)
    }
    fn dw<T: Float>(&self, x: &[T], dy: &[T]) -> Result<Vec<T>> {
        conv::conv2d_backward_weight(self, x, dy)
    }
    fn db<T: Float>(&self, dy: &[T]) -> Vec<T> {
        conv::conv2d_backward_bias(self, dy)
    }
}

impl ConvBackward for ConvTranspose2dGeometry {
    fn name(&self) -> &'static str {
        "conv_transpose2d"
    }
    fn c_out(&self) -> usize {
        self.c_out
    }
    fn dx<T: Float>(&self, dy: &[T], w: &[T]) -> Result<Vec<T>> {
        conv::conv_transpose2d_backward_input(self, dy, w)
    }
    fn dw<T: Float>(&self, x: &[T], dy: &[T]) -> Result<Vec<T>> {
        conv::conv_transpose2d_backward_weight(self, x, dy)
    }
    fn db<T: Float>(&self, dy: &[T]) -> Vec<T> {
        conv::conv_transpose2d_backward_bias(self, dy)
    }
}

/// Inputs `(x, w[, bias])`; each gradient is computed only when its input needs it.
/// A convolution's backward: `G` has the geometry and kernels. The input is kept for the weight
/// gradient only when the weight needs one (`keep_x`); the output is never read.
struct ConvOp<G: ConvBackward> {
    g: G,
    keep_x: bool,
}

impl<T: Float, G: ConvBackward> Op<T> for ConvOp<G> {
    fn name(&self) -> &'static str {
        self.g.name()
    }
    fn saves_input(&self, i: usize) -> bool {
        match i {
            0 => self.keep_x,
            1 => true,
            _ => false,
        }
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let g = &self.g;
        let dx = ctx
            .needs(0)
            .then(|| Tensor::from_vec(g.dx(dy.data(), ctx.input(1).data())?, ctx.input_shape(0)))
            .transpose()?;
        let dw = ctx
            .needs(1)
            .then(|| Tensor::from_vec(g.dw(ctx.input(0).data(), dy.data())?, ctx.input_shape(1)))
            .transpose()?;
        let mut out = vec![dx, dw];
        if ctx.len() == 3 {
            out.push(
                ctx.needs(2)
                    .then(|| Tensor::from_vec(g.db(dy.data()), &[g.c_out()]))
                    .transpose()?,
            );
        }
        Ok(out)
    }
}

impl<T: Float> Var<T> {
    /// 2-D convolution (`F.conv2d`); `bias` has C_out elements.
    pub fn conv2d(&self, w: &Var<T>, bias: Option<&Var<T>>, o: &Conv2dOptions) -> Result<Var<T>> {
        let g = self.value().conv2d_geometry(w.value(), o)?;
        let y = self.value().conv2d(w.value(), bias.map(|b| b.value()), o)?;
        let mut inputs = vec![self, w];
        inputs.extend(bias);
        let keep_x = w.requires_grad();
        Ok(Var::from_op(ConvOp { g, keep_x }, &inputs, y))
    }

    /// Transposed 2-D convolution (`F.conv_transpose2d`); weight C_in×(C_out/groups)×kh×kw.
    pub fn conv_transpose2d(
        &self,
        w: &Var<T>,
        bias: Option<&Var<T>>,
        o: &ConvTranspose2dOptions,
    ) -> Result<Var<T>> {
        let g = self.value().conv_transpose2d_geometry(w.value(), o)?;
        let y = self
            .value()
            .conv_transpose2d(w.value(), bias.map(|b| b.value()), o)?;
        let mut inputs = vec![self, w];
        inputs.extend(bias);
        let keep_x = w.requires_grad();
        Ok(Var::from_op(ConvOp { g, keep_x }, &inputs, y))
    }
}

/// The forward-only op of [`Var::conv2d_inference`]: it is never recorded (its result is a
/// constant), so its backward is unreachable and reports an error if ever called.
struct ConvInferenceOp(&'static str);

impl<T: Float> Op<T> for ConvInferenceOp {
    fn name(&self) -> &'static str {
        self.0
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, _: &BackwardCtx<T>, _: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        Err(fathom_tensor::Error::invalid(
            self.0,
            "an inference-only convolution has no backward pass",
        ))
    }
}

/// The profile name of an inference convolution: its kind with `+bn` (a BatchNorm folded in) or
/// `+act` (only an activation fused into its epilogue).
fn inference_name(g: &Conv2dGeometry, folded_bn: bool) -> &'static str {
    match (ConvBackward::name(g), folded_bn) {
        ("conv2d(depthwise)", true) => "conv2d(depthwise)+bn",
        ("conv2d(1x1)", true) => "conv2d(1x1)+bn",
        (_, true) => "conv2d+bn",
        ("conv2d(depthwise)", false) => "conv2d(depthwise)+act",
        ("conv2d(1x1)", false) => "conv2d(1x1)+act",
        (_, false) => "conv2d+act",
    }
}

impl<T: Float> Var<T> {
    /// A forward-only 2-D convolution with constant weights, a bias and `act` applied in the
    /// kernel's output epilogue: what a conv runs as once its BatchNorm is folded into `w` and
    /// `bias` for inference. The result is a constant, so this is an error when a graph is being
    /// recorded through `self` (use [`Var::conv2d`] there).
    pub fn conv2d_inference(
        &self,
        w: &Tensor<T>,
        bias: &Tensor<T>,
        o: &Conv2dOptions,
        act: conv::Activation,
    ) -> Result<Var<T>> {
        self.inference_conv(w, Some(bias), o, act, true)
    }

    /// A forward-only 2-D convolution followed by `act` (any [`conv::Activation`]) in the kernel's
    /// output epilogue, with the layer's own weights: a conv and the activation after it at
    /// inference, one pass over the output instead of two. As [`Var::conv2d_inference`], an error
    /// when a graph is being recorded through `self`.
    pub fn conv2d_act_inference(
        &self,
        w: &Tensor<T>,
        bias: Option<&Tensor<T>>,
        o: &Conv2dOptions,
        act: conv::Activation,
    ) -> Result<Var<T>> {
        self.inference_conv(w, bias, o, act, false)
    }

    fn inference_conv(
        &self,
        w: &Tensor<T>,
        bias: Option<&Tensor<T>>,
        o: &Conv2dOptions,
        act: conv::Activation,
        folded_bn: bool,
    ) -> Result<Var<T>> {
        fathom_tensor::ensure!(
            !(crate::grad_enabled() && self.requires_grad()),
            "conv2d_inference",
            "the input of shape {:?} needs a gradient; an inference convolution records none",
            self.shape()
        );
        let g = self.value().conv2d_geometry(w, o)?;
        let y = self.value().conv2d_inference(w, bias, o, act)?;
        Ok(Var::from_op(
            ConvInferenceOp(inference_name(&g, folded_bn)),
            &[self],
            y,
        ))
    }
}
