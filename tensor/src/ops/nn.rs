//! Tensor methods wrapping the NCHW kernels of [`crate::kernels`].
